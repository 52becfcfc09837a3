#!/usr/bin/env bash
# The main job. Sets up and builds; trains a vocabulary on real photographs Debian ships
# (opencv-doc); makes two simulated robots whose camera images come from other photographs
# of that package, cropped and warped along overlapping routes (exact ground truth); starts
# the map server; streams both robots at once over DDS (loopback) and prints their loop
# closures live; restarts the server to show the map reloads; ends with a summary and
# pictures in out/demo/. With ../shared/data present it also scores the real RTAB-Map
# sample sequence.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build="${FABMAP_BUILD_DIR:-$root/build}"
# FABMAP_DEMO_BUILT=1 (the demo as a CTest test): the build is done, and other tests may be
# running from it, so it is neither set up nor configured again.
if [ "${FABMAP_DEMO_BUILT:-0}" != 1 ]; then
  bash "$root/tools/setup.sh"
  cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo >/dev/null
  cmake --build "$build" -j"$(nproc)" --target fabmap
fi
fabmap="$build/cli/fabmap"
out="${FABMAP_DEMO_OUT:-$root/out/demo}"
rm -rf "$out" && mkdir -p "$out"
export CYCLONEDDS_URI="file://$root/deploy/cyclonedds-loopback.xml"  # DDS stays on 127.0.0.1
domain=42
server_pid=
trap '[ -n "$server_pid" ] && kill "$server_pid" 2>/dev/null || true' EXIT

echo "== 1. photographs Debian ships (opencv-doc, wallpaper and game packages): 127 to train on,"
echo "      24 others for the robots' world"
bash "$root/tools/world-photos.sh" train "$out/train"
bash "$root/tools/world-photos.sh" world "$out/world"
echo "== 2. train: SIFT vocabulary (5000 words, 500 features per image), Chow-Liu tree, sampling set"
"$fabmap" --log-level warn train --images "$out/train" --out "$out/model.fabmap" \
  --crops 8 --seed 1
echo "== 3. two robots' routes: alpha drives a loop and part of it again; bravo drives the"
echo "      second half of alpha's loop, then a branch road nobody has seen"
"$fabmap" make-routes --photos "$out/world" --out "$out/routes"

echo "== 4. the map server (database $out/map.db, DDS domain $domain, loopback only)"
cat > "$out/server.yaml" <<EOF
domain: $domain
name: demo-server
model: model.fabmap
database: map.db
filter: {method: bailout}
http: {port: 0}   # the read-only web view, on 127.0.0.1 and any free port (docs/WEB.md)
EOF
"$fabmap" serve --config "$out/server.yaml" 2> "$out/server.log" &
server_pid=$!
web=
for _ in $(seq 100); do
  web=$(grep -o 'web view on http://[0-9.:]*/' "$out/server.log" | head -1 | cut -d' ' -f4) || true
  [ -n "$web" ] && break
  sleep 0.1
done
echo "   the map live in a browser, while the demo runs: ${web:-(the web view did not start)}"

echo "== 5. both robots stream at 5 Hz; bravo starts 5 s after alpha, which is then ahead of"
echo "      it on the shared half of the loop (loop closures live)"
"$fabmap" stream --robot alpha --images "$out/routes/alpha" --domain $domain --rate 5 \
  --out "$out/replies-alpha.csv" 2>&1 | sed -u 's/^/  [alpha] /' &
alpha=$!
sleep 5
"$fabmap" stream --robot bravo --images "$out/routes/bravo" --domain $domain --rate 5 \
  --out "$out/replies-bravo.csv" 2>&1 | sed -u 's/^/  [bravo] /'
wait $alpha
if [ -n "$web" ] && command -v chromium >/dev/null; then
  sleep 1.5  # the view publishes every 100 ms; the page's history ticks every second
  chromium --headless --no-sandbox --disable-gpu --hide-scrollbars --window-size=1400,1100 \
    --user-data-dir="$out/.chromium" --virtual-time-budget=6000 \
    --screenshot="$out/web-view.png" "$web" >/dev/null 2>&1 &&
    echo "   the web view after both routes: $out/web-view.png" || true
  rm -rf "$out/.chromium"
fi

echo "== 6. restart: stop the server, start it again; the map reloads from the database"
kill -TERM "$server_pid"; wait "$server_pid" || true
"$fabmap" db stats "$out/map.db" | sed 's/^/  /'
"$fabmap" serve --config "$out/server.yaml" 2>> "$out/server.log" &
server_pid=$!
sleep 1
grep "loaded" "$out/server.log" | tail -1 | sed 's/^/  server: /'
echo "   bravo asks where it is for its first 6 images again (localize only):"
"$fabmap" stream --robot bravo --images "$out/routes/bravo" --domain $domain --rate 0 --stop 6 \
  --localize-only --out "$out/replies-after-restart.csv" 2>&1 | sed -u 's/^/  [bravo] /'
