#!/usr/bin/env bash
# granular — the whole test suite: unit, physics validation, tools, and a
# custom driver built against the installed CMake package. Run ./setup.sh first.
#
# Stages, each closed by a line "== STAGE: N s" (wall time): format, build,
# unit and physics tests, the installed package (command, plug-in, validation
# tests), clang-tidy, then (GRANULAR_SANITIZERS=0 skips them) one clang
# ASan/UBSan build for the sanitizer tests and the fuzzers, and fuzzing.
set -euo pipefail
cd "$(dirname "$0")"
BUILD_DIR=${BUILD_DIR:-build}
JOBS=${JOBS:-$(nproc)}
STAGE_START=$SECONDS
stage_done() {
  echo "== $1: $((SECONDS - STAGE_START)) s"
  STAGE_START=$SECONDS
}

# Formatting: every tracked C++ file as the repository's .clang-format
# (clang-format 14, Debian 12's) writes it. Fix with `clang-format -i FILE`.
CLANG_FORMAT=${CLANG_FORMAT:-clang-format}
command -v "$CLANG_FORMAT" >/dev/null || { echo "$CLANG_FORMAT not found (./setup.sh installs it)" >&2; exit 1; }
if git rev-parse --is-inside-work-tree >/dev/null 2>&1; then
  mapfile -t CXX_FILES < <(git ls-files '*.cpp' '*.hpp' '*.h' '*.cc')
else
  mapfile -t CXX_FILES < <(find libgranular estimators tools testing tests bench examples \
    -name '*.cpp' -o -name '*.hpp' -o -name '*.h' -o -name '*.cc' | sort)
fi
if ! FORMAT_OUT=$("$CLANG_FORMAT" --dry-run --Werror "${CXX_FILES[@]}" 2>&1); then
  echo "not formatted as .clang-format says ($("$CLANG_FORMAT" --version)); run clang-format -i on:" >&2
  grep -oE '^[^:]+:[0-9]+:[0-9]+: (error|warning)' <<<"$FORMAT_OUT" | cut -d: -f1 | sort -u | sed 's/^/  /' >&2
  grep -vE '^[^:]+:[0-9]+:[0-9]+: (error|warning)' <<<"$FORMAT_OUT" | grep -E 'error|rror:' | head -5 >&2 || true
  exit 1
fi
stage_done "format (${#CXX_FILES[@]} files)"

cmake --build "$BUILD_DIR" -j "$JOBS"
stage_done build
ctest --test-dir "$BUILD_DIR" --output-on-failure -j "$JOBS"
stage_done ctest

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
stage_done "installed command: run, fit, report at $STAGE"

# A plug-in estimator built against the installed package
# (examples/estimator_plugin), loaded by the installed command: online in
# `run`, offline in `estimate` on the recorded stream, and by the search path
# in `merge` of the two results.
cmake -S examples/estimator_plugin -B "$BUILD_DIR/estimator_plugin" -G Ninja \
  -DCMAKE_PREFIX_PATH="$STAGE" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$BUILD_DIR/estimator_plugin" >/dev/null
P="$BUILD_DIR/estimator_plugin/libsieve_impact.so"
"$G" run "$STAGE/share/granular/scenes/chute-w50-mu0.9-p0.5.toml" --transient 3e5 --collisions 3e5 -q \
  --plugin "$P" --estimators sieve-impact --set window=0.1 --record "$W/plugin-run.h5" --out "$W/plugin-a.h5" >/dev/null 2>&1
"$G" estimate "$W/plugin-run.h5" --plugin "$P" --estimators sieve-impact --set window=0.1 -q \
  --out "$W/plugin-b.h5" >/dev/null 2>&1
GRANULAR_PLUGIN_PATH="$BUILD_DIR/estimator_plugin" "$G" merge "$W/plugin-a.h5" "$W/plugin-b.h5" \
  --out "$W/plugin-ab.h5" >/dev/null
if "$G" merge "$W/plugin-a.h5" --out "$W/plugin-x.h5" 2>/dev/null; then
  echo "merge of a plug-in's results without the plug-in should fail" >&2; exit 1
fi
stage_done "plug-in estimator: run, estimate, merge with the installed command"

# Validation tests of a user's own, built against the installed package with
# granular::testing (examples/validation_test).
cmake -S examples/validation_test -B "$BUILD_DIR/validation_test" -G Ninja \
  -DCMAKE_PREFIX_PATH="$STAGE" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$BUILD_DIR/validation_test" >/dev/null
"$BUILD_DIR/validation_test/validation_test" --gtest_brief=1
stage_done "validation tests against the installed granular::testing"

