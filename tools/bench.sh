#!/usr/bin/env bash
# Runs the benchmarks whose figures are in docs/BENCHMARKS.md. Not part of the tests:
# these machines are shared, so timings belong here, not in assertions.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bash "$root/tools/setup.sh"
build="${FABMAP_BUILD_DIR:-$root/build}"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo >/dev/null
cmake --build "$build" -j"$(nproc)"
fabmap="$build/cli/fabmap"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

echo "== Chow-Liu training (fabmap train --words on simulated word data)"
for cfg in "5000 2000 40" "10000 5000 300" "50000 5000 300"; do
  set -- $cfg
  "$fabmap" --log-level warn simulate --vocab-size "$1" --observations "$2" \
    --words-per-observation "$3" --out "$work/words.txt"
  /usr/bin/time -f "V=$1 N=$2 words/obs=$3: whole command %e s wall, peak RSS %M KiB" \
    "$fabmap" --log-level info train --words "$work/words.txt" --out "$work/model.fabmap" 2>&1 |
    grep -E "learned in|wall"
done

echo "== Likelihood over a map, dense reference vs exact sparse"
"$build/bench/likelihood_bench" --benchmark_counters_tabular=true

echo "== Filter update: dense, full and bail-out (scale and anchor settings)"
"$fabmap" --log-level warn bench --places 1000,2000,10000,100000 --queries 300 --dense-queries 3 \
  --anchor --plot "$root/docs/images/update-time-vs-map-size.png"

echo "== Place database: reload time, size, commits/s synced and batched (on this disk)"
# As the server runs under deploy/fabmap-server.service: malloc on transparent huge pages.
GLIBC_TUNABLES=glibc.malloc.hugetlb=1 /usr/bin/time -f "bench-store: peak RSS %M KiB" \
  "$fabmap" --log-level warn bench-store --places 10000,100000 --commits 2000 \
  --dir "$root/out/bench-store"
rm -rf "$root/out/bench-store"

echo "== The service under load: 1, 4 and 16 robots at 10 Hz against 10,000 places (loopback)"
CYCLONEDDS_URI="file://$root/deploy/cyclonedds-loopback.xml" \
  "$fabmap" --log-level warn bench-service --places 10000 --robots 1,4,16 --seconds 20 \
  --dir "$root/out/bench-service"
rm -rf "$root/out/bench-service"

echo "== The same with features on the wire (geometric verification of every loop closure)"
CYCLONEDDS_URI="file://$root/deploy/cyclonedds-loopback.xml" \
  "$fabmap" --log-level warn bench-service --places 10000 --robots 1,4,16 --seconds 20 \
  --features --dir "$root/out/bench-service"
rm -rf "$root/out/bench-service"
