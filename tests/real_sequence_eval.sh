#!/usr/bin/env bash
# Trains the default model (V = 5000, 500 features) on the photographs of
# tools/training-images.sh (disjoint from the test sequence), runs the real RTAB-Map sample
# sequence through it and asserts, at the default settings (geometric verification on): no
# false loop closure, a recall floor at 100% precision, and a bail-out that keeps the exact
# calculation's decisions; without verification, that the bail-out loses at most 2 points.
# Usage: real_sequence_eval.sh FABMAP SHARED_DATA WORKDIR
set -euo pipefail
fabmap=$1 data=$2/rtabmap-samples work=$3
if [ ! -f "$data/samples_GT.bmp" ]; then
  echo "real-sequence test skipped: $data not found (../shared/data is only on project machines)"
  exit 77
fi
command -v jq > /dev/null || { echo "jq not found: tools/setup.sh installs it"; exit 1; }
root=$(cd "$(dirname "$0")/.." && pwd)
mkdir -p "$work"
bash "$root/tools/training-images.sh" "$work/train"
"$fabmap" --log-level warn train --images "$work/train" --out "$work/model.fabmap" \
  --crops 8 --seed 1
floor=0.65
value() { sed -n "s/^  \"$2\": \([0-9.]*\),*$/\1/p" "$1"; }
# Strict JSON: jq parses it, and no value is inf or nan (jq 1.6 reads those; JSON has neither).
valid_json() {
  jq -e . "$1" > /dev/null && ! grep -Eq '": -?(inf|nan)([,} ]|$)' "$1" ||
    { echo "$1 is not valid JSON"; exit 1; }
}
for mode in loop-closure new-place; do
  "$fabmap" --log-level warn eval --model "$work/model.fabmap" --images "$data" \
    --gt "$data/samples_GT.bmp" --mode "$mode" --report "$work/verified-$mode.json" \
    --plot "$work/pr-verified-$mode.png" --method full --compare bailout
  report="$work/verified-$mode.json"
  valid_json "$report"
  recall=$(value "$report" recall_at_100_precision)
  false=$(value "$report" false_loop_closures)
  loops=$(value "$report" loop_closures)
  bailout_false=$(sed -n 's/.*"comparison": .*"false_loop_closures": \([0-9]*\).*/\1/p' "$report")
  echo "$mode, verified: recall at 100% precision $recall, $loops loop closures ($false false; bail-out $bailout_false false)"
  awk -v r="$recall" -v f="$floor" 'BEGIN { exit !(r >= f) }' || { echo "recall below the floor $floor"; exit 1; }
  # Loop closure, verified: 85% at 100% precision (issue 12; 86.4%, 38 of 44, on seeds 1-3 since
  # session 30; no margin: 37 would be 84.1%), with the defaults that gave it.
  [ "$mode" = new-place ] || awk -v r="$recall" 'BEGIN { exit !(r >= 0.85) }' ||
    { echo "loop closure: recall at 100% precision $recall, under 0.85"; exit 1; }
  [ "$(jq .verification.mutual_signatures "$report")" = true ] &&
    [ "$(jq .verification.consistent_min_inliers "$report")" = 10 ] ||
    { echo "the default model does not cross-check signatures with a continued floor of 10"; exit 1; }
  [ "$false" = 0 ] && [ "$bailout_false" = 0 ] || { echo "false loop closures at the default settings"; exit 1; }
  [ "$mode" = new-place ] || [ "$loops" -ge 20 ] || { echo "only $loops loop closures"; exit 1; }
  # Without verification: FAB-MAP's own ranking, which the bail-out approximates.
  "$fabmap" --log-level warn eval --model "$work/model.fabmap" --images "$data" \
    --gt "$data/samples_GT.bmp" --mode "$mode" --report "$work/report-$mode.json" \
    --plot "$work/pr-$mode.png" --method full --compare bailout --verify off
  report="$work/report-$mode.json"
  valid_json "$report"
  recall=$(sed -n 's/^  "recall_at_100_precision": \([0-9.]*\).*/\1/p' "$report")
  queries=$(sed -n 's/.*"queries_with_true_match": \([0-9]*\).*/\1/p' "$report")
  bailout=$(sed -n 's/.*"comparison": .*"recall_at_100_precision": \([0-9.]*\).*/\1/p' "$report")
  echo "$mode: recall at 100% precision $recall (bail-out $bailout) over $queries queries with a true match (unverified)"
  [ "$queries" = 44 ] || { echo "expected 44 queries with a true match"; exit 1; }
  # The bail-out takes the exact calculation's decisions. (Its PR ranking does not keep up
  # at V = 5000: the log-odds of a query count every discarded hypothesis at the e^-C bound,
  # which caps confident queries near C - ln(discarded); docs/RESULTS.md.)
  for key in loop_closures false_loop_closures; do
    exact=$(value "$report" $key)
    raced=$(sed -n "s/.*\"comparison\": .*\"$key\": \([0-9]*\).*/\1/p" "$report")
    [ "$exact" = "$raced" ] || { echo "bail-out: $key $raced, exact $exact"; exit 1; }
  done
  [ -s "$work/pr-$mode.png" ] || { echo "no PR plot written"; exit 1; }
