#!/usr/bin/env python3
"""Check the BSM1 200-day open-loop simulation CI writes
(`mpc-compare simulate --plant bsm1 --days 200 --out FILE`) against the reference values of
tests/data/bsm1.json (a verbatim copy of shared/models/bsm1.json; see tests/data/SOURCES.md).

Usage: scripts/check_bsm1_simulation.py FILE

Tolerances, each from its source (shared/models/bsm1.md §11-§12.8):
- effluent composition and TSS, settler TSS profile: the 15-digit MATLAB values after 200 d,
  matched by the independent simulation to 7.1e-9 / 8e-12; 1e-6 relative (what §12.8 says a
  test can assert; our integrator runs at rtol = atol = 1e-6);
- AE, PE, ME at the final state: functions of the inputs only, equal to bsm2-python's
  evaluation_ss.csv; 1e-12 relative;
- EQ, SP, OCI at the final state against the independent steady-state values: 1e-6 relative
  (they inherit the concentrations' accuracy);
- run averages over the 200 d with constant inputs: AE, PE, ME equal the instantaneous values
  (the trapezoid of a constant; 1e-12 relative), the period is 200 d.
Exit status 1 with one line per violation.
"""
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NAMES = ["SI", "SS", "XI", "XS", "XBH", "XBA", "XP", "SO", "SNO", "SNH", "SND", "XND", "SALK"]


def main():
    if len(sys.argv) != 2:
        print(__doc__)
        return 2
    sim = json.loads(Path(sys.argv[1]).read_text())
    ref = json.loads((ROOT / "tests/data/bsm1.json").read_text())
    steady = ref["reference_steady_state_open_loop"]
    indep = ref["steady_state_performance_indices_independent_check"]
    problems = []
    worst = {}

    def check(group, name, got, want, tol):
        e = abs(got - want) / abs(want)
        worst[group] = max(worst.get(group, 0.0), e)
        if not e <= tol:
            problems.append(f"{group} {name}: {got!r} vs reference {want!r} (relative {e:.1e} > {tol:g})")

    if sim.get("plant") != "bsm1" or sim.get("duration") != 200.0:
        problems.append(f"not a 200-day BSM1 simulation: plant {sim.get('plant')}, duration {sim.get('duration')}")
    names = sim["output_names"]
    y = sim["trajectory"]["y"][-1]
    at = {n: v for n, v in zip(names, y)}
    for c in NAMES:
        check("effluent", c, at[f"{c}_e"], steady["effluent"][c], 1e-6)
    check("effluent", "TSS", at["TSS_L1"], steady["effluent"]["TSS"], 1e-6)
    for i, want in enumerate(steady["settler_TSS_top_to_bottom"]):
        check("settler TSS", f"layer {i + 1}", at[f"TSS_L{i + 1}"], want, 1e-6)
    final = sim["performance"]["final_instantaneous"]
    for k, key, tol in [
        ("ae", "AE_kWh_per_d (BSM1 2008: SO_sat/1800*sum V KLa)", 1e-12),
        ("pe", "PE_kWh_per_d (0.004Qa+0.008Qr+0.05Qw)", 1e-12),
        ("me", "ME_kWh_per_d", 1e-12),
        ("eq", "EQ_kgPU_per_d (B: SS2 COD1 NKj30 NO10 BOD5_2)", 1e-6),
        ("sp", "SP_kg_per_d (= TSS_u*Qw/1000 at steady state)", 1e-6),
        ("oci", "OCI (AE+PE+5SP+3EC+ME, EC=0)", 1e-6),
    ]:
        check("final indices", k.upper(), final[k], indep[key], tol)
    avg = sim["performance"]["run_average"]
    if avg["period"] != 200.0:
        problems.append(f"run average over {avg['period']} d, expected 200")
    for k in ["ae", "pe", "me"]:
        check("run averages (constant inputs)", k.upper(), avg[k], final[k], 1e-12)
    for msg in problems:
        print(f"check_bsm1_simulation: {msg}")
    summary = ", ".join(f"{g} {e:.1e}" for g, e in worst.items())
    if problems:
        print(f"check_bsm1_simulation: {len(problems)} violation(s); max relative differences: {summary}")
        return 1
    print(f"check_bsm1_simulation: {sys.argv[1]} matches tests/data/bsm1.json; max relative differences: {summary}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
