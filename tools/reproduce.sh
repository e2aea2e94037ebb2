#!/usr/bin/env bash
# Reproduce Denniston & Li (1999): run the paper's scenes with every estimator
# the figures need, fit, and build the report (docs/reproduce.md).
#
#   tools/reproduce.sh [--quick] [--out DIR] [--jobs N] [--granular EXE]
#   tools/reproduce.sh --vary [--out DIR] [--jobs N] [--collisions N] [--transient N]
#   (also --seed S: every run with this seed instead of the scenes' own)
#
# Full mode: the paper's statistics, 1e8 collisions discarded + 1e9 tracked,
# for W = 50 (mu = 0.9, p = 0.5) and for W = 100 (Fig. 2a).
# --quick: 2e6 + 3e6 (W = 50) and 2e6 + 1.5e6 (W = 100): about 1 minute on 2
# idle cores (measured: 48 CPU seconds in all), every figure and a table of
# finite numbers (not the paper's precision).
# --vary: short runs of the W = 50 chute with the parameters the paper does
# not state changed one at a time (gravity, injection velocity and height,
# grain count = column height, ceiling), each reported, tabulated in DIR/vary.md.
#
# DIR/report.md gets the exact commands and their wall times; DIR/index.html,
# DIR/table.json and DIR/*.png are written by `granular report`. Each step's
# output is in DIR/STEP.log; stderr gets each step's start and end and, every
# GRANULAR_PROGRESS_EVERY seconds (default 30), the latest progress line of
# each running step.
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
MODE=full
OUT=""
JOBS=2
GRANULAR=${GRANULAR:-}
VARY_COLLISIONS=""
VARY_TRANSIENT=""
SEED=()