kill -TERM "$server_pid"; wait "$server_pid" || true
server_pid=

echo "== 7. scores and pictures"
"$fabmap" route-report --routes "$out/routes" --replies alpha="$out/replies-alpha.csv" \
  --replies bravo="$out/replies-bravo.csv" --model "$out/model.fabmap" --out "$out" |
  tee "$out/summary.md"
"$fabmap" --log-level warn eval --model "$out/model.fabmap" --images "$out/routes/combined" \
  --gt "$out/routes/combined-gt.csv" --report "$out/report-routes.json" --plot "$out/pr-routes.png" \
  --method full --compare bailout --label "full (exact sparse)"
recall() { sed -n "s/^  \"recall_at_100_precision\": \([0-9.]*\),/\1/p" "$1"; }
bail=$(sed -n 's/.*"comparison": .*"recall_at_100_precision": \([0-9.]*\).*/\1/p' "$out/report-routes.json")
awk -v f="$(recall "$out/report-routes.json")" -v b="$bail" 'BEGIN {
  printf "routes as one sequence: recall at 100%% precision %.1f%% (exact), %.1f%% (bail-out)\n", 100 * f, 100 * b }' |
  tee -a "$out/summary.md"
first_revisit=$(head -n 1 "$out/routes/combined-gt.csv" | cut -d, -f1)
"$fabmap" --log-level warn explain --model "$out/model.fabmap" --images "$out/routes/combined" \
  --query "$first_revisit" --out "$out/race"

data="$root/../shared/data/rtabmap-samples"
# FABMAP_DEMO_REAL=0 skips it (CI: eval.rtabmap_samples scores that sequence already).
if [ -f "$data/samples_GT.bmp" ] && [ "${FABMAP_DEMO_REAL:-1}" != 0 ]; then
  echo "== 8. the real RTAB-Map sample sequence (../shared/data)"
  bash "$root/tools/training-images.sh" "$out/train-all" > /dev/null
  "$fabmap" --log-level warn train --images "$out/train-all" --out "$out/model-all.fabmap" \
    --crops 8 --seed 1
  for mode in loop-closure new-place; do
    "$fabmap" --log-level warn eval --model "$out/model-all.fabmap" --images "$data" \
      --gt "$data/samples_GT.bmp" --mode "$mode" --report "$out/report-rtabmap-$mode.json" \
      --plot "$out/pr-rtabmap-$mode.png" --method full --compare bailout
    awk -v m="$mode" -v r="$(recall "$out/report-rtabmap-$mode.json")" \
      'BEGIN { printf "rtabmap-samples, %s mode: recall at 100%% precision %.1f%%\n", m, 100 * r }' |
      tee -a "$out/summary.md"
  done
fi
echo "== done: summary in $out/summary.md; pictures: routes.png (Fig. 3), matched-*.png"
echo "   (Figs. 6/7), pr-routes.png (full vs bail-out), race-*.png (Fig. 2), web-view.png (the page)"
# The demo is also a CI test (demo.main_job): it must have produced what it announces, and
# the loop closures it reports must be right.
for f in summary.md routes.png pr-routes.png replies-alpha.csv replies-bravo.csv; do
  [ -s "$out/$f" ] || { echo "demo: $out/$f was not written" >&2; exit 1; }
done
ls "$out"/matched-*.png "$out"/race-*.png > /dev/null ||
  { echo "demo: the matched-pair or race pictures were not written" >&2; exit 1; }
grep -q "loop closure" "$out/summary.md" ||
  { echo "demo: the summary reports no loop closures" >&2; exit 1; }
# What issue 12 asks of the demo at its defaults: no false loop closure, and most revisits
# closed (85.2% when written; the floor leaves a closure's room for the robots' timing, which
# decides how their observations interleave in the shared map).
summary=$(grep -m1 -o 'All robots: [0-9]* correct loop closures, [0-9]* false: .*recall [0-9.]*%' \
  "$out/summary.md" || true)
false_closures=$(sed -n 's/.* closures, \([0-9]*\) false.*/\1/p' <<< "$summary")
recall_pct=$(sed -n 's/.*recall \([0-9.]*\)%.*/\1/p' <<< "$summary")
[ -n "$false_closures" ] && [ -n "$recall_pct" ] ||
  { echo "demo: the summary's totals line is missing or changed" >&2; exit 1; }
[ "$false_closures" -eq 0 ] ||
  { echo "demo: $false_closures false loop closures (a SLAM back end would act on them)" >&2; exit 1; }
awk -v r="$recall_pct" 'BEGIN { exit !(r >= 80) }' ||
  { echo "demo: recall of revisits fell to $recall_pct% (below 80%)" >&2; exit 1; }
