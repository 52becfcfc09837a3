#!/usr/bin/env bash
# `cmake --install` of this build into a fresh prefix, then a project outside the tree
# (tests/install_consumer) finds it with find_package(fabmap), builds and runs.
# Usage: install_consumer.sh BUILD_DIR WORKDIR
set -euo pipefail
build=$1 work=$2
root=$(cd "$(dirname "$0")/.." && pwd)
rm -rf "$work" && mkdir -p "$work"
cmake --install "$build" --prefix "$work/prefix" > "$work/install.log"
cmake -S "$root/tests/install_consumer" -B "$work/consumer" -DCMAKE_PREFIX_PATH="$work/prefix" \
  -DCMAKE_BUILD_TYPE=Release > "$work/configure.log"
cmake --build "$work/consumer" -j2 > "$work/build.log"
"$work/consumer/consumer" "$work/map.db"
[ -x "$work/prefix/bin/fabmap" ] && "$work/prefix/bin/fabmap" db check "$work/map.db"
