#!/bin/bash
# Compares two builds of the granular command on the shipped scenes:
#   1. the state hash after a fixed number of collisions (equal hashes: the
#      same trajectory to the bit);
#   2. collision rates of `granular bench` cases, interleaved (old, new, old,
#      new, ...) so that load from other jobs falls on both alike; the ratio
#      new/old is reported per pair and as the median.
# Usage: bench/compare_old_new.sh OLD_GRANULAR NEW_GRANULAR [PAIRS] [CASE...]
# OLD_LIBDIR / NEW_LIBDIR (env): where each build's shared libraries are.
set -u
old=$1 new=$2 pairs=${3:-3}
shift 3 || shift $#
cases=("$@")
[ ${#cases[@]} -eq 0 ] && cases=(chute-w50 periodic-eta0.72-n1000 periodic-eta0.72-n10000)
here=$(cd "$(dirname "$0")/.." && pwd)
run_old() { LD_LIBRARY_PATH=${OLD_LIBDIR:-} "$old" "$@"; }
run_new() { LD_LIBRARY_PATH=${NEW_LIBDIR:-} "$new" "$@"; }
echo "# state hashes after 100000 collisions (old new same?)"
for s in "$here"/data/scenes/*.toml; do
  a=$(run_old run "$s" --collisions 100000 -q 2>/dev/null | sed -n 's/^state hash: *//p')
  b=$(run_new run "$s" --collisions 100000 -q 2>/dev/null | sed -n 's/^state hash: *//p')
  echo "$(basename "$s") ${a:-none} ${b:-none} $([ "$a" = "$b" ] && echo same || echo DIFFERENT)"
done
# Periodic gases above the sizes of the shipped scenes: 40000 grains (the
# heap's large-N branches) from random addition, 3e5 collisions.
s=$here/data/scenes/periodic-elastic.toml
gas=(--scene-set grains.count=40000 --scene-set domain.width=800 --scene-set domain.height=800 --collisions 300000 -q)
a=$(run_old run "$s" "${gas[@]}" 2>/dev/null | sed -n 's/^state hash: *//p')
b=$(run_new run "$s" "${gas[@]}" 2>/dev/null | sed -n 's/^state hash: *//p')
echo "gas-40000 ${a:-none} ${b:-none} $([ "$a" = "$b" ] && echo same || echo DIFFERENT)"
echo "# interleaved bench: collisions per CPU second (old new new/old)"
for c in "${cases[@]}"; do
  ratios=()
  for ((k = 0; k < pairs; k++)); do
    ro=$(run_old bench --case "$c" --min-time ${MIN_TIME:-1} --json | python3 -c 'import json,sys; print(json.loads(sys.stdin.readline())["collisions_per_cpu_second"])')
    rn=$(run_new bench --case "$c" --min-time ${MIN_TIME:-1} --json | python3 -c 'import json,sys; print(json.loads(sys.stdin.readline())["collisions_per_cpu_second"])')
    r=$(python3 -c "print(f'{$rn/$ro:.3f}')")
    ratios+=("$r")
    echo "$c pair $k: $ro $rn $r"
  done
  echo "$c median new/old: $(printf '%s\n' "${ratios[@]}" | sort -n | awk '{a[NR]=$1} END {print (NR%2 ? a[(NR+1)/2] : (a[NR/2]+a[NR/2+1])/2)}')"
done
