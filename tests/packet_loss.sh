#!/usr/bin/env bash
# Packet loss: inside a network namespace this test makes (unshare -n: a loopback of its
# own, nothing else), 10% of the UDP packets on loopback are dropped at random, and a robot
# streams to the real server over Cyclone DDS, with a hot standby replicating it. Every
# request must still complete (DDS retransmits, the client resends), with the same decisions
# as without loss, and the standby must end with the primary's map (fabmap db diff); the
# round trips with and without loss are reported.
# The loss is tc netem ("loss 10%") where the kernel has it, else an nftables rule dropping
# each packet with probability 1/10 (numgen random): the same loss model. Needs root.
# Usage: packet_loss.sh FABMAP WORKDIR DOMAIN [OBSERVATIONS]
set -euo pipefail
fabmap=$1 work=$2 domain=$3 n=${4:-300}
root=$(cd "$(dirname "$0")/.." && pwd)
fail() { echo "FAIL: $*" >&2; exit 1; }
if [ "$(id -u)" -ne 0 ]; then echo "skipped: needs root (unshare -n, tc/nft)"; exit 77; fi
if [ -z "${FABMAP_IN_NETNS:-}" ]; then
  rm -rf "$work" && mkdir -p "$work"
  unshare -n true 2>/dev/null || { echo "skipped: cannot make a network namespace"; exit 77; }
  exec env FABMAP_IN_NETNS=1 unshare -n bash "$0" "$@"
fi
[ $((n % 2)) -eq 0 ] || fail "OBSERVATIONS must be even (the route is driven twice)"
cd "$work"
ip link set lo up
export CYCLONEDDS_URI="file://$root/deploy/cyclonedds-loopback.xml"
server_pid= standby_pid=
trap 'for p in $server_pid $standby_pid; do kill -9 "$p" 2>/dev/null || true; done' EXIT

"$fabmap" --log-level warn simulate --vocab-size 300 --observations 300 \
  --words-per-observation 12 --seed 5 --out training.words
"$fabmap" --log-level warn simulate --vocab-size 300 --observations $((n / 2)) \
  --words-per-observation 12 --seed 6 --out places.words
{ echo "300 $n"; sed -n "2,$((n / 2 + 1))p" places.words; sed -n "2,$((n / 2 + 1))p" places.words; } \
  >route.words
"$fabmap" --log-level warn train --words training.words --out model.fabmap

observations() { "$fabmap" db stats "$1" --json | sed 's/.*, "observations": \([0-9]*\).*/\1/'; }
run() {  # NAME: serve a fresh map with a standby, stream the route, stop
  printf 'domain: %s\nname: %s\nmodel: model.fabmap\ndatabase: %s.db\n%s\n' "$domain" "$1" "$1" \
    'replication: {role: primary, priority: 10}' >"$1.yaml"
  printf 'domain: %s\nname: %s-standby\nmodel: model.fabmap\ndatabase: %s-standby.db\n%s\n' \
    "$domain" "$1" "$1" 'replication: {role: standby, priority: 5}' >"$1-standby.yaml"
  "$fabmap" --log-level warn serve --config "$1-standby.yaml" 2>"$1-standby.log" &
  standby_pid=$!
  "$fabmap" --log-level warn serve --config "$1.yaml" 2>"$1-server.log" &
  server_pid=$!
  "$fabmap" --log-level info stream --robot robot --words route.words --domain "$domain" \
    --rate 20 --timeout-ms 500 --attempts 40 --out "$1.csv" --wait-ms 30000 2>"$1-client.log" ||
    fail "$1: the stream failed: $(tail -n 3 "$1-client.log")"
  # The standby holds every entry once the log has crossed the lossy loopback.
  for _ in $(seq 300); do
    [ "$(observations "$1-standby.db")" -eq "$n" ] && break
    sleep 0.1
  done
  kill -TERM "$standby_pid"  # first: stopping the primary first would make it take over
  wait "$standby_pid" || fail "$1: the standby did not stop cleanly"
  standby_pid=
  kill -TERM "$server_pid"
  wait "$server_pid" || fail "$1: the server did not stop cleanly"
  server_pid=
  [ "$(awk -F, 'NR > 1 && $3 == "ok"' "$1.csv" | wc -l)" -eq "$n" ] ||
    fail "$1: expected $n ok replies"
  "$fabmap" db diff "$1.db" "$1-standby.db" >"$1-diff.txt" ||
    fail "$1: the standby's map differs: $(cat "$1-diff.txt")"
  if grep -q "taking over" "$1-standby.log"; then
    fail "$1: the standby took over from a live primary: $(cat "$1-standby.log")"
  fi
}
stats() {  # CSV -> "median p99 max" of round_trip_ms (column 11)
  awk -F, 'NR > 1 { print $11 }' "$1" | sort -g | awk '{ v[NR] = $1 }
    END { printf "%.2f %.1f %.0f", v[int((NR + 1) / 2)], v[int(NR * 0.99)], v[NR] }'
}
decisions() { awk -F, 'NR > 1 { print $1 "," $4 "," $5 }' "$1"; }
resends() { sed -n 's/.* \([0-9]*\) resends.*/\1/p' "$1-client.log" | tail -n 1; }

run clean

if tc qdisc add dev lo root netem loss 10% 2>/dev/null; then
  how="tc netem loss 10%"
else
  command -v nft >/dev/null || fail "neither tc netem (kernel) nor nft (package nftables) is available"
  nft -f - <<'NFT'
table inet lossy {
  counter seen {}
  counter dropped {}
  chain out {
    type filter hook output priority 0; policy accept;
    meta l4proto udp counter name seen
    meta l4proto udp numgen random mod 10 0 counter name dropped drop
  }
}
NFT
  how="nftables: udp dropped when numgen random mod 10 = 0 (this kernel has no netem)"
fi
run lossy
if [ "$how" = "tc netem loss 10%" ]; then
  dropped=$(tc -s qdisc show dev lo | sed -n 's/.*dropped \([0-9]*\).*/\1/p' | head -n 1)
  echo "loss: netem dropped $dropped packets"
  [ "${dropped:-0}" -gt 0 ] || fail "netem dropped nothing: the loss did not apply"
fi
if nft list counter inet lossy dropped >/dev/null 2>&1; then
  seen=$(nft list counter inet lossy seen | sed -n 's/.*packets \([0-9]*\).*/\1/p')
  dropped=$(nft list counter inet lossy dropped | sed -n 's/.*packets \([0-9]*\).*/\1/p')
  echo "loss: $dropped of $seen UDP packets dropped ($((100 * dropped / seen))%)"
  [ "$dropped" -gt 0 ] || fail "no packet was dropped: the loss rule did not apply"
fi

cmp <(decisions clean.csv) <(decisions lossy.csv) || fail "decisions differ under loss"
read -r cm cp cx <<<"$(stats clean.csv)"
read -r lm lp lx <<<"$(stats lossy.csv)"
echo "loss model: $how"
echo "round trip without loss: median $cm ms, p99 $cp ms, max $cx ms; $(resends clean) resends"
echo "round trip with 10% loss: median $lm ms, p99 $lp ms, max $lx ms; $(resends lossy) resends;" \
  "all $n requests completed, decisions identical"
echo "standby: $(cat clean-diff.txt) without loss; $(cat lossy-diff.txt) with 10% loss"
