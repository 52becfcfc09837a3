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
    --decisions "$out/decisions-$mode.csv" --out "$out/pdf-$mode.csv" --label "$mode"
done
echo "== summary"
for mode in loop-closure new-place; do
  awk -v mode="$mode" -F': ' '
    /"queries"/ {q=$2} /"queries_with_true_match"/ {t=$2} /"recall_at_100_precision"/ {r=$2}
    /"mean_update_ms"/ {u=$2} /"places"/ {p=$2} /"loop_closures"/ {l=$2}
    END { gsub(",", "", q); gsub(",", "", t); gsub(",", "", r); gsub(",", "", u); gsub(",", "", p); gsub(",", "", l);
          printf "%-13s %s queries (%s with a true match), %s places, %s loop closures, recall at 100%% precision %.1f%%, mean update %.3f ms\n",
                 mode, q, t, p, l, 100 * r, u }' "$out/report-$mode.json"
done
echo "pictures and reports in $out"