done
# The bail-out's own report: a query whose every place the race dropped has a best place at
# log-odds -inf, which JSON cannot hold (it is written as null).
report="$work/bailout.json"
"$fabmap" --log-level warn eval --model "$work/model.fabmap" --images "$data" \
  --gt "$data/samples_GT.bmp" --method bailout --report "$report"
valid_json "$report"
jq -e '[.pr_curve[].log_odds] | any(. == null)' "$report" > /dev/null ||
  echo "(no query at log-odds -inf in the bail-out's ranking this time)"
[ "$(value "$report" false_loop_closures)" = 0 ] || { echo "bail-out: false loop closures"; exit 1; }
# The same walk at half the frame rate (every second image, from either of the first two): a
# continued loop closure then reaches further along the route. No false loop closure here and
# the recall floor. (These runs had none before continued checks got a chance bar either: the
# false ones came on a re-encoded copy and the reversed walk, docs/RESULTS.md; the bar's own
# regression test is Verification.ManyRandomCorrespondencesDoNotPassTheChanceBar.)
for offset in 0 1; do
  report="$work/stride-$offset.json"
  "$fabmap" --log-level warn eval --model "$work/model.fabmap" --images "$data" \
    --gt "$data/samples_GT.bmp" --stride 2 --stride-offset $offset --report "$report"
  valid_json "$report"
  recall=$(value "$report" recall_at_100_precision)
  false=$(value "$report" false_loop_closures)
  queries=$(sed -n 's/.*"queries_with_true_match": \([0-9]*\).*/\1/p' "$report")
  echo "every second image from $offset: recall at 100% precision $recall, $false false loop closures, $queries queries with a true match"
  [ "$queries" = 22 ] || { echo "expected 22 queries with a true match"; exit 1; }
  [ "$false" = 0 ] || { echo "false loop closures at half the frame rate"; exit 1; }
  awk -v r="$recall" -v f="$floor" 'BEGIN { exit !(r >= f) }' || { echo "recall below the floor $floor"; exit 1; }
done
# A denser recording: 3 zoomed frames per image (fabmap make-dense-copy), where neighbouring
# frames share the posterior of a revisit. At the default settings: two traversals with no
# wrong verified match and a floor, loop closure with no false one. Then a weak vocabulary
# (the previous default: V = 1,000 from opencv-doc's photographs, 1,500 features), which
# ranks places poorly, as FAB-MAP ranks the held-back walks of issue 12. There 5 candidates,
# checked when the posterior of a revisit reaches the threshold, score above 3, checked when
# their own share did, and neither verifies a wrong place
# (docs/RESULTS.md, "The gate is the posterior of a revisit").
dense="$work/dense"
rm -rf "$dense" "$work/train-cv"
"$fabmap" --log-level warn make-dense-copy --images "$data" --gt "$data/samples_GT.bmp" \
  --frames 3 --out "$dense"
