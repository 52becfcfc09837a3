#!/usr/bin/env bash
# Interoperability: a client built on eProsima Fast DDS (types from fastddsgen, same IDL)
# queries the real Cyclone-based `fabmap serve` over loopback. Its replies must carry the
# decisions `fabmap run` takes on the same words, and a wrong vocabulary id must come back
# as an error status. Usage: interop_fastdds.sh FABMAP FASTDDS_CLIENT WORKDIR DOMAIN
set -euo pipefail
fabmap=$1 client=$2 work=$3 domain=$4
root=$(cd "$(dirname "$0")/.." && pwd)
export CYCLONEDDS_URI="file://$root/deploy/cyclonedds-loopback.xml"
export FASTRTPS_DEFAULT_PROFILES_FILE="$root/deploy/fastdds-loopback.xml"
rm -rf "$work" && mkdir -p "$work" && cd "$work"
server_pid=
trap '[ -n "$server_pid" ] && kill -9 "$server_pid" 2>/dev/null || true' EXIT

"$fabmap" --log-level warn simulate --vocab-size 300 --observations 400 \
  --words-per-observation 12 --seed 5 --out training.words
"$fabmap" --log-level warn simulate --vocab-size 300 --observations 40 \
  --words-per-observation 12 --seed 6 --out places.words
# 40 places, then the first 20 seen again: the second visits must close loops.
{ echo "300 60"; sed -n '2,41p' places.words; sed -n '2,21p' places.words; } > sequence.words
"$fabmap" --log-level warn train --words training.words --out model.fabmap
"$fabmap" --log-level warn run --model model.fabmap --words sequence.words --method bailout \
  --robot fastdds-robot --out run.csv --decisions run-decisions.csv
printf 'domain: %s\nmodel: model.fabmap\ndatabase: map.db\nfilter: {method: bailout}\n' \
  "$domain" > server.yaml
"$fabmap" --log-level warn serve --config server.yaml &
server_pid=$!
"$client" "$domain" sequence.words replies.csv
kill -TERM "$server_pid"; wait "$server_pid"; server_pid=

expected=$(awk -F, 'NR > 1 { d = $3 == "loop-closure" ? 2 : 1; print $1 ",0," d "," $4 }' run-decisions.csv)
got=$(head -n 60 replies.csv | cut -d, -f1-4)
[ "$expected" = "$got" ] || { echo "Fast DDS replies differ from fabmap run:"; diff <(echo "$expected") <(echo "$got") | head; exit 1; }
loops=$(awk -F, '$3 == 2' replies.csv | wc -l)
[ "$loops" -ge 15 ] || { echo "expected the second visits to close loops, got $loops"; exit 1; }
tail -n 1 replies.csv | grep -q '^60,1,0,.*is not the server' ||
  { echo "wrong vocabulary id not refused: $(tail -n 1 replies.csv)"; exit 1; }
echo "Fast DDS client: 60 replies from the Cyclone server, decisions identical to fabmap run ($loops loop closures); wrong vocabulary refused"
