#!/bin/bash
# Instructions and simulated branch mispredictions per pair collision of one
# build of the granular command on one scene (cachegrind, no cache model):
# (count at N2 - count at N1) / (N2 - N1) for `granular run SCENE --collisions N`,
# which removes the start-up and initial-state cost.
# Usage: bench/instructions_per_collision.sh GRANULAR SCENE [N1 N2]
# LIBDIR (env): where that build's shared libraries are, if not its own.
set -eu
bin=$1 scene=$2 n1=${3:-50000} n2=${4:-150000}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
count() {
  LD_LIBRARY_PATH=${LIBDIR:-} valgrind --tool=cachegrind --cache-sim=no --branch-sim=yes \
    --cachegrind-out-file="$tmp/cg.out" "$bin" run "$scene" --collisions "$1" -q > /dev/null 2> "$tmp/err"
  ir=$(sed -n 's/.*I *refs: *\([0-9,]*\).*/\1/p' "$tmp/err" | tr -d ,)
  mp=$(sed -n 's/.*Mispredicts: *\([0-9,]*\).*/\1/p' "$tmp/err" | tr -d ,)
  echo "$ir $mp"
}
read -r i1 m1 < <(count "$n1")
read -r i2 m2 < <(count "$n2")
python3 -c "d = $n2 - $n1; print(f'instructions/collision {($i2 - $i1) / d:.0f}  mispredictions/collision {($m2 - $m1) / d:.1f}')"
