#!/usr/bin/env bash
# The main job: sets up, builds, trains a model on real photographs shipped by Debian
# (opencv-doc), runs the real RTAB-Map image sequence through FAB-MAP, prints the loop
# closures and a summary, and writes the reports and PR curves to out/demo/.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bash "$root/tools/setup.sh"
build="${FABMAP_BUILD_DIR:-$root/build}"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo >/dev/null
cmake --build "$build" -j"$(nproc)" --target fabmap
fabmap="$build/cli/fabmap"
out="$root/out/demo"
mkdir -p "$out"

data="$root/../shared/data/rtabmap-samples"
if [ ! -f "$data/samples_GT.bmp" ]; then
  echo "demo: the image sequence is expected at $data (RTAB-Map's samples: 84 images and"
  echo "      samples_GT.bmp). Put a sequence with ground truth there, or run by hand:"
  echo "      $fabmap eval --model MODEL --images DIR --gt GT --report R.json --plot PR.png"
  exit 1
fi

echo "== 1. training images: real photographs from Debian's opencv-doc"
bash "$root/tools/training-images.sh" "$out/train"
echo "== 2. train: SIFT vocabulary (1000 words), Chow-Liu tree, sampling set"
"$fabmap" train --images "$out/train" --out "$out/model.fabmap" --vocab-size 1000 --crops 8 --seed 1
for mode in loop-closure new-place; do
  echo "== 3. run and score the sequence ($mode mode)"
  "$fabmap" eval --model "$out/model.fabmap" --images "$data" --gt "$data/samples_GT.bmp" \
    --mode "$mode" --report "$out/report-$mode.json" --plot "$out/pr-$mode.png" \
    --decisions "$out/decisions-$mode.csv" --out "$out/pdf-$mode.csv" --method full --compare bailout
done
echo "== summary"
key() { sed -n "s/^  \"$1\": \([^,]*\),*$/\1/p" "$2"; }
for mode in loop-closure new-place; do
  r="$out/report-$mode.json"
  bail=$(sed -n 's/.*"comparison": .*"recall_at_100_precision": \([0-9.]*\), "mean_update_ms": \([0-9.]*\).*/\1 \2/p' "$r")
  awk -v mode="$mode" -v q="$(key queries "$r")" -v t="$(key queries_with_true_match "$r")" \
      -v p="$(key places "$r")" -v l="$(key loop_closures "$r")" -v rec="$(key recall_at_100_precision "$r")" \
      -v ms="$(key mean_update_ms "$r")" -v bail="$bail" 'BEGIN {
    split(bail, b, " ");
    printf "%-13s %s queries (%s with a true match), %s places, %s loop closures\n", mode, q, t, p, l;
    printf "              recall at 100%% precision: full %.1f%% (%.3f ms/update), bail-out %.1f%% (%.3f ms/update)\n",
           100 * rec, ms, 100 * b[1], b[2] }'
done
echo "== the bail-out race of one query (the paper's Fig. 2)"
"$fabmap" explain --model "$out/model.fabmap" --images "$data" --ext jpg --query 44 --out "$out/race"
echo "pictures and reports in $out"
