#!/usr/bin/env bash
# Bad input through the real command: each case must fail with exit code 1 and a message
# naming the problem, never crash. Usage: cli_errors.sh FABMAP WORKDIR
set -uo pipefail
fabmap=$1 work=$2
rm -rf "$work" && mkdir -p "$work"
failures=0 passed=0
expect_error() {  # expect_error "message fragment" command...
  local want=$1; shift
  local out rc
  out=$("$@" 2>&1); rc=$?
  if [ "$rc" -ne 1 ] || ! grep -qF -- "$want" <<<"$out"; then
    echo "FAIL: '$*' exited $rc, expected 1 with '$want'; said: $out"
    failures=$((failures + 1))
  else
    passed=$((passed + 1))
  fi
}
mkdir -p "$work/empty" "$work/bad-image"
printf 'not an image' > "$work/bad-image/1.jpg"
printf '5 2\n0 1\n2 7\n' > "$work/out-of-range.txt"
printf '5 3\n0 1\n2\n' > "$work/truncated.txt"
printf '8 40\n' > "$work/train.txt"
for i in $(seq 1 40); do echo "$((i % 8)) $(((i + 3) % 8))" | tr ' ' '\n' | sort -un | tr '\n' ' ' >> "$work/train.txt"; echo >> "$work/train.txt"; done
"$fabmap" --log-level warn train --words "$work/train.txt" --out "$work/words.fabmap" || { echo "FAIL: training on words"; exit 1; }
printf '9 1\n1 2\n' > "$work/other-v.txt"

expect_error "has no images" "$fabmap" train --images "$work/empty" --out "$work/m.fabmap"
expect_error "is not a folder" "$fabmap" train --images "$work/missing" --out "$work/m.fabmap"
expect_error "cannot read image" "$fabmap" train --images "$work/bad-image" --out "$work/m.fabmap"
expect_error "word id 7 is out of range" "$fabmap" train --words "$work/out-of-range.txt" --out "$work/m.fabmap"
expect_error "truncated" "$fabmap" train --words "$work/truncated.txt" --out "$work/m.fabmap"
expect_error "not a fabmap model" "$fabmap" run --model "$work/train.txt" --words "$work/train.txt" --out "$work/p.csv"
expect_error "cannot open" "$fabmap" run --model "$work/none.fabmap" --words "$work/train.txt" --out "$work/p.csv"
head -c 100 "$work/words.fabmap" > "$work/cut.fabmap"
expect_error "truncated" "$fabmap" run --model "$work/cut.fabmap" --words "$work/train.txt" --out "$work/p.csv"
expect_error "has no vocabulary" "$fabmap" run --model "$work/words.fabmap" --images "$work/bad-image" --out "$work/p.csv"
expect_error "V = 9 words, the model has V = 8" "$fabmap" run --model "$work/words.fabmap" --words "$work/other-v.txt" --out "$work/p.csv"
expect_error "p_new must be in (0, 1)" "$fabmap" run --model "$work/words.fabmap" --words "$work/train.txt" --out "$work/p.csv" --p-new 1.5
expect_error "p_false_positive < p_true_positive" "$fabmap" run --model "$work/words.fabmap" --words "$work/train.txt" --out "$work/p.csv" --p-false-positive 0.5
expect_error "does not exist" "$fabmap" eval --model "$work/words.fabmap" --words "$work/train.txt" --gt "$work/none.csv"

# The place database.
printf '8 40\n' > "$work/train2.txt"
for i in $(seq 1 40); do echo "$((i % 8)) $(((i + 5) % 8))" | tr ' ' '\n' | sort -un | tr '\n' ' ' >> "$work/train2.txt"; echo >> "$work/train2.txt"; done
"$fabmap" --log-level warn train --words "$work/train2.txt" --out "$work/other.fabmap" || { echo "FAIL: training the other model"; exit 1; }
"$fabmap" --log-level warn run --model "$work/words.fabmap" --words "$work/train.txt" --out "$work/p.csv" --db "$work/db" --stop 20 ||
  { echo "FAIL: run into a database"; failures=$((failures + 1)); }
