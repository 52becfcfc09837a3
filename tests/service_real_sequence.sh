#!/usr/bin/env bash
# The service end to end on the real RTAB-Map sample sequence, with the real `fabmap serve`
# and `fabmap stream` processes over Cyclone DDS on loopback (deploy/cyclonedds-loopback.xml):
#  1. one robot streaming the sequence gets the same decisions as `fabmap run` on it;
#  2. two robots streaming the two laps at once find each other's places;
#  3. a server killed (SIGKILL) and restarted mid-stream loses nothing: the robot retries,
#     every observation is answered once, and the decisions are those of `fabmap run`.
# Usage: service_real_sequence.sh FABMAP SHARED_DATA WORKDIR DOMAIN
set -euo pipefail
fabmap=$1 data=$2/rtabmap-samples work=$3 domain=$4
if [ ! -d "$data" ]; then
  echo "service test skipped: $data not found (../shared/data is only on project machines)"
  exit 77
fi
root=$(cd "$(dirname "$0")/.." && pwd)
export CYCLONEDDS_URI="file://$root/deploy/cyclonedds-loopback.xml"
rm -rf "$work" && mkdir -p "$work" && cd "$work"
server_pid=
cleanup() { [ -n "$server_pid" ] && kill -9 "$server_pid" 2>/dev/null || true; }
trap cleanup EXIT

source "$root/tests/real_sequence_words.sh" "$fabmap" "$data"
"$fabmap" --log-level warn run --model model.fabmap --words seq.words --method bailout \
  --out run.csv --decisions run-decisions.csv
# query, decision, place of `fabmap run` and of the replies
awk -F, 'NR > 1 { print $1 "," $3 "," $4 }' run-decisions.csv > expected.txt

start_server() {  # start_server CONFIG LOG
  "$fabmap" serve --config "$1" >> "$2" 2>&1 &
  server_pid=$!
}
stop_server() {
  kill -TERM "$server_pid"
  wait "$server_pid" || { echo "server did not stop cleanly on SIGTERM"; exit 1; }
  server_pid=
}
config() {  # config FILE DATABASE
  printf 'domain: %s\nname: test-server\nmodel: model.fabmap\ndatabase: %s\nfilter: {method: bailout}\n' \
    "$domain" "$2" > "$1"
}
decisions() { awk -F, 'NR > 1 { print $1 "," $4 "," $5 }' "$1"; }

# 1. One robot, same decisions as fabmap run.
config one.yaml one.db
start_server one.yaml one.log
"$fabmap" --log-level warn stream --robot robot --words seq.words --domain "$domain" --rate 50 \
  --out one.csv
stop_server
cmp <(decisions one.csv) expected.txt || { echo "1: decisions differ from fabmap run"; diff <(decisions one.csv) expected.txt | head; exit 1; }
echo "1. one robot: $n observations, decisions identical to fabmap run ($(grep -c loop-closure one.csv) loop closures)"

# 2. Two robots at once, one lap each; the second starts 1.5 s after the first.
config two.yaml two.db
start_server two.yaml two.log
"$fabmap" --log-level warn stream --robot lap1 --words seq.words --domain "$domain" --rate 10 \
  --stop "$half" --out lap1.csv &
lap1=$!
sleep 1.5
"$fabmap" --log-level warn stream --robot lap2 --words seq.words --domain "$domain" --rate 10 \
  --start "$half" --out lap2.csv
wait "$lap1"
stop_server
cross=$(awk -F, '$4 == "loop-closure" && $6 == "lap1"' lap2.csv | wc -l)
echo "2. two robots: lap2 closed $cross loops on places lap1 made"
[ "$cross" -gt 0 ] || { echo "2: lap2 found none of lap1's places"; exit 1; }
"$fabmap" --log-level warn db check two.db

# 3. The server is killed mid-stream and restarted; the robot retries.
config restart.yaml restart.db
start_server restart.yaml restart.log
"$fabmap" --log-level warn stream --robot robot --words seq.words --domain "$domain" --rate 20 \
  --timeout-ms 500 --attempts 60 --out restart.csv &
streamer=$!
sleep 1.5
kill -9 "$server_pid"; wait "$server_pid" 2>/dev/null || true
echo "   server killed (SIGKILL) mid-stream, restarting in 1 s"
sleep 1
start_server restart.yaml restart.log
wait "$streamer" || { echo "3: the stream failed across the restart"; exit 1; }
stop_server
[ "$(($(wc -l < restart.csv) - 1))" = "$n" ] || { echo "3: expected $n replies"; exit 1; }
[ "$(awk -F, 'NR > 1 && $3 != "ok"' restart.csv | wc -l)" = 0 ] || { echo "3: error replies"; exit 1; }
cmp <(decisions restart.csv) expected.txt || { echo "3: decisions after the restart differ from fabmap run"; exit 1; }
"$fabmap" --log-level warn db check restart.db --replay --method bailout
observations=$("$fabmap" db stats restart.db --json | sed 's/.*"observations": \([0-9]*\).*/\1/')
[ "$observations" = "$n" ] || { echo "3: the database holds $observations observations, expected $n"; exit 1; }
echo "3. restart: server killed and restarted mid-stream; $n replies, each observation stored once, decisions identical to fabmap run"

# 4. Images quantized on the robot with the vocabulary the server publishes: the same
#    decisions as `fabmap run --images` quantizing with the model file; localize-only
#    queries afterwards change nothing.
config images.yaml images.db
start_server images.yaml images.log
"$fabmap" --log-level warn stream --robot camera --images "$data" --ext jpg --domain "$domain" \
  --rate 0 --out images.csv
"$fabmap" --log-level warn stream --robot visitor --images "$data" --ext jpg --domain "$domain" \
  --rate 0 --stop 10 --localize-only --out visitor.csv
stop_server
"$fabmap" --log-level warn run --model model.fabmap --images "$data" --ext jpg --method bailout \
  --out run-images.csv --decisions run-images-decisions.csv
cmp <(decisions images.csv) <(awk -F, 'NR > 1 { print $1 "," $3 "," $4 }' run-images-decisions.csv) ||
  { echo "4: decisions from client-side quantization differ from fabmap run --images"; exit 1; }
[ "$(awk -F, 'NR > 1 && ($3 != "ok" || $4 != "none")' visitor.csv | wc -l)" = 0 ] ||
  { echo "4: localize-only replies should be ok with no decision"; exit 1; }
places=$("$fabmap" db stats images.db --json | sed 's/.*"places": \([0-9]*\).*/\1/')
[ "$places" = "$(awk -F, 'NR > 1 && $4 == "new-place"' images.csv | wc -l)" ] ||
  { echo "4: localize-only changed the map"; exit 1; }
echo "4. images quantized on the robot: decisions identical to fabmap run --images; 10 localize-only queries left the $places places unchanged"
