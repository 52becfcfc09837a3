#!/usr/bin/env bash
# The test command: installs what it needs, then
#   1. the release build (g++) and every test, with CTest;
#   2. the sanitizer build (clang, AddressSanitizer + UndefinedBehaviorSanitizer, with the
#      libFuzzer targets): the unit and integration suites again, and a short run of each
#      fuzzer (docs/RELIABILITY.md). FABMAP_SANITIZE=0 skips it.
# Usage: tools/test.sh [ctest arguments...]   (given to both CTest runs)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bash "$root/tools/setup.sh"
build="${FABMAP_BUILD_DIR:-$root/build}"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo
cmake --build "$build" -j"$(nproc)"
# Tests run side by side, one per core: a service suite's tests share one DDS domain and take
# turns (RESOURCE_LOCK in tests/CMakeLists.txt); the rest keep to their own directories.
(cd "$build" && ctest -j"$(nproc)" --output-on-failure --timeout 900 "$@")

[ "${FABMAP_SANITIZE:-1}" = 0 ] && exit 0
sanitize="${FABMAP_SANITIZE_BUILD_DIR:-$root/build-sanitize}"
# -O1: the sanitizers' usual trade between build time and speed. The Fast DDS interop and
# the install test add nothing under the sanitizers (no code of ours they do not run above).
cmake -S "$root" -B "$sanitize" -DCMAKE_BUILD_TYPE=Debug -DCMAKE_C_COMPILER=clang \
  -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_CXX_FLAGS_DEBUG="-O1 -g" -DCMAKE_C_FLAGS_DEBUG="-O1 -g" \
  -DFABMAP_FUZZ=ON -DFABMAP_INTEROP_TESTS=OFF -DFABMAP_INSTALL_TEST=OFF
cmake --build "$sanitize" -j"$(nproc)"
# Any report fails the test that triggered it; leaks are reported at exit.
export ASAN_OPTIONS=detect_leaks=1:strict_string_checks=1:detect_stack_use_after_return=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
# eval.rtabmap_samples is the same engine path as store.real_sequence_roundtrip on the same
# images; the soak runs shorter (its figures come from the release build).
cd "$sanitize"
FABMAP_SOAK_SECONDS=20 FABMAP_FAILOVER_KILLS=8 ctest -j"$(nproc)" --output-on-failure --timeout 900 -E '^eval\.rtabmap_samples$' "$@"