expect_error "no place database" "$fabmap" db stats "$work/none-db"
expect_error "no place database" "$fabmap" db check "$work/empty"
expect_error "and no model to create one" "$fabmap" run --words "$work/train.txt" --out "$work/p.csv" --db "$work/new-db"
expect_error "was built with model" "$fabmap" run --model "$work/other.fabmap" --words "$work/train.txt" --out "$work/p.csv" --db "$work/db"
expect_error "V = 9 words, the model has V = 8" "$fabmap" run --words "$work/other-v.txt" --out "$work/p.csv" --db "$work/db"
"$fabmap" --log-level warn db export "$work/db" "$work/db.export" || { echo "FAIL: db export"; failures=$((failures + 1)); }
expect_error "already holds a place database" "$fabmap" db import "$work/db.export" "$work/db"
head -c 3000 "$work/db.export" > "$work/cut.export"
expect_error "is truncated" "$fabmap" db import "$work/cut.export" "$work/db-from-cut"
expect_error "not a binary fabmap export" "$fabmap" db import "$work/p.csv" "$work/db-imported"
expect_error "cannot share one --db" "$fabmap" eval --words "$work/train.txt" --gt "$work/d.csv" --db "$work/db" --compare bailout
mkdir -p "$work/cut-db" && head -c 10000 "$work/db/data.mdb" > "$work/cut-db/data.mdb"
expect_error "truncated" "$fabmap" db check "$work/cut-db"
expect_error "truncated" "$fabmap" run --words "$work/train.txt" --out "$work/p.csv" --db "$work/cut-db"
mkdir -p "$work/junk-db" && head -c 20000 /dev/urandom > "$work/junk-db/data.mdb"
expect_error "not a usable place database" "$fabmap" db check "$work/junk-db"
mkdir -p "$work/backup" && touch "$work/backup/x"
expect_error "is not empty" "$fabmap" db backup "$work/db" "$work/backup"
"$fabmap" --log-level warn db check "$work/db" --replay || { echo "FAIL: db check on a good database"; failures=$((failures + 1)); }

