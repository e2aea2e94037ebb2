#!/usr/bin/env bash
# Ensemble throughput at 1 and 2 MPI ranks (docs/scaling.md, "Cost").
#
#   tools/measure-scaling.sh [--granular EXE] [--replicas R] [--collisions N] [--out DIR]
#
# Runs the same ensemble of the W = 50 chute (the paper's estimators) on one
# rank and on two (mpirun -n 2), checks the merged results are identical,
# and prints wall time, the replicas' CPU seconds, collisions per wall second,
# the merge's share and the results' size per replica.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
G=${GRANULAR:-$ROOT/build/tools/granular}
R=4
C=1e6
OUT=$(mktemp -d)
while [[ $# -gt 0 ]]; do
  case "$1" in
    --granular) G=$2; shift ;;
    --replicas) R=$2; shift ;;
    --collisions) C=$2; shift ;;
    --out) OUT=$2; shift ;;
    *) echo "measure-scaling.sh: unknown option $1" >&2; exit 2 ;;
  esac
  shift
done
SCENE=$ROOT/data/scenes/chute-w50-mu0.9-p0.5.toml
ARGS=(--replicas "$R" --transient 1e6 --collisions "$C" --estimators profiles,stress,energy,fabric
      --set window=1 --set slices=100 --quiet)
MPIRUN=(mpirun --oversubscribe)
[[ $(id -u) -eq 0 ]] && MPIRUN+=(--allow-run-as-root)
# CPU seconds (user + system) of everything a command ran, children included.
cpu_of() { local t; t=$( { TIMEFORMAT='%U %S'; time "$@" >/dev/null; } 2>&1 | tail -1); echo "$t" | awk '{print $1 + $2}'; }
measure() {  # NAME RANKS
  local t0 t1 cpu
  rm -rf "$OUT/$1"
  t0=$(date +%s.%N)
  if [[ $2 -eq 1 ]]; then cpu=$(cpu_of "$G" ensemble "$SCENE" "${ARGS[@]}" --out "$OUT/$1")
  else cpu=$(cpu_of "${MPIRUN[@]}" -n "$2" "$G" ensemble "$SCENE" "${ARGS[@]}" --out "$OUT/$1"); fi
  t1=$(date +%s.%N)
  /usr/bin/python3 - "$OUT/$1" "$2" "$t0" "$t1" "$cpu" <<'PY'
import json, glob, os, sys
d, ranks, t0, t1, cpu = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5])
runs = [json.load(open(f)) for f in glob.glob(d + "/replicas/*.json")]
coll = sum(r["collisions"] + r.get("transient_collisions", 0) for r in runs)
size = sum(os.path.getsize(f) for f in glob.glob(d + "/replicas/*.h5")) / len(runs)
wall = t1 - t0
print(f"| {ranks} | {wall:.1f} | {cpu:.1f} | {coll / cpu / 1e6:.2f} M | {coll / wall / 1e6:.2f} M | {size / 1e6:.2f} MB | {os.path.getsize(d + '/ensemble.h5') / 1e6:.2f} MB |")
PY
}
echo "| ranks | wall s | CPU s (all processes) | collisions / CPU s | collisions / wall s | results per replica | merged |"
echo "|---|---|---|---|---|---|---|"
measure one 1
measure two 2
/usr/bin/python3 - "$OUT" <<'PY'
import sys, h5py, numpy as np
d = sys.argv[1]
a, b = h5py.File(d + "/one/ensemble.h5"), h5py.File(d + "/two/ensemble.h5")
same = True
def cmp(name, obj):
    global same
    if isinstance(obj, h5py.Dataset) and name.startswith("estimators"):
        x, y = obj[...], b[name][...]
        same = same and x.shape == y.shape and (np.array_equal(x, y, equal_nan=True) if x.dtype.kind == "f" else np.array_equal(x, y))
a.visititems(cmp)
print(f"\nmerged results identical on 1 and 2 ranks: {same}")
PY
echo "granular merge of the $R replica files alone: $(cpu_of "$G" merge "$OUT"/one/replicas/r*.h5 --out "$OUT/merge-only.h5") CPU s"
