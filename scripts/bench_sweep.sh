#!/usr/bin/env bash
# Parallel efficiency of `sweep run`: one 20-unit alkylation sweep (original model, tracking and
# economic MPC, horizons 6..15, 5 steps; no data or surrogate to build, so every unit is a
# closed loop only) run with -j 1 and with -j 2, wall times and their ratio printed. Run it on
# an otherwise idle machine: the ratio means little while other builds or runs compete for the
# cores.
# Usage: scripts/bench_sweep.sh [WORK_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1
work=${1:-$(mktemp -d)}
bin=target/release/mpc-compare
cargo build --release -q
mkdir -p "$work"
cat > "$work/bench.toml" <<'SPEC'
name = "bench-20"
[axes]
plant = ["alkylation"]
controller = ["mpc", "empc"]
horizon = [6, 7, 8, 9, 10, 11, 12, 13, 14, 15]
[fixed]
steps = 5
SPEC
declare -A wall
for j in 1 2; do
  dir="$work/j$j"
  rm -rf "$dir"
  "$bin" sweep plan "$work/bench.toml" --out "$dir" 2>/dev/null
  start=$(date +%s.%N)
  "$bin" sweep run "$dir" --executor local -j "$j" 2>/dev/null
  end=$(date +%s.%N)
  wall[$j]=$(echo "$end - $start" | bc -l)
  printf -- '-j %s: %.1f s\n' "$j" "${wall[$j]}"
done
printf 'speed-up -j 2 / -j 1: %.2f (measured %s with scripts/bench_sweep.sh)\n' \
  "$(echo "${wall[1]} / ${wall[2]}" | bc -l)" "$(date -u +%F)"
