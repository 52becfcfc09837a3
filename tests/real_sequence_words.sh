#!/usr/bin/env bash
# Shared set-up of the tests on the real sequence: in the current folder, a small model
# (500 words) trained on the photographs of tools/training-images.sh, and the sequence
# quantized once with it (seq.words, and each image's features in seq.features for geometric
# verification), so that the tests are about the map, not about feature extraction.
# Usage: source real_sequence_words.sh FABMAP SEQUENCE_DIR; sets n (observations) and half.
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/tools/training-images.sh" train
"$1" --log-level warn train --images train --out model.fabmap --vocab-size 500 --crops 2 --seed 3
"$1" --log-level warn words --model model.fabmap --images "$2" --ext jpg --out seq.words \
  --features-out seq.features
n=$(($(wc -l < seq.words) - 1))
half=$((n / 2))