die() { echo "reproduce.sh: $*" >&2; exit 2; }
while [[ $# -gt 0 ]]; do
  case "$1" in
    --quick) MODE=quick ;;
    --vary) MODE=vary ;;
    --out) [[ $# -ge 2 ]] || die "--out needs a directory"; OUT=$2; shift ;;
    --jobs) [[ $# -ge 2 && $2 =~ ^[1-9][0-9]*$ ]] || die "--jobs needs a positive integer"; JOBS=$2; shift ;;
    --granular) [[ $# -ge 2 ]] || die "--granular needs the executable"; GRANULAR=$2; shift ;;
    --collisions) [[ $# -ge 2 ]] || die "--collisions needs a count"; VARY_COLLISIONS=$2; shift ;;
    --seed) [[ $# -ge 2 && $2 =~ ^[0-9]+$ ]] || die "--seed needs an unsigned integer"; SEED=(--seed "$2"); shift ;;
    --transient) [[ $# -ge 2 ]] || die "--transient needs a count"; VARY_TRANSIENT=$2; shift ;;
    -h|--help) sed -n '2,23p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) die "unknown argument $1 (see --help)" ;;
  esac
  shift
done
OUT=${OUT:-reproduce-$MODE}
if [[ -z "$GRANULAR" ]]; then
  for c in "$ROOT/build/tools/granular" "$(command -v granular || true)"; do
    if [[ -n "$c" && -x "$c" ]]; then GRANULAR=$c; break; fi
  done
fi
[[ -n "$GRANULAR" && -x "$GRANULAR" ]] || die "no granular executable (build it, or pass --granular EXE)"
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
SCENES="$ROOT/data/scenes"

# Every estimator the figures use; those this build lacks are skipped with a
# note (their figures then say "not measured").
WANTED=(profiles stress fabric energy free-times diffusion correlation)
AVAILABLE=$("$GRANULAR" estimate --list | awk '{print $1}')
ESTIMATORS=""
for e in "${WANTED[@]}"; do
  if grep -qx -- "$e" <<<"$AVAILABLE"; then ESTIMATORS+="${ESTIMATORS:+,}$e"
  else echo "reproduce.sh: note: estimator '$e' is not in this build; its figures will say 'not measured'" >&2; fi
done

MD="$OUT/report.md"
: >"$OUT/commands.log"
# Progress: every command writes a progress line to its log every
# GRANULAR_PROGRESS_EVERY seconds (default 30, 0: none; docs/cli.md "Progress"),
# and this script repeats each running step's latest line on stderr as often.
export GRANULAR_PROGRESS_EVERY=${GRANULAR_PROGRESS_EVERY:-30}
EVERY=${GRANULAR_PROGRESS_EVERY%.*}
[[ $EVERY =~ ^[0-9]+$ ]] || EVERY=30
[[ $EVERY -eq 0 && $GRANULAR_PROGRESS_EVERY != 0 ]] && EVERY=1

# run NAME CMD...: runs the command with its output in NAME.log, records it and its wall time.
run() {
  local name=$1; shift
  local t0 t1 rc=0 pid waited=0
  t0=$(date +%s.%N)
  echo "reproduce.sh: $name: started ($(( $(date +%s) - T_START )) s in; log $OUT/$name.log)" >&2
  "$@" >"$OUT/$name.log" 2>&1 &
  pid=$!
  while kill -0 "$pid" 2>/dev/null; do
    sleep 1
    waited=$((waited + 1))
    if [[ $EVERY -gt 0 && $((waited % EVERY)) -eq 0 ]] && kill -0 "$pid" 2>/dev/null; then
      echo "reproduce.sh: $name: ${waited} s: $(tail -n 1 "$OUT/$name.log" 2>/dev/null | cut -c1-200)" >&2
    fi
  done
  wait "$pid" || rc=$?
  t1=$(date +%s.%N)
  echo "reproduce.sh: $name: done in $(awk -v a="$t0" -v b="$t1" 'BEGIN{printf "%.0f", b - a}') s (exit $rc)" >&2
  if [[ $rc -ne 0 ]]; then
    echo "reproduce.sh: $name failed (exit status $rc): $OUT/$name.log:" >&2
    tail -n 3 "$OUT/$name.log" >&2
    return 1
  fi
  printf '%s\t%s\t%s\n' "$name" "$(awk -v a="$t0" -v b="$t1" 'BEGIN{printf "%.1f", b - a}')" "$*" >>"$OUT/commands.log"
}

# simulate TAG SCENE TRANSIENT COLLISIONS WINDOW: one run with every estimator.
simulate() {  # TAG SCENE TRANSIENT COLLISIONS WINDOW [extra run options]
  local tag=$1 scene=$2 transient=$3 collisions=$4 window=$5
  shift 5
  run "run-$tag" "$GRANULAR" run "$scene" "$@" --transient "$transient" --collisions "$collisions" \
    --estimators "$ESTIMATORS" --set slices=100 --set window="$window" \
    --set free-times.region=-10,10,60,130 \
    --out "$OUT/$tag.h5" --checkpoint "$OUT/$tag-state.h5" --summary "$OUT/$tag-summary.json" "${SEED[@]}"
}

# parallel: runs the given functions' command lines, at most JOBS at a time.
parallel() {
  local pids=() status=0
  for cmd in "$@"; do
    eval "$cmd" & pids+=($!)
    if [[ ${#pids[@]} -ge $JOBS ]]; then wait "${pids[0]}" || status=1; pids=("${pids[@]:1}"); fi
  done
  for p in "${pids[@]}"; do wait "$p" || status=1; done
  return $status
}

write_md_table() {  # table.json -> markdown rows
  /usr/bin/python3 - "$1" <<'EOF'
import json, sys
t = json.load(open(sys.argv[1]))
f = lambda v: "—" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))
print("| quantity | paper | ours | error | converged | agrees |\n|---|---|---|---|---|---|")
for r in t:
    print(f"| {r['name']} | {f(r['paper'])} | {f(r['value'])} | {f(r['error'])} | {f(r.get('converged'))} "
          f"| {r.get('verdict', f(r['agrees']))} |")
EOF
}

T_START=$(date +%s)
if [[ $MODE == full || $MODE == quick ]]; then
  if [[ $MODE == full ]]; then
    # free-times: flights starting near the centre of the dense column
    # (x in [-10, 10], y in [60, 130]: ~25% of all flights); the raw values
    # for the ML fit are a uniform sample of 1e6 of them (the default raw_cap).
    T50=1e8; C50=1e9; W50WIN=5; T100=1e8; C100=1e9; W100WIN=5; FITQ=()
  else
    T50=2e6; C50=3e6; W50WIN=0.5; T100=2e6; C100=1.5e6; W100WIN=0.5; FITQ=(--quick)
  fi
  echo "== $MODE: W = 50 ($T50 + $C50) and W = 100 ($T100 + $C100), estimators $ESTIMATORS, into $OUT" >&2
  parallel "simulate w50 '$SCENES/chute-w50-mu0.9-p0.5.toml' $T50 $C50 $W50WIN" \
           "simulate w100 '$SCENES/chute-w100-mu0.9-p0.5.toml' $T100 $C100 $W100WIN"
  if [[ $MODE == quick ]]; then
    run fit "$GRANULAR" fit "$OUT/w50.h5" --json "$OUT/fit.json" --quick || true
  else
    run fit "$GRANULAR" fit "$OUT/w50.h5" --json "$OUT/fit.json" || true
  fi
  FIT=()
  [[ -s "$OUT/fit.json" ]] && FIT=(--fit "$OUT/fit.json")
  [[ $MODE == quick ]] && FIT+=(--quick)
  run report "$GRANULAR" report "$OUT/w50.h5" --compare "$OUT/w100.h5" --checkpoint "$OUT/w50-state.h5" \
    --summary "$OUT/w50-summary.json" "${FIT[@]}" --out "$OUT"
  {
    echo "# Denniston & Li (1999) reproduced ($MODE mode)"
    echo
    echo "Page: [index.html](index.html); numbers: [table.json](table.json). $(date -u +%Y-%m-%dT%H:%MZ), $("$GRANULAR" --version), $(nproc) cores."
    echo
    echo "## Commands and wall times"
    echo
    echo '| step | wall s | command |'
    echo '|---|---|---|'
    awk -F'\t' '{printf "| %s | %s | `%s` |\n", $1, $2, $3}' "$OUT/commands.log"
    echo
    echo "Total wall time: $(( $(date +%s) - T_START )) s."
    echo
    echo "## Table"
    echo
    write_md_table "$OUT/table.json"
    echo
    echo "## Figures"
    echo
    for f in "$OUT"/fig*.png; do echo "![$(basename "$f" .png)]($(basename "$f"))"; done
  } >"$MD"
  echo "== done in $(( $(date +%s) - T_START )) s: $OUT/index.html, $MD" >&2
  exit 0
fi

# --- --vary: the parameters the paper does not state -----------------------------------
VT=${VARY_TRANSIENT:-2e6}
VC=${VARY_COLLISIONS:-3e6}
BASE="$SCENES/chute-w50-mu0.9-p0.5.toml"
# Each variant is the base scene with keys set on the command line
# (`granular run --scene-set TABLE.KEY=VALUE`, validated like the file and
# recorded in the results' /run): VARIANT_<name> holds its assignments.
declare -A VARIANT
VARIANT[base]=""
# g only sets the time unit once the injection speed and the TC time scale
# with it (v ~ sqrt(g), t ~ 1/sqrt(g)): g2-scaled must agree with base.
VARIANT[g2-scaled]="domain.gravity=[0.0,-2.0] injection.velocity=[0.0,-7.0710678118654755] collisions.tc=7.0710678118654755e-05"
VARIANT[inject-v10]="injection.velocity=[0.0,-10.0]"
VARIANT[inject-h200]="injection.height=200.0"
VARIANT[ceiling400]="domain.height=400.0 injection.height=300.0"   # the W = 100 geometry
VARIANT[grains2600]="grains.count=2600"
VARIANT[grains2200]="grains.count=2200"
# A column about 270 high, so that (0, 133) is its middle and (0, 180) near
# its top, as the paper describes them (the lattice start needs the ceiling).
VARIANT[tall4200]="grains.count=4200 domain.height=500.0 injection.height=400.0"
NAMES=(base g2-scaled inject-v10 inject-h200 ceiling400 grains2600 grains2200 tall4200)
echo "== vary: ${#NAMES[@]} variants of the W = 50 chute, $VT + $VC collisions each, into $OUT" >&2
vary_one() {
  local n=$1 sets=()
  for kv in ${VARIANT[$n]}; do sets+=(--scene-set "$kv"); done
  simulate "$n" "$BASE" "$VT" "$VC" 0.5 "${sets[@]}" &&
    run "report-$n" "$GRANULAR" report "$OUT/$n.h5" --checkpoint "$OUT/$n-state.h5" \
      --summary "$OUT/$n-summary.json" --out "$OUT/$n"
}
cmds=()
for n in "${NAMES[@]}"; do cmds+=("vary_one $n"); done
parallel "${cmds[@]}" || echo "reproduce.sh: some variants failed (see their logs; vary.md marks them)" >&2
/usr/bin/python3 - "$OUT" "${NAMES[@]}" >"$OUT/vary.md" <<'EOF'
import json, sys, os
out, names = sys.argv[1], sys.argv[2:]
tables, failed = {}, {}
for n in names:
    p = os.path.join(out, n, "table.json")
    if os.path.exists(p):
        tables[n] = {r["name"]: r for r in json.load(open(p))}
    else:
        log = os.path.join(out, f"run-{n}.log")
        failed[n] = open(log).read().strip().splitlines()[-1] if os.path.exists(log) else "not run"
ref = next(iter(tables.values()), None)
if ref is None:
    sys.exit("reproduce.sh: every variant failed")
keys = [k for k in ref if not k.startswith(("collisions", "passes"))] + ["passes_through_system"]
def f(n, k):
    if n not in tables:
        return "failed"
    r = tables[n][k]
    return "—" if r["value"] is None else (f"{r['value']:.3g}" + (f" ± {r['error']:.2g}" if r["error"] is not None else ""))
print("| quantity | paper | " + " | ".join(names) + " |")
print("|---|---|" + "---|" * len(names))
for k in keys:
    print(f"| {k} | {ref[k]['paper']} | " + " | ".join(f(n, k) for n in names) + " |")
for n, why in failed.items():
    print(f"\n{n} failed: {why}")
EOF
{
  echo "# Unstated parameters varied ($VT + $VC collisions each)"
  echo
  cat "$OUT/vary.md"
  echo
  echo '| step | wall s | command |'
  echo '|---|---|---|'
  awk -F'\t' '{printf "| %s | %s | `%s` |\n", $1, $2, $3}' "$OUT/commands.log"
} >"$MD"
echo "== done in $(( $(date +%s) - T_START )) s: $OUT/vary.md" >&2
