#!/usr/bin/env bash
# Parallel efficiency of `sweep run`: one 20-unit alkylation sweep (original model, tracking and
# economic MPC, horizons 6..15, 5 steps; no data or surrogate to build, so every unit is a
# closed loop only) run with -j 1 and with -j 2, wall times and their ratio printed. Run it on
# an otherwise idle machine: the ratio means little while other builds or runs compete for the
# cores.
# Usage: scripts/bench_sweep.sh [--smoke] [WORK_DIR]
#   --smoke: the same steps on 4 one-step units, to check that the script works (the times and
#            the ratio then mean nothing).
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1
smoke=0
if [ "${1:-}" = "--smoke" ]; then smoke=1; shift; fi
work=${1:-$(mktemp -d)}
bin=target/release/mpc-compare
cargo build --release -q
mkdir -p "$work"
if [ "$smoke" = 1 ]; then
  horizons="6, 7"; steps=1
else
  horizons="6, 7, 8, 9, 10, 11, 12, 13, 14, 15"; steps=5
fi
cat > "$work/bench.toml" <<SPEC
name = "bench-20"
[axes]
plant = ["alkylation"]
controller = ["mpc", "empc"]
horizon = [$horizons]
[fixed]
steps = $steps
SPEC
declare -A wall
for j in 1 2; do
  dir="$work/j$j"
  rm -rf "$dir"
  "$bin" sweep plan "$work/bench.toml" --out "$dir" >/dev/null 2>&1
  start=$(date +%s.%N)
  if ! "$bin" sweep run "$dir" --executor local -j "$j" 2>"$dir.log"; then
    echo "bench_sweep: the -j $j run failed; see $dir.log" >&2
    exit 1
  fi
  end=$(date +%s.%N)
  grep -q ", 0 failed" "$dir.log" || { echo "bench_sweep: units failed, see $dir.log" >&2; exit 1; }
  wall[$j]=$(awk -v a="$start" -v b="$end" 'BEGIN { print b - a }')
  printf -- '-j %s: %.1f s (%s)\n' "$j" "${wall[$j]}" "$(tail -n 1 "$dir.log")"
done
ratio=$(awk -v a="${wall[1]}" -v b="${wall[2]}" 'BEGIN { print a / b }')
if [ "$smoke" = 1 ]; then
  printf 'smoke run: the script works (ratio %.2f on 4 one-step units means nothing)\n' "$ratio"
else
  printf 'speed-up -j 2 / -j 1: %.2f (measured %s with scripts/bench_sweep.sh on %s, %s CPUs)\n' \
    "$ratio" "$(date -u +%F)" "$(hostname -s)" "$(getconf _NPROCESSORS_ONLN)"
fi
