#!/usr/bin/env bash
# granular — install the dependencies (Debian 12 packages), build, and run the
# main job: the paper's W = 50 chute (data/scenes/chute-w50-mu0.9-p0.5.toml)
# through its transient into a steady flow, with a closing summary.
#
#   ./setup.sh                 # everything
#   SKIP_APT=1 ./setup.sh      # packages already installed
#   JOBS=4 BUILD_DIR=build ./setup.sh
set -euo pipefail
cd "$(dirname "$0")"

PACKAGES=(
  build-essential cmake ninja-build pkg-config
  libeigen3-dev libgsl-dev libboost-dev libhdf5-dev libceres-dev
  libgtest-dev libgmock-dev libbenchmark-dev libcli11-dev libtomlplusplus-dev nlohmann-json3-dev
  libopenmpi-dev openmpi-bin
  python3-h5py python3-numpy python3-matplotlib
  clang libclang-rt-14-dev clang-tidy clang-format  # sanitizer/fuzzer build, static analysis, format check (run-tests.sh)
)

if [[ "${SKIP_APT:-0}" != 1 ]]; then
  SUDO=""
  if [[ $(id -u) -ne 0 ]]; then SUDO="sudo"; fi
  echo "== installing Debian packages: ${PACKAGES[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${PACKAGES[@]}" >/dev/null
fi

BUILD_DIR=${BUILD_DIR:-build}
JOBS=${JOBS:-$(nproc)}
echo "== configuring and building in $BUILD_DIR"
cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$BUILD_DIR" -j "$JOBS"

echo "== main job: the W = 50 chute (mu = 0.9, p = 0.5), 5e6 collisions of transient, 5e6 measured"
"$BUILD_DIR"/tools/granular run data/scenes/chute-w50-mu0.9-p0.5.toml \
  --transient 5000000 --collisions 5000000 --summary "$BUILD_DIR"/main-job-summary.json
echo "== summary as JSON: $BUILD_DIR/main-job-summary.json"
