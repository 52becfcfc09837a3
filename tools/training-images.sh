#!/usr/bin/env bash
# Collects the training images: real photographs shipped by Debian packages, none of them
# from the test sequence: OpenCV's sample data (opencv-doc; synthetic pictures, logos,
# renders, charts, digit sheets and a painting left out) and the photographs of wallpaper,
# theme and game packages listed with their licences in tools/training-photos.txt.
# tools/setup.sh installs the packages. Usage: tools/training-images.sh OUTDIR
set -euo pipefail
out=${1:?usage: training-images.sh OUTDIR}
src=/usr/share/doc/opencv-doc/examples
if [ ! -d "$src/data" ]; then
  echo "training-images: $src/data not found: install Debian's opencv-doc (tools/setup.sh does)" >&2
  exit 1
fi
photos=(
  data/aero1.jpg data/aero3.jpg data/aloeL.jpg data/apple.jpg data/baboon.jpg
  data/basketball1.png data/board.jpg data/box.png data/box_in_scene.png data/building.jpg
  data/butterfly.jpg data/chicky_512.png data/ela_original.jpg data/fruits.jpg data/graf1.png
  data/graf3.png data/HappyFish.jpg data/home.jpg data/left.jpg data/left01.jpg data/left02.jpg
  data/left03.jpg data/left04.jpg data/left05.jpg data/left06.jpg data/left07.jpg data/left08.jpg
  data/left09.jpg data/left11.jpg data/left12.jpg data/left13.jpg data/left14.jpg data/leuvenA.jpg
  data/leuvenB.jpg data/licenseplate_motion.jpg data/messi5.jpg data/orange.jpg
  data/rubberwhale1.png data/smarties.png data/squirrel_cls.jpg data/stuff.jpg data/sudoku.png
  data/text_defocus.jpg data/text_motion.jpg
  text/scenetext01.jpg text/scenetext02.jpg text/scenetext03.jpg text/scenetext04.jpg
  text/scenetext05.jpg text/scenetext06.jpg
  hfs/data/000.jpg hfs/data/001.jpg hfs/data/002.jpg reg/home.png alphamat/input_images/plant.jpg
)
mkdir -p "$out"
rm -f "$out"/*
n=0
for p in "${photos[@]}"; do
  if [ -f "$src/$p" ]; then
    ln -s "$src/$p" "$out/$(echo "$p" | tr '/' '_')"
    n=$((n + 1))
  fi
done
m=0
while read -r path _; do
  case "$path" in /*) ;; *) continue ;; esac
  if [ ! -f "$path" ]; then
    echo "training-images: $path not found: install the packages of tools/training-photos.txt (tools/setup.sh does)" >&2
    exit 1
  fi
  ln -s "$path" "$out/$(echo "${path#/usr/share/}" | tr '/' '_')"
  m=$((m + 1))
done < "$(dirname "$0")/training-photos.txt"
echo "training-images: $n photographs from opencv-doc and $m from other packages in $out"
