#!/usr/bin/env bash
# Splits the opencv-doc photographs of tools/training-images.sh in two disjoint sets:
#   world-photos.sh world OUTDIR   the 24 the demo's simulated robots see (2 places each)
#   world-photos.sh train OUTDIR   the others, to train the demo's vocabulary on
set -euo pipefail
which=${1:?usage: world-photos.sh world|train OUTDIR} out=${2:?usage: world-photos.sh world|train OUTDIR}
root=$(cd "$(dirname "$0")/.." && pwd)
world=(aero1.jpg aero3.jpg building.jpg home.jpg leuvenA.jpg leuvenB.jpg graf1.png graf3.png
  messi5.jpg fruits.jpg baboon.jpg butterfly.jpg board.jpg stuff.jpg squirrel_cls.jpg
  ela_original.jpg HappyFish.jpg apple.jpg orange.jpg chicky_512.png basketball1.png
  box_in_scene.png scenetext01.jpg scenetext02.jpg)
all=$(mktemp -d)
trap 'rm -rf "$all"' EXIT
bash "$root/tools/training-images.sh" "$all" > /dev/null
mkdir -p "$out"
rm -f "$out"/*
is_world() { local f; for f in "${world[@]}"; do [[ "$1" == */"$f" ]] && return 0; done; return 1; }
n=0
for f in "$all"/*; do
  target=$(readlink -f "$f")
  if [ "$which" = world ] && is_world "$target"; then ln -s "$target" "$out/$(basename "$f")"; n=$((n + 1)); fi
  if [ "$which" = train ] && ! is_world "$target"; then ln -s "$target" "$out/$(basename "$f")"; n=$((n + 1)); fi
done
echo "world-photos: $n $which photographs in $out"
