#!/usr/bin/env python3
"""Independent check of tests/data/regression_alkylation.json (the blessed closed-loop steps of
tests/controllers.rs::closed_loop_steps_match_stored_reference).

Runs the same eight closed loops (alkylation; original, pod-tpwl-3, subspace, nn; mpc and
empc; 3 steps, horizon 5; surrogates fitted on the study's training data) through the CLI
twice: with the casadi backend (the wheel's Ipopt 3.14, the route the test uses) and with
`--backend ipopt-debian` (Debian's Ipopt 3.11, a different IPOPT build and linear-solver
stack), and compares both with the stored inputs and objectives.

Usage: scripts/check_regression_reference.py [--bin target/release/mpc-compare] [--work DIR]
Exit status 1 when a route differs from the stored values by more than 1e-6 relative (the
regression test's tolerance) or a step fails.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TOL = 1e-6


def rel(a, b):
    return abs(a - b) / max(abs(b), 1.0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default=os.path.join(ROOT, "target/release/mpc-compare"))
    ap.add_argument("--work", default=None, help="cache and output directory (default: a temporary one)")
    args = ap.parse_args()
    work = args.work or tempfile.mkdtemp(prefix="regression-check-")
    os.makedirs(work, exist_ok=True)
    ref = json.load(open(os.path.join(ROOT, "tests/data/regression_alkylation.json")))
    bad = 0
    print("| loop | backend | max input diff | max NLP objective diff | accumulated diff |")
    print("|---|---|---|---|---|")
    for key, want in ref.items():
        model, ctrl = key.split("/")
        for backend in ["casadi", "ipopt-debian"]:
            out = os.path.join(work, f"{model}-{ctrl}-{backend}.json")
            cmd = [args.bin, "solve", "--plant", "alkylation", "--model", model, "--controller", ctrl,
                   "--steps", "3", "--horizon", "5", "--backend", backend,
                   "--out-dir", os.path.join(work, "cache"), "--out", out]
            r = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, OMP_NUM_THREADS="1"))
            if r.returncode != 0:
                print(f"{key} {backend}: {' '.join(cmd)} failed: {r.stderr.strip()}", file=sys.stderr)
                bad += 1
                continue
            got = json.load(open(out))["result"]
            steps = got["steps"]
            if len(steps) != len(want["u"]) or any(s["outcome"]["fallback"] for s in steps):
                print(f"{key} {backend}: {len(steps)} steps or a fallback", file=sys.stderr)
                bad += 1
                continue
            du = max(rel(s["u"][j], w[j]) for s, w in zip(steps, want["u"]) for j in range(len(w)))
            do = max(rel(s["outcome"]["objective"], w) for s, w in zip(steps, want["objective"]))
            da = rel(got["accumulated_objective"], want["accumulated"])
            print(f"| {key} | {backend} | {du:.1e} | {do:.1e} | {da:.1e} |")
            if max(du, do, da) > TOL:
                bad += 1
    if bad:
        print(f"check_regression_reference: {bad} route(s) disagree with the stored values", file=sys.stderr)
        sys.exit(1)
    print(f"check_regression_reference: both routes within {TOL:g} of the stored values")


if __name__ == "__main__":
    main()