# Static analysis (.clang-tidy; docs/reliability.md, "Static analysis"): the
# sources under TIDY_DIRS in the compile database of $BUILD_DIR, JOBS files at
# a time, with the diagnostics of their own headers. Any finding fails, but
# for the known ones of tests/clang-tidy-known.txt (functions still to be
# split; "FILE: warning: MESSAGE [CHECK]", no line numbers); a known finding
# that is gone fails too, so that the list stays exact and only shrinks.
TIDY_DIRS=${TIDY_DIRS:-libgranular|estimators|tools|testing}
command -v run-clang-tidy-14 >/dev/null || { echo "run-clang-tidy-14 not found (./setup.sh installs clang-tidy)" >&2; exit 1; }
TIDY_LOG="$BUILD_DIR/clang-tidy.log"
run-clang-tidy-14 -p "$BUILD_DIR" -quiet -j "$JOBS" -header-filter="/($TIDY_DIRS)/.*\.hpp$" "/($TIDY_DIRS)/" 2>&1 |
  sed 's/\x1b\[[0-9;]*m//g' >"$TIDY_LOG" || true
grep -E ': (warning|error):' "$TIDY_LOG" | sed -E "s|^$PWD/||; s|^([^:]*):[0-9]+:[0-9]+: |\1: |" | LC_ALL=C sort -u \
  >"$BUILD_DIR/clang-tidy-findings.txt" || true
grep -E "^($TIDY_DIRS)/" tests/clang-tidy-known.txt | LC_ALL=C sort -u >"$BUILD_DIR/clang-tidy-known.txt" || true
TIDY_NEW=$(LC_ALL=C comm -23 "$BUILD_DIR/clang-tidy-findings.txt" "$BUILD_DIR/clang-tidy-known.txt")
TIDY_GONE=$(LC_ALL=C comm -13 "$BUILD_DIR/clang-tidy-findings.txt" "$BUILD_DIR/clang-tidy-known.txt")
if [[ -n "$TIDY_NEW" || -n "$TIDY_GONE" ]]; then
  [[ -z "$TIDY_NEW" ]] || printf 'clang-tidy: new findings (fix them; full log: %s):\n%s\n' "$TIDY_LOG" "$TIDY_NEW" >&2
  [[ -z "$TIDY_GONE" ]] || printf 'clang-tidy: gone from the known list (remove them from tests/clang-tidy-known.txt):\n%s\n' \
    "$TIDY_GONE" >&2
  exit 1
fi
stage_done "clang-tidy ($(grep -c '^clang-tidy-14 ' "$TIDY_LOG" || true) files under $TIDY_DIRS, $(wc -l <"$BUILD_DIR/clang-tidy-known.txt") known findings)"

# Sanitizers (docs/reliability.md, "Sanitizers and fuzzing"): one clang tree,
# $SAN_DIR, with ASan + UBSan and libFuzzer's coverage on every library (-O1,
# asserts on). From it: the unit and stream tests under the sanitizers, then
# the libFuzzer targets run FUZZ_SECONDS each on seeds made from the shipped
# files. On by default (CI); GRANULAR_SANITIZERS=0 skips both for a quick local run.
if [[ "${GRANULAR_SANITIZERS:-1}" != 0 ]]; then
  LAUNCHER=()
  if command -v ccache >/dev/null; then LAUNCHER=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache); fi
  SAN_DIR=${SAN_DIR:-build-san}
  CC=clang CXX=clang++ cmake -S . -B "$SAN_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Debug -DCMAKE_CXX_FLAGS_DEBUG="-O1 -gline-tables-only" \
    -DCMAKE_C_FLAGS_DEBUG="-O1 -gline-tables-only" -DGRANULAR_FUZZ=ON "${LAUNCHER[@]}" >/dev/null
  SAN_TESTS=(scene_test engine_edge_test estimator_blocking_test estimator_conformance_test stream_test)
  cmake --build "$SAN_DIR" -j "$JOBS" --target granular_cli fuzzers "${SAN_TESTS[@]}"
  stage_done "sanitizer build (clang, ASan + UBSan + fuzzer coverage) in $SAN_DIR"
  for t in "${SAN_TESTS[@]}"; do
    ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
      "$SAN_DIR/tests/$t" --gtest_brief=1
  done
  stage_done "ASan/UBSan: ${SAN_TESTS[*]} passed"
  tests/fuzz/run-fuzzers.sh "$BUILD_DIR/tools/granular" "$SAN_DIR" "${FUZZ_SECONDS:-12}"
  stage_done "fuzzing: no finding"
fi
echo "== all tests passed: $SECONDS s in all"
