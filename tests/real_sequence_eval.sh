#!/usr/bin/env bash
# Trains a model on the opencv-doc photographs (disjoint from the test sequence), runs the
# real RTAB-Map sample sequence through it and asserts a recall floor at 100% precision.
# Usage: real_sequence_eval.sh FABMAP SHARED_DATA WORKDIR
set -euo pipefail
fabmap=$1 data=$2/rtabmap-samples work=$3
if [ ! -f "$data/samples_GT.bmp" ]; then
  echo "real-sequence test skipped: $data not found (../shared/data is only on project machines)"
  exit 77
fi
root=$(cd "$(dirname "$0")/.." && pwd)
mkdir -p "$work"
bash "$root/tools/training-images.sh" "$work/train"
"$fabmap" --log-level warn train --images "$work/train" --out "$work/model.fabmap" \
  --vocab-size 1000 --crops 8 --seed 1
floor=0.50
for mode in loop-closure new-place; do
  "$fabmap" --log-level warn eval --model "$work/model.fabmap" --images "$data" \
    --gt "$data/samples_GT.bmp" --mode "$mode" --report "$work/report-$mode.json" \
    --plot "$work/pr-$mode.png" --method full --compare bailout
  report="$work/report-$mode.json"
  recall=$(sed -n 's/^  "recall_at_100_precision": \([0-9.]*\).*/\1/p' "$report")
  queries=$(sed -n 's/.*"queries_with_true_match": \([0-9]*\).*/\1/p' "$report")
  bailout=$(sed -n 's/.*"comparison": .*"recall_at_100_precision": \([0-9.]*\).*/\1/p' "$report")
  echo "$mode: recall at 100% precision $recall (bail-out $bailout) over $queries queries with a true match (floor $floor)"
  [ "$queries" = 44 ] || { echo "expected 44 queries with a true match"; exit 1; }
  awk -v r="$recall" -v f="$floor" 'BEGIN { exit !(r >= f) }' || { echo "recall below the floor"; exit 1; }
  # The bail-out may lose at most 2 points of recall (the paper loses 2-4).
  awk -v r="$recall" -v b="$bailout" 'BEGIN { exit !(b != "" && b >= r - 0.02) }' ||
    { echo "bail-out recall $bailout loses more than 2 points against $recall"; exit 1; }
  [ -s "$work/pr-$mode.png" ] || { echo "no PR plot written"; exit 1; }
done
