#!/usr/bin/env bash
# Every path that turns an image into words extracts exactly as training did: a model trained
# with --max-features 200 gives at most 200 features per image in `words`, `eval --images`,
# `explain --images` and, through the server's Vocabulary topic, in a robot's `stream`; every
# command reads the same 84 images of the RTAB-Map sample folder (its samples_GT.bmp is not
# an image of the sequence). Usage: pipeline_consistency.sh FABMAP SHARED_DATA WORKDIR DOMAIN
set -euo pipefail
fabmap=$1 data=$2/rtabmap-samples work=$3 domain=$4
if [ ! -f "$data/samples_GT.bmp" ]; then
  echo "pipeline test skipped: $data not found (../shared/data is only on project machines)"
  exit 77
fi
root=$(cd "$(dirname "$0")/.." && pwd)
export CYCLONEDDS_URI="file://$root/deploy/cyclonedds-loopback.xml"
rm -rf "$work" && mkdir -p "$work/train" && cd "$work"
server_pid=
trap '[ -n "$server_pid" ] && kill -9 "$server_pid" 2>/dev/null || true' EXIT
fail() { echo "FAIL: $*"; exit 1; }
for f in aero1.jpg aero3.jpg baboon.jpg building.jpg fruits.jpg home.jpg leuvenA.jpg \
  messi5.jpg board.jpg stuff.jpg graf1.png box_in_scene.png; do
  ln -s "/usr/share/doc/opencv-doc/examples/data/$f" train/
done
"$fabmap" --log-level warn train --images train --out model.fabmap --vocab-size 100 \
  --max-features 200 --crops 2 --seed 1

# words: 84 images (no ground-truth picture), each with at most 200 features.
"$fabmap" --log-level warn words --model model.fabmap --images "$data" --out seq.words \
  --features-out seq.features
[ "$(head -n 1 seq.words)" = "100 84" ] || fail "words read $(head -n 1 seq.words) (expected '100 84')"
[ "$(head -n 1 seq.features)" = "fabmap-features 3 84" ] || fail "feature file header $(head -n 1 seq.features)"
most=$(awk 'NR > 1 { n = (NF - 2) / 5; if (n > m) m = n } END { print m + 0 }' seq.features)
# Every feature carries a second-nearest word other than its own, and its signature.
awk 'NR > 1 { for (i = 3; i < NF; i += 5) if ($(i + 1) < 0 || $(i + 1) == $i) bad = 1 }
  END { exit bad }' seq.features || fail "words: a feature without a second word, or its own"
awk 'NR > 1 { for (i = 7; i <= NF; i += 5) if (length($i) != 32 || $i !~ /^[0-9a-f]+$/) bad = 1 }
  END { exit bad }' seq.features || fail "words: a feature without its signature"

[ "$most" -le 200 ] && [ "$most" -gt 50 ] || fail "words: $most features in one image (limit 200)"
echo "words: 84 images, at most $most features each"

# Features for the check alone: the same training without them gives the same words, and no
# image more features; the texture-poor images of the sequence get some.
"$fabmap" --log-level warn train --images train --out model0.fabmap --vocab-size 100 \
  --max-features 200 --crops 2 --seed 1 --verification-contrast 0
"$fabmap" --log-level warn words --model model0.fabmap --images "$data" --out seq0.words \
  --features-out seq0.features
cmp -s seq.words seq0.words || fail "features for the check changed the words"
paste -d' ' <(awk 'NR > 1 { print (NF - 2) / 5 }' seq.features) \
  <(awk 'NR > 1 { print (NF - 2) / 5 }' seq0.features) > counts.txt
awk '$1 < $2 { bad = 1 } END { exit bad }' counts.txt || fail "an image lost features"
more=$(awk '$1 > $2 { n++ } END { print n + 0 }' counts.txt)
[ "$more" -gt 0 ] || fail "no image got features for the check"
awk 'NR <= 20 && $1 > $2 { n++ } END { exit !(n > 0) }' counts.txt ||
  fail "none of the first 20 images (streamed below) got features for the check"
echo "features for the check: the same words; $more of 84 images got more features"

# eval --images: the same 84 images and the same limit; and the feature file verifies the
# same way as the images it came from.
"$fabmap" --log-level warn eval --model model.fabmap --images "$data" --gt "$data/samples_GT.bmp" \
  --report images.json
"$fabmap" --log-level warn eval --model model.fabmap --words seq.words --features seq.features \
  --gt "$data/samples_GT.bmp" --report words.json
value() { sed -n "s/^  \"$2\": \([^,]*\),*$/\1/p" "$1"; }
[ "$(value images.json queries)" = 84 ] || fail "eval read $(value images.json queries) images"
max=$(sed -n 's/.*"features_per_image": {"mean": [0-9.]*, "max": \([0-9]*\)}.*/\1/p' images.json)
[ -n "$max" ] && [ "$max" -le 200 ] || fail "eval --images: $max features in one image"
for key in recall_at_100_precision loop_closures verified_loop_closures; do
  [ "$(value images.json $key)" = "$(value words.json $key)" ] ||
    fail "eval --images and --words --features differ in $key"
done
echo "eval: 84 images, at most $max features each; images and word+feature files agree"

# explain --images reads the same images (query 83 is the last).
"$fabmap" --log-level warn explain --model model.fabmap --images "$data" --query 83 --out race
"$fabmap" --log-level warn explain --model model.fabmap --images "$data" --query 84 --out race 2>/dev/null &&
  fail "explain found an 85th image"

# The server publishes the feature settings; a robot's client extracts with them.
printf 'domain: %s\nmodel: model.fabmap\ndatabase: map.db\n' "$domain" > server.yaml
"$fabmap" --log-level warn serve --config server.yaml &
server_pid=$!
"$fabmap" --log-level warn stream --robot r1 --images "$data" --domain "$domain" --rate 0 \
  --stop 20 --out replies.csv
kill -TERM "$server_pid"; wait "$server_pid"; server_pid=
most=$(awk -F, 'NR > 1 { if ($15 > m) m = $15 } END { print m + 0 }' replies.csv)
[ "$(wc -l < replies.csv)" = 21 ] || fail "stream: $(($(wc -l < replies.csv) - 1)) replies"
[ "$most" -le 200 ] && [ "$most" -gt 50 ] || fail "stream: $most features in one image (limit 200)"
# The client extracts as `words` did, the features for the check alone included (the model
# stores their contrast threshold, and the Vocabulary topic carries it): image by image, the
# same feature counts.
awk 'NR > 1 && NR <= 21 { print (NF - 2) / 5 }' seq.features > words.counts
awk -F, 'NR > 1 { print $15 }' replies.csv > stream.counts
cmp -s words.counts stream.counts || fail "stream and words extract different feature counts"
echo "stream: 20 images through the server's vocabulary, at most $most features each"
echo "pipeline consistency: ok"