[ "$(find "$dense" -name '*.jpg' | wc -l)" = 252 ] || { echo "expected 252 frames"; exit 1; }
wrong_verified() { jq '[.best_matches[] | select(.verified and (.correct | not))] | length' "$1"; }
mkdir -p "$work/train-cv"
for f in "$work/train"/*; do
  case "$(readlink "$f")" in *opencv-doc*) ln -sfn "$(readlink "$f")" "$work/train-cv/$(basename "$f")" ;; esac
done
"$fabmap" --log-level warn train --images "$work/train-cv" --out "$work/weak.fabmap" \
  --vocab-size 1000 --max-features 1500 --min-descriptors-per-word 0 --seed 1
for m in model weak; do
  "$fabmap" --log-level warn words --model "$work/$m.fabmap" --images "$dense" \
    --out "$work/dense-$m.words" --features-out "$work/dense-$m.feat"
done
two() {  # two(MODEL, REPORT, extra...): the dense copy's two traversals
  local m=$1 report=$2; shift 2
  "$fabmap" --log-level warn eval --model "$work/$m.fabmap" --words "$work/dense-$m.words" \
    --features "$work/dense-$m.feat" --gt "$dense/gt.csv" --reference-count 120 --tolerance 5 \
    --report "$report" "$@"
  valid_json "$report"
}
# expect_two_traversals(REPORT, WHAT, FLOOR): no wrong verified match, recall at 100% precision
# at least FLOOR.
expect_two_traversals() {
  local recall wrong
  recall=$(value "$1" recall_at_100_precision)
  wrong=$(wrong_verified "$1")
  echo "$2, two traversals: recall at 100% precision $recall, $wrong wrong verified matches"
  [ "$wrong" = 0 ] || { echo "wrong verified matches: $2"; exit 1; }
  awk -v r="$recall" -v f="$3" 'BEGIN { exit !(r >= f) }' || { echo "recall below the floor $3"; exit 1; }
}
two model "$work/dense-two.json"
expect_two_traversals "$work/dense-two.json" "dense copy" 0.85
report="$work/dense-loops.json"
"$fabmap" --log-level warn eval --model "$work/model.fabmap" --words "$work/dense-model.words" \
  --features "$work/dense-model.feat" --gt "$dense/gt.csv" --tolerance 5 --report "$report"
valid_json "$report"
false=$(value "$report" false_loop_closures)
loops=$(value "$report" loop_closures)
echo "dense copy, loop closure: $loops loop closures, $false false"
[ "$false" = 0 ] || { echo "false loop closures on the dense copy"; exit 1; }
[ "$loops" -ge 60 ] || { echo "only $loops loop closures on the dense copy"; exit 1; }
# Both gated at the loop threshold with 5 and 3 candidates, as when this was measured (session
# 21); the defaults now check 10 from a posterior of 10^-3 ("Checked from a low posterior"
# below), and score no lower.
two weak "$work/weak-revisit.json" --verify-gate-threshold 0 --verify-top 5
two weak "$work/weak-candidates.json" --verify-gate candidates --verify-top 3 --verify-gate-threshold 0
two weak "$work/weak-default.json"
revisit=$(value "$work/weak-revisit.json" recall_at_100_precision)
candidates=$(value "$work/weak-candidates.json" recall_at_100_precision)
default=$(value "$work/weak-default.json" recall_at_100_precision)
echo "weak vocabulary, dense copy, two traversals: recall at 100% precision $revisit gated on the revisit, $candidates on 3 candidates' share (both at the loop threshold), $default at the defaults"
for g in revisit candidates default; do
  [ "$(wrong_verified "$work/weak-$g.json")" = 0 ] || { echo "wrong verified matches ($g gate)"; exit 1; }
done
awk -v a="$revisit" -v b="$candidates" 'BEGIN { exit !(a > b) }' ||
  { echo "the revisit gate scored no higher than the candidates'"; exit 1; }
awk -v a="$default" -v b="$revisit" 'BEGIN { exit !(a >= b) }' ||
  { echo "the defaults scored lower than the gate at the loop threshold"; exit 1; }
# The second traversal under changed conditions (fabmap make-dense-copy --changed-from): the view
# slid sideways by 15% of the width, darker (gamma 1.5) and noisier (sigma 6 grey levels), as a
# second walk a little to the side on a duller day sees it. The check still verifies most
# revisits and no wrong place (docs/RESULTS.md, "The defaults under changed conditions").
changed="$work/changed"
rm -rf "$changed"
"$fabmap" --log-level warn make-dense-copy --images "$data" --gt "$data/samples_GT.bmp" \
  --frames 1 --out "$changed" --changed-from 40 --shift 0.15 --gamma 1.5 --noise 6
[ "$(find "$changed" -name '*.jpg' | wc -l)" = 84 ] || { echo "expected 84 frames"; exit 1; }
"$fabmap" --log-level warn words --model "$work/model.fabmap" --images "$changed" \
  --out "$work/changed.words" --features-out "$work/changed.feat"
rm -rf "$work/unchanged"
"$fabmap" --log-level warn make-dense-copy --images "$data" --gt "$data/samples_GT.bmp" \
  --frames 1 --out "$work/unchanged"
"$fabmap" --log-level warn words --model "$work/model.fabmap" --images "$work/unchanged" \
  --out "$work/unchanged.words"
# The first traversal is copied as a copy without changes copies it: the same words.
cmp -s <(sed -n 2,41p "$work/changed.words") <(sed -n 2,41p "$work/unchanged.words") ||
  { echo "the first traversal changed"; exit 1; }
cmp -s <(sed -n 42,85p "$work/changed.words") <(sed -n 42,85p "$work/unchanged.words") &&
  { echo "the second traversal did not change"; exit 1; }
report="$work/changed-two.json"
"$fabmap" --log-level warn eval --model "$work/model.fabmap" --words "$work/changed.words" \
  --features "$work/changed.feat" --gt "$changed/gt.csv" --reference-count 40 --tolerance 5 \
  --report "$report"
valid_json "$report"
expect_two_traversals "$report" "changed conditions" 0.85
# In loop closure, scored against the ground truth's own window (+-2 images) and within 2 images
# of it: with signatures one closure lands 2 images beyond the window, in a corridor whose
# images 2 apart overlap (docs/RESULTS.md, "Signatures"); none further.
for t in 0 2; do
  report="$work/changed-loops-$t.json"
  "$fabmap" --log-level warn eval --model "$work/model.fabmap" --words "$work/changed.words" \
    --features "$work/changed.feat" --gt "$changed/gt.csv" --tolerance $t --report "$report"
  valid_json "$report"
  echo "changed conditions, loop closure, tolerance $t: recall at 100% precision" \
    "$(value "$report" recall_at_100_precision), $(value "$report" false_loop_closures) false loop closures"
done
report="$work/changed-loops-2.json"
[ "$(value "$report" false_loop_closures)" = 0 ] ||
  { echo "false loop closures under changed conditions (within 2 images)"; exit 1; }
awk -v r="$(value "$report" recall_at_100_precision)" 'BEGIN { exit !(r >= 0.6) }' ||
  { echo "recall below the floor 0.6"; exit 1; }
[ "$(value "$work/changed-loops-0.json" false_loop_closures)" -le 1 ] ||
  { echo "more than one loop closure outside the ground truth's window"; exit 1; }
# Harder: the held-back walk's regime (slid 25%, gamma 2, blur 1.5, noise 10): FAB-MAP still
# ranks the revisits, but words alone leave too few correspondences to verify most of them.
# Pairing features through their second-nearest words too verifies more revisits, and no
# wrong place (docs/RESULTS.md, "Second words"); compared by words (--signature-ratio 0), as
# before signatures.
harder="$work/harder"
rm -rf "$harder"
"$fabmap" --log-level warn make-dense-copy --images "$data" --gt "$data/samples_GT.bmp" \
  --frames 1 --out "$harder" --changed-from 40 --shift 0.25 --gamma 2 --blur 1.5 --noise 10
"$fabmap" --log-level warn words --model "$work/model.fabmap" --images "$harder" \
  --out "$work/harder.words" --features-out "$work/harder.feat"
verified() { jq '[.best_matches[] | select(.verified)] | length' "$1"; }
for sw in on off; do
  "$fabmap" --log-level warn eval --model "$work/model.fabmap" --words "$work/harder.words" \
    --features "$work/harder.feat" --gt "$harder/gt.csv" --second-words $sw \
    --signature-ratio 0 --report "$work/harder-$sw.json"
  valid_json "$work/harder-$sw.json"
  echo "held-back regime, loop closure, second words $sw: recall at 100% precision" \
    "$(value "$work/harder-$sw.json" recall_at_100_precision), $(verified "$work/harder-$sw.json") verified," \
    "$(value "$work/harder-$sw.json" false_loop_closures) false loop closures"
  [ "$(value "$work/harder-$sw.json" false_loop_closures)" = 0 ] ||
    { echo "false loop closures in the held-back regime (second words $sw)"; exit 1; }
  [ "$(wrong_verified "$work/harder-$sw.json")" = 0 ] ||
    { echo "wrong verified matches in the held-back regime (second words $sw)"; exit 1; }
done
[ "$(verified "$work/harder-on.json")" -gt "$(verified "$work/harder-off.json")" ] ||
  { echo "second words verified no more revisits"; exit 1; }
awk -v a="$(value "$work/harder-on.json" recall_at_100_precision)" \
  -v b="$(value "$work/harder-off.json" recall_at_100_precision)" 'BEGIN { exit !(a > b) }' ||
  { echo "second words did not raise recall at 100% precision"; exit 1; }
# Signatures (docs/RESULTS.md, "Signatures"): features paired by their descriptors' signatures,
# whatever their words, verify more revisits of the held-back regime than words do, in both
# protocols, and no wrong place; against the previous defaults (words, the first passing
# candidate, no near past). Measured in session 26 (5 candidates gated at the loop threshold):
# loop closure 29.5 -> 36.4%; two traversals 52.3% both.
for proto in loops two; do
  args=(--tolerance 5)
  [ $proto = two ] && args=(--reference-count 40 --tolerance 5)
  for sig in default words; do
    extra=()
    [ $sig = words ] && extra=(--signature-ratio 0 --best-of-passing off --near-past 0)
    r="$work/harder-$proto-$sig.json"
    "$fabmap" --log-level warn eval --model "$work/model.fabmap" --words "$work/harder.words" \
      --features "$work/harder.feat" --gt "$harder/gt.csv" "${args[@]}" "${extra[@]}" --report "$r"
    valid_json "$r"
    echo "held-back regime, $proto, $sig: recall at 100% precision $(value "$r" recall_at_100_precision)," \
      "$(verified "$r") verified, $(value "$r" false_loop_closures) false loop closures," \
      "$(wrong_verified "$r") wrong verified"
    [ "$(wrong_verified "$r")" = 0 ] || { echo "wrong verified matches ($proto, $sig)"; exit 1; }
  done
  [ "$(value "$work/harder-$proto-default.json" false_loop_closures)" = 0 ] ||
    { echo "false loop closures with signatures ($proto)"; exit 1; }
  [ "$(verified "$work/harder-$proto-default.json")" -gt "$(verified "$work/harder-$proto-words.json")" ] ||
    { echo "signatures verified no more revisits ($proto)"; exit 1; }
  awk -v a="$(value "$work/harder-$proto-default.json" recall_at_100_precision)" \
    -v b="$(value "$work/harder-$proto-words.json" recall_at_100_precision)" 'BEGIN { exit !(a >= b) }' ||
    { echo "signatures lowered recall at 100% precision ($proto)"; exit 1; }
done
awk -v a="$(value "$work/harder-loops-default.json" recall_at_100_precision)" \
  -v b="$(value "$work/harder-loops-words.json" recall_at_100_precision)" 'BEGIN { exit !(a > b) }' ||
  { echo "signatures did not raise recall at 100% precision in loop closure"; exit 1; }
# Checked from a low posterior (docs/RESULTS.md, "Checked from a low posterior"): in the
# held-back regime FAB-MAP's posterior of a revisit often stays far below the loop threshold on
# true revisits; checking the candidates once it reaches 10^-3 verifies more of them, in both
# protocols, and no wrong place, against the gate at the loop threshold (0.99, as before).
for proto in loops two; do
  args=(--tolerance 5)
  [ $proto = two ] && args=(--reference-count 40 --tolerance 5)
  r="$work/harder-$proto-gate.json"
  "$fabmap" --log-level warn eval --model "$work/model.fabmap" --words "$work/harder.words" \
    --features "$work/harder.feat" --gt "$harder/gt.csv" "${args[@]}" --verify-gate-threshold 0 \
    --report "$r"
  valid_json "$r"
  echo "held-back regime, $proto, gate at the loop threshold: recall at 100% precision" \
    "$(value "$r" recall_at_100_precision), $(verified "$r") verified"
  [ "$(jq .verification.gate_threshold "$work/harder-$proto-default.json")" = 0.001 ] ||
    { echo "the default gate threshold is not 10^-3"; exit 1; }
  [ "$(verified "$work/harder-$proto-default.json")" -gt "$(verified "$r")" ] ||
    { echo "a low gate verified no more revisits ($proto)"; exit 1; }
  awk -v a="$(value "$work/harder-$proto-default.json" recall_at_100_precision)" \
    -v b="$(value "$r" recall_at_100_precision)" 'BEGIN { exit !(a > b) }' ||
    { echo "a low gate did not raise recall at 100% precision ($proto)"; exit 1; }
done
# Ten candidates (docs/RESULTS.md, "Ten candidates"): checked from a low posterior, the right
# place of the held-back regime is often below FAB-MAP's fifth; in two traversals 10 candidates
# verify no fewer revisits than 5, and no wrong place. (More, until session 30's cross-check of
# the signatures let 5 candidates verify as many on this seed-1 run; over the 54 runs of the
# default models 10 still raise 23 runs over 5 and lower none: "A cross-check of the signatures".)
r="$work/harder-two-top5.json"
"$fabmap" --log-level warn eval --model "$work/model.fabmap" --words "$work/harder.words" \
  --features "$work/harder.feat" --gt "$harder/gt.csv" --reference-count 40 --tolerance 5 \
  --verify-top 5 --report "$r"
valid_json "$r"
echo "held-back regime, two, 5 candidates: recall at 100% precision" \
  "$(value "$r" recall_at_100_precision), $(verified "$r") verified, $(wrong_verified "$r") wrong verified"
[ "$(jq .verification.top "$work/harder-two-default.json")" = 10 ] ||
  { echo "the default is not 10 candidates"; exit 1; }
[ "$(wrong_verified "$r")" = 0 ] || { echo "wrong verified matches (5 candidates)"; exit 1; }
[ "$(verified "$work/harder-two-default.json")" -ge "$(verified "$r")" ] ||
  { echo "10 candidates verified fewer revisits than 5"; exit 1; }
awk -v a="$(value "$work/harder-two-default.json" recall_at_100_precision)" \
  -v b="$(value "$r" recall_at_100_precision)" 'BEGIN { exit !(a >= b) }' ||
  { echo "10 candidates scored lower than 5"; exit 1; }
# A tight fit (docs/RESULTS.md, "A tight fit"): the weak vocabulary on the original sequence, in
# loop closure, with a pass by a tight fit and without one, by words (--signature-ratio 0). The lowest ln NFA of the models a
# check judged ranks the unverified candidates better (seed 1: 70.5 -> 72.7% before session 29;
# with the features for the check alone, 68.2% both ways: the check verifies what the ranking
# had to rank); never lower, no false loop closure and no wrong verified match either way.
for tf in 1e-3 0; do
  "$fabmap" --log-level warn eval --model "$work/weak.fabmap" --images "$data" \
    --gt "$data/samples_GT.bmp" --tight-fit-factor $tf --signature-ratio 0 \
    --report "$work/weak-tight-$tf.json"
  valid_json "$work/weak-tight-$tf.json"
  echo "weak vocabulary, loop closure, tight fit factor $tf: recall at 100% precision" \
    "$(value "$work/weak-tight-$tf.json" recall_at_100_precision)," \
    "$(value "$work/weak-tight-$tf.json" false_loop_closures) false loop closures"
  [ "$(value "$work/weak-tight-$tf.json" false_loop_closures)" = 0 ] ||
    { echo "false loop closures (tight fit factor $tf)"; exit 1; }
  [ "$(wrong_verified "$work/weak-tight-$tf.json")" = 0 ] ||
    { echo "wrong verified matches (tight fit factor $tf)"; exit 1; }
done
awk -v a="$(value "$work/weak-tight-1e-3.json" recall_at_100_precision)" \
  -v b="$(value "$work/weak-tight-0.json" recall_at_100_precision)" 'BEGIN { exit !(a >= b) }' ||
  { echo "a tight fit lowered recall at 100% precision"; exit 1; }
