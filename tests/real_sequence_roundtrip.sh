#!/usr/bin/env bash
# Persistence on the real RTAB-Map sample sequence: a map built by `fabmap run` into a
# database, closed after the first half and reopened by a new process for the second half,
# gives the same PDFs, bit for bit, as a map that was never closed (both the exact and the
# bail-out method). The database passes `fabmap db check --replay`, and a backup and an
# export/import of it answer a further robot exactly as the original does.
# Usage: real_sequence_roundtrip.sh FABMAP SHARED_DATA WORKDIR
set -euo pipefail
fabmap=$1 data=$2/rtabmap-samples work=$3
if [ ! -d "$data" ]; then
  echo "round-trip test skipped: $data not found (../shared/data is only on project machines)"
  exit 77
fi
root=$(cd "$(dirname "$0")/.." && pwd)
rm -rf "$work" && mkdir -p "$work"
cd "$work"
source "$root/tests/real_sequence_words.sh" "$fabmap" "$data"
rows() { awk -F, -v lo="$2" -v hi="$3" 'NR > 1 && $1 >= lo && $1 < hi' "$1"; }

for method in full bailout; do
  "$fabmap" --log-level warn run --model model.fabmap --words seq.words --features seq.features --method "$method" \
    --out never-closed.csv --decisions never-closed-decisions.csv
  "$fabmap" --log-level warn run --model model.fabmap --words seq.words --features seq.features --method "$method" \
    --db "db-$method" --stop "$half" --out first.csv
  # A new process; the model comes from the database.
  "$fabmap" --log-level warn run --words seq.words --features seq.features --method "$method" --db "db-$method" \
    --start "$half" --out second.csv --decisions resumed-decisions.csv
  cmp <(rows never-closed.csv 0 "$half") <(rows first.csv 0 "$half") ||
    { echo "$method: first half differs from the never-closed map"; exit 1; }
  cmp <(rows never-closed.csv "$half" "$n") <(rows second.csv "$half" "$n") ||
    { echo "$method: PDFs after reopening differ from the never-closed map"; exit 1; }
  loops=$(grep -c ',loop-closure,' never-closed-decisions.csv || true)
  resumedLoops=$(awk -F, -v h="$half" 'NR > 1 && $1 >= h && $3 == "loop-closure"' \
    resumed-decisions.csv | wc -l)
  echo "$method: $n observations, reopened at $half: PDFs identical ($(rows second.csv "$half" "$n" | wc -l) rows, $loops loop closures, $resumedLoops after reopening)"
  [ "$resumedLoops" -gt 0 ] || { echo "no loop closure after reopening: the test proves little"; exit 1; }
  verified=$(awk -F, -v h="$half" 'NR > 1 && $1 >= h && $3 == "loop-closure" && $9 == 1' \
    resumed-decisions.csv | wc -l)
  [ "$verified" = "$resumedLoops" ] ||
    { echo "$method: $verified of $resumedLoops loop closures after reopening were verified"; exit 1; }
  "$fabmap" --log-level warn db check "db-$method" --replay --method "$method"
done

# Backup and export/import keep everything: a further robot gets the same answers from each.
"$fabmap" --log-level warn db backup db-bailout backup
"$fabmap" --log-level warn db export db-bailout map.export
"$fabmap" --log-level warn db import map.export imported
for db in db-bailout backup imported; do
  "$fabmap" --log-level warn run --words seq.words --features seq.features --method bailout --db "$db" --robot second \
    --out "second-robot-$db.csv"
done
cmp second-robot-db-bailout.csv second-robot-backup.csv || { echo "backup answers differently"; exit 1; }
cmp second-robot-db-bailout.csv second-robot-imported.csv || { echo "import answers differently"; exit 1; }
"$fabmap" db stats db-bailout
echo "round trip ok"
