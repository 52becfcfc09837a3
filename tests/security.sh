#!/usr/bin/env bash
# DDS Security end to end (docs/SECURITY.md): a fleet made by deploy/security/make-fleet.sh,
# the real `fabmap serve` and `fabmap stream`, Cyclone's auth/access-control/crypto plugins.
#   - a robot with its certificate and permissions builds the map;
#   - a viewer (permissions: fabmap_localize only) gets answers but cannot add places;
#   - a participant without security, or with a certificate of another CA, finds no server,
#     reads no replies and adds nothing; so does a viewer that signs itself a robot's
#     permissions with a permissions CA of its own;
#   - on the wire (a loopback capture) the word ids of the robot's requests do not appear,
#     while the same exchange without security shows them (the check can fail).
# Usage: security.sh FABMAP SECURITY_PROBE WORKDIR DOMAIN   (capture part: root, tcpdump)
set -euo pipefail
fabmap=$1 probe=$2 work=$3 domain=$4
root=$(cd "$(dirname "$0")/.." && pwd)
rm -rf "$work" && mkdir -p "$work" && cd "$work"
pids=()
cleanup() { for p in "${pids[@]}"; do kill -9 "$p" 2>/dev/null || true; done; }
trap cleanup EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }
uri() { echo "file://$work/$1"; }

bash "$root/deploy/security/make-fleet.sh" fleet --servers server,standby --robots robot-1 \
  --viewers viewer-1 \
  --domain "$domain-$((domain + 1))" --days 2 >/dev/null
bash "$root/deploy/security/make-fleet.sh" rogue --robots robot-1 --domain "$domain" \
  --days 2 >/dev/null
plain="file://$root/deploy/cyclonedds-loopback.xml"
# A viewer that grants itself a robot's rights: its genuine certificate, but permissions
# (and the governance) signed by a permissions CA of its own, named in its own configuration.
mkdir -p forged
sign() { openssl smime -sign -in "$1" -text -out "$2" -signer rogue/permissions_ca.pem \
  -inkey rogue/permissions_ca_key.pem; }
sed 's/CN=robot-1/CN=viewer-1/g' fleet/permissions_robot-1.xml >forged/permissions.xml
sign forged/permissions.xml forged/permissions.p7s
sign fleet/governance.xml forged/governance.p7s
sed -e "s|fleet/permissions_ca.pem|rogue/permissions_ca.pem|" \
  -e "s|fleet/governance.p7s|forged/governance.p7s|" \
  -e "s|fleet/permissions_viewer-1.p7s|forged/permissions.p7s|" \
  fleet/cyclonedds-viewer-1.xml >forged/cyclonedds-viewer-1.xml
grep -q forged/permissions.p7s forged/cyclonedds-viewer-1.xml || fail "forged configuration not made"

"$fabmap" --log-level warn simulate --vocab-size 300 --observations 300 \
  --words-per-observation 12 --seed 5 --out training.words
"$fabmap" --log-level warn simulate --vocab-size 300 --observations 20 \
  --words-per-observation 12 --seed 6 --out route.words
"$fabmap" --log-level warn train --words training.words --out model.fabmap

# The first four word ids of the first observation as CDR puts them (uint32, little endian).
pattern=$(sed -n 2p route.words | tr ' ' '\n' | sort -n | head -n 4 |
  while read -r w; do printf '%02x%02x%02x%02x' $((w & 255)) $((w >> 8 & 255)) 0 0; done)
hexdump_of() { od -An -tx1 -v "$1" | tr -d ' \n'; }

capture=0
if [ "$(id -u)" -eq 0 ] && command -v tcpdump >/dev/null; then capture=1; fi
start_capture() {  # FILE DOMAIN: Cyclone's ports of the domain, on loopback only
  local base=$((7400 + 250 * $2))
  tcpdump -i lo -U -w "$1" "udp portrange $base-$((base + 249))" 2>"$1.log" &
  capture_pid=$!
  pids+=("$capture_pid")
  # tcpdump may take a while to attach: wait until it says it listens.
  for _ in $(seq 100); do grep -q "listening on" "$1.log" && return 0; sleep 0.1; done
  fail "tcpdump did not start: $(cat "$1.log")"
}
stop_capture() { sleep 0.5; kill -INT "$capture_pid"; wait "$capture_pid" 2>/dev/null || true; }

