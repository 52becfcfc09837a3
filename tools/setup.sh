#!/usr/bin/env bash
# Installs the Debian 12 packages the project builds and tests with. Idempotent: when every
# package is already installed it does nothing (no network), so it is cheap to call first.
set -euo pipefail

PACKAGES=(
  cmake g++ make pkg-config
  cyclonedds-dev cyclonedds-tools
  libeigen3-dev libopencv-dev
  libprotobuf-dev protobuf-compiler
  libspdlog-dev libfmt-dev liblmdb-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  libcli11-dev libyaml-cpp-dev libmatio-dev
  time  # /usr/bin/time, for tools/bench.sh
  jq    # the tests parse the eval reports (JSON)
  # The interoperability test: a client on eProsima Fast DDS, types from fastddsgen.
  libfastrtps-dev libfastcdr-dev fastddsgen fastdds-tools
  # Real photographs used to train the vocabulary (disjoint from the test sequence):
  # opencv-doc, and the packages of the photographs listed in tools/training-photos.txt.
  opencv-doc mate-backgrounds lomiri-wallpapers-16.04 lxqt-themes palapeli-data scratch
  sddm-theme-maldives puzzle-jigsaw
  # DDS Security certificates (deploy/security/), loopback captures and the netem test.
  openssl tcpdump iproute2 nftables
  # The web view of the server (cpp-httplib), and its tests: Prometheus' promtool parses
  # /metrics, headless Chromium renders the page.
  libcpp-httplib-dev prometheus chromium
  # The sanitizer build and the fuzzers (tools/test.sh): clang with libFuzzer's runtime.
  clang libclang-rt-14-dev
)

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || { echo "setup: need root or sudo to install: ${missing[*]}" >&2; exit 1; }
  SUDO="sudo"
fi
echo "setup: installing ${missing[*]}"
$SUDO apt-get update -q
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
