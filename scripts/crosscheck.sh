#!/usr/bin/env bash
# Every cross-check of issue 7 on a small set of cases, with a verdict table.
#
#   NLPs: HS071 (written by CasADi-Python) and one closed-loop step per case, exported by
#         `mpc-compare solve --export`, solved by four routes -- our solve in the loop, this
#         crate's reload (nlp-solve --backend casadi), Debian's Ipopt 3.11 driven from Rust
#         (nlp-solve --backend ipopt-debian) and CasADi's Python interface
#         (scripts/crosscheck_casadi.py) -- and compared by `mpc-compare crosscheck`
#         (objective 1e-8 relative, solution 1e-6, same status).
#   Simulator (our TR-BDF2 against CasADi's CVODES) and identification (subspace ID against
#   nfoursid, POD against numpy's SVD): the test binaries tests/simulator_crosscheck.rs and
#   tests/ident_crosscheck.rs, run by `cargo test`, not repeated here.
#
# Usage: scripts/crosscheck.sh [--short] [--out DIR]
#   --short   original models only, short horizons (what CI runs; about a minute)
#   default   also the study's horizons and surrogate rows (trains the surrogates into
#             results/ on first use: several minutes)
# Exit status 1 when any pair disagrees or any check fails.
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1

short=0
out=target/crosscheck
while [ $# -gt 0 ]; do
  case "$1" in
    --short) short=1 ;;
    --out) out="$2"; shift ;;
    *) echo "error: unknown argument '$1' (usage: scripts/crosscheck.sh [--short] [--out DIR])" >&2; exit 2 ;;
  esac
  shift
done

cargo build --release --quiet
bin=target/release/mpc-compare
rm -rf "$out"
mkdir -p "$out"
summary="$out/summary.md"
failures=0
echo "| case | A | B | objective difference | verdict |" > "$summary"
echo "|---|---|---|---|---|" >> "$summary"

# compare CASE A B [report-only]: one row of the summary, the verdict table in $out/CASE/*.txt.
# A report-only case is a nonconvex NLP where two IPOPT builds may stop at different local
# optima: its disagreement is shown, not counted.
compare() {
  local case="$1" a="$2" b="$3" mode="${4:-}" name
  name="$(basename "$a" .json)-vs-$(basename "$b" .json)"
  local verdict=agree
  if ! "$bin" crosscheck "$a" "$b" > "$out/$case/$name.txt" 2>&1; then
    if [ "$mode" = report-only ]; then
      verdict="differ (report only: nonconvex, local optima)"
    else
      verdict=DISAGREE
      failures=$((failures + 1))
    fi
  fi
  local diff
  diff="$(grep '^| objective' "$out/$case/$name.txt" | cut -d'|' -f5 | xargs || true)"
  echo "| $case | $(basename "$a" .json) | $(basename "$b" .json) | $diff | $verdict |" >> "$summary"
}

# solve_all CASE INSTANCE: the three instance routes beside the instance
solve_all() {
  local case="$1" inst="$2"
  "$bin" nlp-solve "$inst" --backend casadi --out "$out/$case/casadi-rust.json" 2>/dev/null
  "$bin" nlp-solve "$inst" --backend ipopt-debian --out "$out/$case/ipopt-debian.json" 2>/dev/null
  python3 scripts/crosscheck_casadi.py "$inst" "$out/$case/casadi-python.json" 2>/dev/null
}

echo "== NLP cross-checks"
mkdir -p "$out/hs071"
python3 scripts/hs071_instance.py "$out/hs071"
solve_all hs071 "$out/hs071/hs071.json"
compare hs071 "$out/hs071/casadi-rust.json" "$out/hs071/ipopt-debian.json"
compare hs071 "$out/hs071/casadi-rust.json" "$out/hs071/casadi-python.json"

# plant model controller horizon ("-": the study's) [report-only]
cases=("alkylation original empc 5" "bsm1 original empc 4")
if [ "$short" = 0 ]; then
  # The alkylation POD-TPWL-3 EMPC step is nonconvex (softmax-blended pieces): from the same
  # cold start the wheel's Ipopt 3.14 and Debian's 3.11 stop at different local optima
  # (objective -4770.7 vs -4806.3, 156 vs 169 iterations), so its Debian pair is report-only.
  cases+=("alkylation original mpc -" "alkylation original empc -" "bsm1 original empc -"
          "alkylation pod-tpwl-3 empc - report-only" "alkylation nn empc -"
          "alkylation subspace mpc -" "bsm1 pod-tpwl-4 empc -" "bsm1 subspace mpc -")
fi
for spec in "${cases[@]}"; do
  read -r plant model controller horizon mode <<< "$spec"
  [ "$horizon" = - ] && horizon=
  case="$plant-$model-$controller${horizon:+-h$horizon}"
  echo "-- $case"
  args=(solve --plant "$plant" --model "$model" --controller "$controller" --steps 1
        --export "$out/$case")
  [ -n "$horizon" ] && args+=(--horizon "$horizon")
  "$bin" "${args[@]}" > /dev/null 2> "$out/$case.log" || { cat "$out/$case.log" >&2; exit 1; }
  mv "$out/$case/step0.result.json" "$out/$case/in-loop.json"
  solve_all "$case" "$out/$case/step0.json"
  # Same libcasadi and Ipopt: must agree to the last bit, whatever the problem.
  compare "$case" "$out/$case/in-loop.json" "$out/$case/casadi-rust.json"
  compare "$case" "$out/$case/in-loop.json" "$out/$case/casadi-python.json"
  compare "$case" "$out/$case/in-loop.json" "$out/$case/ipopt-debian.json" "$mode"
done

# The simulator (TR-BDF2 vs CVODES) and identification (subspace ID vs nfoursid, POD vs numpy)
# cross-checks are the test binaries simulator_crosscheck and ident_crosscheck, which
# `cargo test` (and so CI) already runs: `cargo test --release --test simulator_crosscheck
# --test ident_crosscheck -- --nocapture` prints their figures.

cat "$summary"
if [ "$failures" -gt 0 ]; then
  echo "crosscheck.sh: $failures check(s) disagree (details in $out)" >&2
  exit 1
fi
echo "crosscheck.sh: every check agrees (details in $out)"
