#!/usr/bin/env bash
# granular — the whole test suite: unit, physics validation, tools, and a
# custom driver built against the installed CMake package. Run ./setup.sh first.
set -euo pipefail
cd "$(dirname "$0")"
BUILD_DIR=${BUILD_DIR:-build}
JOBS=${JOBS:-$(nproc)}

cmake --build "$BUILD_DIR" -j "$JOBS"
ctest --test-dir "$BUILD_DIR" --output-on-failure -j "$JOBS"

# The installed package: install into a staging prefix, build the example
# driver against it with find_package(granular), and run it.
STAGE="$PWD/$BUILD_DIR/stage"
cmake --install "$BUILD_DIR" --prefix "$STAGE" >/dev/null
cmake -S examples/custom_driver -B "$BUILD_DIR/custom_driver" -G Ninja \
  -DCMAKE_PREFIX_PATH="$STAGE" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$BUILD_DIR/custom_driver" >/dev/null
"$BUILD_DIR/custom_driver/custom_driver" "$STAGE/share/granular/scenes/chute-w50-mu0.9-p0.5.toml" 200000

# The installed command at the staging prefix (relative RPATH, its scenes and
# scripts found beside it): run with estimators, fit, report.
G="$STAGE/bin/granular"
W="$BUILD_DIR/stage-run"
rm -rf "$W" && mkdir -p "$W"
"$G" --version
"$G" run "$STAGE/share/granular/scenes/chute-w50-mu0.9-p0.5.toml" --transient 3e5 --collisions 3e5 -q \
  --estimators profiles,stress,energy,free-times --set slices=100 --out "$W/results.h5" >/dev/null
"$G" fit "$W/results.h5" --quick --json "$W/fit.json" >/dev/null
"$G" report "$W/results.h5" --fit "$W/fit.json" --quick --out "$W/report" >/dev/null
test -s "$W/report/table.json"
echo "== installed command: run, fit, report at $STAGE"
echo "== all tests passed"
