#!/bin/bash
# Huge pages at large N (docs/performance.md, "Huge pages at large N"): the
# same `granular` binary with the engine's huge-page advice off
# (GRANULAR_HUGE_PAGES=0) and on, alternately, on warmed-up periodic gases
# (the bench's lattice gas at eta = 0.72, written as scene files; 20
# collisions per grain at N = 1e5, 10 at 1e6, checkpointed once in DIR).
# Prints one line per run: round, N, advice, collisions per CPU second.
#
#   bench/huge_pages_pairs.sh build/tools/granular DIR [ROUNDS] [N ...]
set -euo pipefail
G=$(realpath "$1")
DIR=$2
ROUNDS=${3:-4}
shift $(($# < 3 ? $# : 3))
SIZES=("$@")
((${#SIZES[@]})) || SIZES=(100000 1000000)
mkdir -p "$DIR"
cd "$DIR"
for n in "${SIZES[@]}"; do
  [[ -f warm-$n.h5 ]] && continue
  # The geometry of `granular bench`'s periodic_gas(0.72, n) (tools/granular/cmd_bench.cpp).
  /usr/bin/python3 - "$n" <<'EOF'
import math, sys
n = int(sys.argv[1]); eta = 0.72; row = math.sqrt(3) / 2
ny = max(int(round(math.sqrt(n / row) / 2.0)) * 2, 2); nx = (n + ny - 1) // ny
a = math.sqrt(n * math.pi / eta / (nx * ny * row)); W = nx * a; H = ny * a * row
open(f"gas-{n}.toml", "w").write(f"""[scene]
name = "bench periodic gas"
seed = 1
[domain]
kind = "periodic"
width = {W!r}
height = {H!r}
gravity = [0.0, 0.0]
[grains]
count = {n}
eps_d = 0.0
[collisions]
mu = 1.0
mu_wall = 1.0
collapse_model = "none"
[sieve]
enabled = false
[injection]
height = {H / 2!r}
[init]
kind = "lattice"
temperature = 1.0
spacing = {a / 2.0 * (1 - 1e-9)!r}
""")
EOF
  per=$((n >= 1000000 ? 10 : 20))
  "$G" run "gas-$n.toml" --collisions $((per * n)) --checkpoint "warm-$n.h5" >/dev/null
done
for r in $(seq "$ROUNDS"); do
  for n in "${SIZES[@]}"; do
    for hp in 0 1; do
      rate=$(GRANULAR_HUGE_PAGES=$hp "$G" run --resume "warm-$n.h5" --collisions 1e6 |
        awk -F: '/collisions per cpu second/ {gsub(/ /, "", $2); print $2}')
      echo "round $r N=$n huge_pages=$hp collisions_per_cpu_s=$rate load=$(cut -d' ' -f1 /proc/loadavg)"
    done
  done
done
