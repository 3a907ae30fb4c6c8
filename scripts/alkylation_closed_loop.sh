#!/usr/bin/env bash
# Every alkylation model with both controllers (the study's MPC_A and EMPC_A rows), one
# `solve` per row; prints the one-row tables. Usage: scripts/alkylation_closed_loop.sh [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1
out=${1:-results}
bin=target/release/mpc-compare
cargo build --release -q
for ctrl in mpc empc; do
  for m in original tpwl-3 tpwl-5 pod-tpwl-3 pod-tpwl-5 subspace nn; do
    "$bin" solve --plant alkylation --model "$m" --controller "$ctrl" --out-dir "$out" --out "$out/closed-loop-alkylation-$m-$ctrl.json" 2>/dev/null | tail -1
  done
done