serve() {  # CONFIG_URI DOMAIN DB [REPLICATION_YAML]
  printf 'domain: %s\nmodel: model.fabmap\ndatabase: %s\nstatus_period_ms: 200\n' "$2" "$3" \
    >"$3.yaml"
  [ $# -lt 4 ] || printf '%s\n' "$4" >>"$3.yaml"
  CYCLONEDDS_URI=$1 "$fabmap" --log-level warn serve --config "$3.yaml" 2>"$3.log" &
  server_pid=$!
  pids+=("$server_pid")
}
stream() {  # CONFIG_URI ROBOT OUT [args...]
  local u=$1 robot=$2 out=$3
  shift 3
  CYCLONEDDS_URI=$u "$fabmap" --log-level warn stream --robot "$robot" --words route.words \
    --domain "$domain" --rate 20 --out "$out" "$@"
}
ok_replies() { awk -F, 'NR > 1 && $3 == "ok"' "$1" | wc -l; }
median_ms() { awk -F, 'NR > 1 { print $11 }' "$1" | sort -g | awk '{ v[NR] = $1 } END { print v[int((NR + 1) / 2)] }'; }

# --- secured primary and standby; the robot builds the map while the traffic is captured ----
serve "$(uri fleet/cyclonedds-standby.xml)" "$domain" standby.db \
  'name: standby
replication: {role: standby, priority: 5}'
standby_pid=$server_pid
serve "$(uri fleet/cyclonedds-server.xml)" "$domain" secure.db \
  'name: server
replication: {role: primary, priority: 10}'
[ $capture -eq 1 ] && start_capture secure.pcap "$domain"
CYCLONEDDS_URI=$plain "$probe" "$domain" 12 >probe-plain.txt 2>probe-plain.err &
probe_plain=$!
pids+=("$probe_plain")
CYCLONEDDS_URI=$(uri rogue/cyclonedds-robot-1.xml) "$probe" "$domain" 12 >probe-rogue.txt 2>probe-rogue.err &
probe_rogue=$!
pids+=("$probe_rogue")
CYCLONEDDS_URI=$(uri fleet/cyclonedds-viewer-1.xml) "$probe" "$domain" 12 >probe-viewer.txt &
probe_viewer=$!
pids+=("$probe_viewer")
sleep 1
stream "$(uri fleet/cyclonedds-robot-1.xml)" robot-1 robot.csv --wait-ms 20000
[ $capture -eq 1 ] && stop_capture
n=$(ok_replies robot.csv)
[ "$n" -eq 20 ] || fail "robot-1 got $n ok replies of 20"
wait $probe_plain $probe_rogue $probe_viewer
# The replication log is the servers' own: a robot's certificate cannot write it.
CYCLONEDDS_URI=$(uri fleet/cyclonedds-robot-1.xml) "$probe" "$domain" write-log >probe-log.txt
grep -q '^log refused: .*not allowed by DDS Security' probe-log.txt ||
  fail "robot-1 could write the replication log: $(cat probe-log.txt)"
echo "passive readers while robot-1 streamed: plain [$(cat probe-plain.txt)]," \
  "rogue CA [$(cat probe-rogue.txt)], viewer-1 [$(cat probe-viewer.txt)]"
grep -q '^replies 0 vocabulary 0 status 0$' probe-plain.txt ||
  fail "a participant without security read the service: $(cat probe-plain.txt)"
grep -q '^replies 0 vocabulary 0 status 0$' probe-rogue.txt ||
  fail "a participant of a rogue CA read the service: $(cat probe-rogue.txt)"
# Control: the same probe with a valid identity does read (so the zeros above mean something).
grep -Eq '^replies [1-9][0-9]* vocabulary 1 status 1$' probe-viewer.txt ||
  fail "a valid participant could not read the service: $(cat probe-viewer.txt)"

# --- the viewer: localize-only answers, no map change -----------------------------------------
stream "$(uri fleet/cyclonedds-viewer-1.xml)" viewer-1 viewer.csv --localize-only --wait-ms 20000
n=$(ok_replies viewer.csv)
[ "$n" -eq 20 ] || fail "viewer-1 got $n ok localize-only replies of 20"
if stream "$(uri fleet/cyclonedds-viewer-1.xml)" viewer-1 viewer-add.csv --wait-ms 5000 \
  2>viewer-add.err; then
  fail "viewer-1 was able to send map-changing observations"
fi
grep -q "not allowed by DDS Security" viewer-add.err ||
  fail "viewer-1's refusal does not name DDS Security: $(cat viewer-add.err)"

# --- no security, or a certificate of another CA: no server, nothing added ---------------------
for who in plain rogue forged; do
  u=$plain
  [ $who = rogue ] && u=$(uri rogue/cyclonedds-robot-1.xml)
  [ $who = forged ] && u=$(uri forged/cyclonedds-viewer-1.xml)
  if stream "$u" "intruder-$who" intruder-$who.csv --wait-ms 4000 2>intruder-$who.err; then
    fail "a $who participant was served"
  fi
  grep -q "no map server found" intruder-$who.err ||
    fail "$who participant: unexpected error: $(cat intruder-$who.err)"
done

# The standby first (stopping the primary first would make it take over).
kill -TERM "$standby_pid"
wait "$standby_pid" || fail "the secured standby did not stop cleanly: $(cat standby.db.log)"
kill -TERM "$server_pid"
wait "$server_pid" || fail "the secured server did not stop cleanly: $(cat secure.db.log)"
"$fabmap" db diff secure.db standby.db >diff.txt ||
  fail "the standby's map differs from the primary's: $(cat diff.txt)"
places=$("$fabmap" db stats secure.db --json | sed 's/.*"places": \([0-9]*\).*/\1/')
robots=$("$fabmap" db stats secure.db --json | sed 's/.*"robots": \([0-9]*\).*/\1/')
stored=$("$fabmap" db stats secure.db --json | sed 's/.*, "observations": \([0-9]*\).*/\1/')
[ "$robots" -eq 1 ] || fail "the map has $robots robots, only robot-1 may add (viewer, intruders)"
[ "$stored" -eq 20 ] || fail "the map holds $stored observations, robot-1 sent 20"
echo "secured map: $places places, $robots robot (robot-1), the same in the secured standby" \
  "($(cat diff.txt)); robot-1 refused the replication log; viewer answered 20 localize-only" \
  "queries and was refused map changes; plain, rogue-CA and self-permitted participants" \
  "found no server"

# --- the wire ---------------------------------------------------------------------------------
if [ $capture -eq 0 ]; then
  echo "capture skipped: needs root and tcpdump"
  exit 77
fi
packets=$(tcpdump -nn -r secure.pcap 2>/dev/null | wc -l)
[ "$packets" -ge 100 ] || fail "only $packets packets captured on loopback"
if hexdump_of secure.pcap | grep -q "$pattern"; then
  fail "the robot's word ids ($pattern) appear in the secured capture"
fi
serve "$plain" "$((domain + 1))" plain.db
start_capture plain.pcap "$((domain + 1))"
CYCLONEDDS_URI=$plain "$fabmap" --log-level warn stream --robot robot-1 --words route.words \
  --domain "$((domain + 1))" --rate 20 --out plain.csv --wait-ms 20000
stop_capture
kill -TERM "$server_pid"
wait "$server_pid" || true
hexdump_of plain.pcap | grep -q "$pattern" ||
  fail "control: the word ids were not found in the capture without security either"
echo "wire: word ids $pattern absent from the secured capture ($packets packets)," \
  "present without security ($(stat -c %s plain.pcap) bytes)"
echo "round trip at 20 Hz, median: $(median_ms robot.csv) ms secured, $(median_ms plain.csv) ms without security"
