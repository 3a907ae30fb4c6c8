#!/usr/bin/env bash
# What CI runs on a clean clone (and what a developer can run locally): setup, format and lint
# checks, the README's test command, then the README's quick-start command in its short form.
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1
export CARGO_TERM_COLOR=never

bash scripts/setup.sh
# The single-node Slurm cluster that tests/slurm.rs submits to (under CI that test fails
# rather than skips when the cluster is down); stopped at the end if this run started it.
if ! bash scripts/slurm-local.sh status >/dev/null 2>&1; then
  trap 'bash scripts/slurm-local.sh stop' EXIT
fi
bash scripts/slurm-local.sh start
cargo fmt --all -- --check
cargo clippy --workspace --all-targets --release -- -D warnings
# The README's test command. A test binary that exits 0 in the middle of its run (Debian's MPI
# stub turns MUMPS' MPI_ABORT into exit status 0) would pass unseen: every binary that started
# must also print its result line.
mkdir -p target
cargo test --workspace --release 2>&1 | tee target/ci-test.log
started=$(grep -cE '^ +(Running|Doc-tests) ' target/ci-test.log)
finished=$(grep -c '^test result: ' target/ci-test.log)
if [ "$started" -ne "$finished" ]; then
    echo "ci: $started test binaries started but $finished printed a result; see target/ci-test.log" >&2
    exit 1
fi
echo "ci: all $finished test binaries reported a result"
# The NLP cross-checks (four routes) in their short form (the simulator and identification
# cross-checks are test binaries, run above):
bash scripts/crosscheck.sh --short --out target/ci-crosscheck
# The README's main command in its quick form (output under target/ so the tree stays clean),
# checked for every table and figure and for its numbers against stored values, and the BSM1
# reference simulation checked against tests/data/bsm1.json:
cargo run --release -- reproduce --quick --out target/ci-reproduce
python3 scripts/check_reproduce.py target/ci-reproduce
cargo run --release -- simulate --plant bsm1 --days 200 --out target/ci-bsm1.json
python3 scripts/check_bsm1_simulation.py target/ci-bsm1.json