# Server configurations (refused before anything is opened or joined).
printf 'database: db\nfilter: {p_nwe: 0.5}\n' > "$work/typo.yaml"
expect_error "filter.p_nwe: unknown key" "$fabmap" serve --config "$work/typo.yaml"
printf 'model: m.fabmap\n' > "$work/no-db.yaml"
expect_error "database: is required" "$fabmap" serve --config "$work/no-db.yaml"
printf 'database: db\nfilter: {p_new: 1.5}\n' > "$work/bad-p.yaml"
expect_error "p_new must be in (0, 1)" "$fabmap" serve --config "$work/bad-p.yaml"
printf 'database: db\nlocalize_tracks: -1\n' > "$work/tracks.yaml"
expect_error "localize_tracks" "$fabmap" serve --config "$work/tracks.yaml"
printf 'domain: 5\ndatabase: db\nverification: {min_inliers: 20, consistent_min_inliers: 5}\n' > "$work/consistent.yaml"
expect_error "consistent min inliers 5 is outside 8..100000" "$fabmap" serve --config "$work/consistent.yaml"
expect_error "consistent steps 40 is outside 0..16" "$fabmap" run --model "$work/words.fabmap" --words "$work/train.txt" --out "$work/p.csv" --consistent-steps 40
printf 'domain: 5\ndatabase: db\nverification: {max_false_alarms: -1}\n' > "$work/nfa.yaml"
expect_error "max false alarms -1 is outside 0..1e6" "$fabmap" serve --config "$work/nfa.yaml"
printf 'domain: 5\ndatabase: db\nverification: {consistent_max_false_alarms: 2e9}\n' > "$work/cnfa.yaml"
expect_error "consistent max false alarms 2000000000 is outside 0..1e6" "$fabmap" serve --config "$work/cnfa.yaml"
printf 'domain: 5\ndatabase: db\nverification: {tight_fit_factor: -1}\n' > "$work/tight.yaml"
expect_error "tight fit factor -1 is outside 0..1" "$fabmap" serve --config "$work/tight.yaml"
printf 'domain: 5\ndatabase: db\nverification: {gate: everything}\n' > "$work/gate.yaml"
expect_error "unknown verification gate 'everything' (expected revisit or candidates)" "$fabmap" serve --config "$work/gate.yaml"
expect_error "--frames 0 is outside 1..16" "$fabmap" make-dense-copy --images "$work/empty" --gt "$work/gt.csv" --frames 0 --out "$work/dense"
expect_error "has no image" "$fabmap" make-dense-copy --images "$work/empty" --gt "$work/gt.csv" --out "$work/dense"
expect_error "--frames 17 is outside 1..16" "$fabmap" make-dense-copy --images "$work/empty" --gt "$work/gt.csv" --frames 17 --out "$work/dense"
: > "$work/dense-gt.csv"
expect_error "cannot read image" "$fabmap" make-dense-copy --images "$work/bad-image" --gt "$work/dense-gt.csv" --out "$work/dense-bad"
mkdir -p "$work/dense-used" && : > "$work/dense-used/00000.jpg"
expect_error "exists and is not an empty folder" "$fabmap" make-dense-copy --images "$work/bad-image" --gt "$work/dense-gt.csv" --out "$work/dense-used"
expect_error "--shift 0.6 is outside -0.5..0.5" "$fabmap" make-dense-copy --images "$work/empty" --gt "$work/gt.csv" --out "$work/dense" --changed-from 0 --shift 0.6
expect_error "--shift nan is outside -0.5..0.5" "$fabmap" make-dense-copy --images "$work/empty" --gt "$work/gt.csv" --out "$work/dense" --changed-from 0 --shift nan
expect_error "--gamma 0 is outside 0.2..5" "$fabmap" make-dense-copy --images "$work/empty" --gt "$work/gt.csv" --out "$work/dense" --changed-from 0 --gamma 0
expect_error "--changed-from -2 is below -1" "$fabmap" make-dense-copy --images "$work/empty" --gt "$work/gt.csv" --out "$work/dense" --changed-from -2
expect_error "give it (0-based, the first image of the second traversal)" "$fabmap" make-dense-copy --images "$work/bad-image" --gt "$work/dense-gt.csv" --out "$work/dense-bad" --noise 5
expect_error "--changed-from 5 is not below the 1 images" "$fabmap" make-dense-copy --images "$work/bad-image" --gt "$work/dense-gt.csv" --out "$work/dense-bad" --changed-from 5 --blur 1
expect_error "--stride 0 keeps no image" "$fabmap" run --model "$work/words.fabmap" --words "$work/train.txt" --out "$work/p.csv" --stride 0
expect_error "--stride-offset 2 is not below the stride 2" "$fabmap" run --model "$work/words.fabmap" --words "$work/train.txt" --out "$work/p.csv" --stride 2 --stride-offset 2
expect_error "--stride does not go with --db" "$fabmap" run --model "$work/words.fabmap" --words "$work/train.txt" --out "$work/p.csv" --stride 2 --db "$work/stride-db"
expect_error "consistent max false alarms -3 is outside 0..1e6" "$fabmap" run --model "$work/words.fabmap" --words "$work/train.txt" --out "$work/p.csv" --consistent-max-false-alarms -3
expect_error "tight fit factor 2 is outside 0..1" "$fabmap" run --model "$work/words.fabmap" --words "$work/train.txt" --out "$work/p.csv" --tight-fit-factor 2
expect_error "signature ratio 1.5 is outside 0..1" "$fabmap" run --model "$work/words.fabmap" --words "$work/train.txt" --out "$work/p.csv" --signature-ratio 1.5
printf 'domain: 5\ndatabase: db\nverification: {near_past: 300}\n' > "$work/near.yaml"
expect_error "near past 300 is outside 0..256" "$fabmap" serve --config "$work/near.yaml"
expect_error "gate threshold 2 is outside 0..1" "$fabmap" run --model "$work/words.fabmap" --words "$work/train.txt" --out "$work/p.csv" --verify-gate-threshold 2
printf 'domain: 5\ndatabase: db\nverification: {gate_threshold: -0.5}\n' > "$work/gate.yaml"
expect_error "gate threshold -0.5 is outside 0..1" "$fabmap" serve --config "$work/gate.yaml"
printf 'database: db\nfilter: {p_new: .nan}\n' > "$work/nan.yaml"
expect_error "filter.p_new: must be a finite number" "$fabmap" serve --config "$work/nan.yaml"
printf 'database: db\nlimits: {max_words: -3}\n' > "$work/negative.yaml"
expect_error "limits.max_words: must not be negative" "$fabmap" serve --config "$work/negative.yaml"
printf 'database: db\nthreads: 1000\n' > "$work/threads.yaml"
expect_error "threads: must be in [0, 256]" "$fabmap" serve --config "$work/threads.yaml"
printf 'database: db\nhttp: {port: 70000}\n' > "$work/http-port.yaml"
expect_error "http.port: must be in [0, 65535]" "$fabmap" serve --config "$work/http-port.yaml"
printf 'database: db\nhttp: {prot: 8080}\n' > "$work/http-typo.yaml"
expect_error "http.prot: unknown key" "$fabmap" serve --config "$work/http-typo.yaml"
printf 'database: db\nhttp: {token_file: no-such-token}\n' > "$work/http-token.yaml"
expect_error "http.token_file: cannot read" "$fabmap" serve --config "$work/http-token.yaml"
printf 'abc\n' > "$work/short-token"
printf 'database: db\nhttp: {token_file: short-token}\n' > "$work/http-short.yaml"
expect_error "at least 16 characters" "$fabmap" serve --config "$work/http-short.yaml"
printf 'database: db\nhttp: {rate_per_second: 0}\n' > "$work/http-rate.yaml"
expect_error "http.rate_per_second: must be in (0, 100000]" "$fabmap" serve --config "$work/http-rate.yaml"
# Booleans read as booleans (the error is the port's, after them).
printf 'database: db\nreplication: {sync_replies: false}\nhttp: {enabled: false, port: 70000}\n' > "$work/bools.yaml"
expect_error "http.port: must be in [0, 65535]" "$fabmap" serve --config "$work/bools.yaml"
printf 'database: db\nreplication: {role: leader}\n' > "$work/role.yaml"
expect_error "replication.role: unknown replication role 'leader'" "$fabmap" serve --config "$work/role.yaml"
printf 'database: db\nreplication: {lease_ms: 10}\n' > "$work/lease.yaml"
expect_error "replication.lease_ms: must be in [100, 60000]" "$fabmap" serve --config "$work/lease.yaml"
printf 'database: db\nreplication: {priority: 5000}\n' > "$work/priority.yaml"
expect_error "replication.priority: must be in [0, 1000]" "$fabmap" serve --config "$work/priority.yaml"
expect_error "no place database in" "$fabmap" db diff "$work/no-such-a" "$work/no-such-b"
printf 'database: db\ndomain: lots\n' > "$work/type.yaml"
expect_error "domain: 'lots' is not a valid integer" "$fabmap" serve --config "$work/type.yaml"
printf 'database: [unclosed\n' > "$work/broken.yaml"
expect_error "is not valid YAML" "$fabmap" serve --config "$work/broken.yaml"
expect_error "cannot read server configuration" "$fabmap" serve --config "$work/none.yaml"
printf 'database: %s\n' "$work/missing-db" > "$work/no-model.yaml"
expect_error "no model to create one" "$fabmap" serve --config "$work/no-model.yaml"

# And the good path on the same files works.
"$fabmap" --log-level warn run --model "$work/words.fabmap" --words "$work/train.txt" --out "$work/p.csv" \
  --decisions "$work/d.csv" || { echo "FAIL: run on good input"; failures=$((failures + 1)); }
[ "$(grep -c ',new,' "$work/p.csv")" = 40 ] || { echo "FAIL: expected 40 queries in the PDF file"; failures=$((failures + 1)); }
echo "cli errors: $passed passed, $failures failed"
[ "$failures" -eq 0 ]
