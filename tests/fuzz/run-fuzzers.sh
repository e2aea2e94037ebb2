#!/usr/bin/env bash
# Runs every libFuzzer target for a fixed time on a seed corpus made from the
# shipped files; fails (exit 1) on the first target that finds a crash, a
# sanitizer report, an escaped exception, an allocation over 1 GiB or an
# input that takes over 10 s. docs/reliability.md, "Sanitizers and fuzzing".
#
#   tests/fuzz/run-fuzzers.sh GRANULAR FUZZ_BUILD_DIR [SECONDS_EACH]
#
# GRANULAR: a `granular` command (any build) that records the seed stream,
# checkpoint and results files. The inputs that fail are kept in
# FUZZ_BUILD_DIR/fuzz-findings/ (reproduce:
# GRANULAR_FUZZ_BASE=FUZZ_BUILD_DIR/fuzz-seeds/X FUZZ_BUILD_DIR/tests/fuzz/fuzz_X FILE).
set -euo pipefail
G=$1
B=$2
SECONDS_EACH=${3:-20}
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
SEEDS="$B/fuzz-seeds"
WORK="$B/fuzz-corpus"
FINDINGS="$B/fuzz-findings"
rm -rf "$SEEDS" "$WORK"
mkdir -p "$SEEDS"/{scene,stream,checkpoint,results} "$FINDINGS"
for t in scene stream checkpoint results; do mkdir -p "$WORK/$t"; done

# Seeds: the shipped scenes; a box of 20 grains recorded (minimal and full
# profiles, keyframes every 100 rows), its checkpoint and results; a chute's
# checkpoint (sieve and injection state).
cp "$ROOT"/data/scenes/*.toml "$SEEDS/scene/"
BOX="$ROOT/data/scenes/box-inelastic.toml"
"$G" run "$BOX" --scene-set grains.count=20 -n 300 -q --record "$SEEDS/stream/minimal.h5" --profile minimal \
  --keyframe-every 100 --checkpoint "$SEEDS/checkpoint/box.h5" -e free-times --out "$SEEDS/results/free-times.h5" >/dev/null
"$G" run "$BOX" --scene-set grains.count=20 -n 100 -q --record "$SEEDS/stream/full.h5" --profile full >/dev/null
"$G" run "$BOX" --scene-set grains.count=20 -n 300 -q -e profiles --out "$SEEDS/results/profiles.h5" >/dev/null
"$G" run "$ROOT/data/scenes/chute-w50-mu0.9-p0.5.toml" -n 200 -q --checkpoint "$SEEDS/checkpoint/chute.h5" >/dev/null

export ASAN_OPTIONS=${ASAN_OPTIONS:-abort_on_error=1:detect_leaks=1}
export LSAN_OPTIONS=${LSAN_OPTIONS:-suppressions=$ROOT/tests/fuzz/lsan.supp}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
failed=0
for t in scene stream checkpoint results; do
  log="$B/fuzz-$t.log"
  # The scene target mutates TOML text from the shipped scenes; the file
  # targets run edit scripts (h5_mutate.hpp) on the recorded base files.
  if [[ $t == scene ]]; then
    corpus=("$WORK/$t" "$SEEDS/$t")
  else
    corpus=("$WORK/$t")
  fi
  echo "== fuzz_$t: ${SECONDS_EACH} s, $(ls "$SEEDS/$t" | wc -l) base files"
  if GRANULAR_FUZZ_BASE="$SEEDS/$t" "$B/tests/fuzz/fuzz_$t" -max_total_time="$SECONDS_EACH" -timeout=10 \
      -rss_limit_mb=2048 -malloc_limit_mb=1024 -print_final_stats=1 -artifact_prefix="$FINDINGS/$t-" \
      "${corpus[@]}" >"$log" 2>&1; then
    grep -E "^stat::number_of_executed_units|^stat::peak_rss_mb" "$log" | tr '\n' ' '
    echo
  else
    failed=1
    echo "fuzz_$t found a failure (log: $log; input kept in $FINDINGS):"
    grep -E "ERROR|runtime error|fuzz: |Test unit written|SUMMARY|==[0-9]+==" "$log" | head -20
  fi
done
rm -f "${TMPDIR:-/tmp}"/granular-fuzz-*
exit "$failed"
