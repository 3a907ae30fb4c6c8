#!/usr/bin/env python3
"""Solve an exported NLP instance with CasADi's Python interface and write the result.

Usage: scripts/crosscheck_casadi.py [--repeat K] INSTANCE.json RESULT.json

INSTANCE.json follows mpc-compare/nlp-instance/v1 (written by `mpc-compare solve --export DIR`
or by the cross-check tests): a CasADi-serialized Function nlp(x, p) -> (f, g) beside it, plus
bounds, parameters, initial guess (and multipliers) and the nlpsol options. The Function is
called on fresh Python symbols (SX, or MX for MX-built functions) and handed to a new nlpsol
with the same options, so CasADi's Python front end builds its own derivatives of the same NLP.
RESULT.json follows mpc-compare/nlp-result/v1 (backend "casadi-python"). With --repeat K the
same solver solves the instance K times from the same start: the result is the first solve's,
t_wall_total the shortest of the K (what `mpc-compare bench --baseline casadi-python` compares).
"""
import json
import os
import platform
import sys
import time

import casadi as ca


def violation(x, g, lbx, ubx, lbg, ubg):
    worst = 0.0
    for v, lo, hi in list(zip(x, lbx, ubx)) + list(zip(g, lbg, ubg)):
        worst = max(worst, lo - v, v - hi, 0.0)
    return worst


def floats(values, default):
    """JSON has no infinity: the instance writes an absent bound as null."""
    return [default if v is None else float(v) for v in values]


def main():
    args = sys.argv[1:]
    repeat = 1
    if len(args) == 4 and args[0] == "--repeat":
        try:
            repeat = int(args[1])
        except ValueError:
            repeat = 0
        if repeat < 1:
            print(f"error: --repeat takes a positive integer, got {args[1]!r}", file=sys.stderr)
            return 2
        args = args[2:]
    if len(args) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    path, out = args
    with open(path) as f:
        inst = json.load(f)
    if inst.get("schema") != "mpc-compare/nlp-instance/v1":
        print(f"error: {path}: not an mpc-compare/nlp-instance/v1 file", file=sys.stderr)
        return 1
    fun = ca.Function.load(os.path.join(os.path.dirname(path) or ".", inst["function_file"]))
    sym = ca.MX if inst.get("function_kind") == "MX" else ca.SX
    x = sym.sym("x", inst["n_x"])
    p = sym.sym("p", inst["n_p"])
    f, g = fun(x, p)
    opts = dict(inst["options"])
    opts["error_on_fail"] = False
    solver = ca.nlpsol("crosscheck", inst["solver"], {"x": x, "p": p, "f": f, "g": g}, opts)
    args = {
        "x0": floats(inst["x0"], 0.0),
        "p": floats(inst["p"], 0.0),
        "lbx": floats(inst["lbx"], -ca.inf),
        "ubx": floats(inst["ubx"], ca.inf),
        "lbg": floats(inst["lbg"], -ca.inf),
        "ubg": floats(inst["ubg"], ca.inf),
    }
    if inst.get("lam_x0") is not None:
        args["lam_x0"] = floats(inst["lam_x0"], 0.0)
    if inst.get("lam_g0") is not None:
        args["lam_g0"] = floats(inst["lam_g0"], 0.0)
    t = time.time()
    sol = solver(**args)
    wall = time.time() - t
    st = solver.stats()
    best = float(st.get("t_wall_total", wall))
    for _ in range(repeat - 1):
        solver(**args)
        best = min(best, float(solver.stats().get("t_wall_total", wall)))
    xs = [float(v) for v in ca.DM(sol["x"]).full().ravel()]
    gs = [float(v) for v in ca.DM(sol["g"]).full().ravel()]
    res = {
        "schema": "mpc-compare/nlp-result/v1",
        "backend": "casadi-python",
        "instance": inst["name"],
        "status": st["return_status"],
        "success": bool(st["success"]),
        "objective": float(sol["f"]),
        "x": xs,
        "lam_x": [float(v) for v in ca.DM(sol["lam_x"]).full().ravel()],
        "lam_g": [float(v) for v in ca.DM(sol["lam_g"]).full().ravel()],
        "constraint_violation": violation(
            xs, gs, args["lbx"], args["ubx"], args["lbg"], args["ubg"]
        ),
        "iterations": int(st.get("iter_count", -1)),
        "t_wall_total": best,
        "repeats": repeat,
        "provenance": {
            "tool": "crosscheck_casadi.py",
            "tool_version": "1",
            "casadi_version": ca.__version__,
            "ipopt_version": "bundled",
            "command": sys.argv,
            "machine": {
                "os": platform.system().lower(),
                "arch": platform.machine(),
                "cpus": os.cpu_count() or 1,
                "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
            },
            "created_unix": int(time.time()),
        },
    }
    tmp = out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(res, f, indent=1)
    os.replace(tmp, out)
    print(f"{path}: {res['status']} after {res['iterations']} iterations, "
          f"objective {res['objective']:.12e}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
