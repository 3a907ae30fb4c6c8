#!/usr/bin/env python3
"""Write HS071 (Hock & Schittkowski problem 71, Ipopt's own example; f* = 17.0140173) as an
mpc-compare/nlp-instance/v1 file, built by CasADi's Python interface, so that every backend
(`mpc-compare nlp-solve --backend casadi|ipopt-debian`, scripts/crosscheck_casadi.py) can solve
the same problem written by a front end other than ours.

Usage: scripts/hs071_instance.py DIR     (writes DIR/hs071.json and DIR/hs071.casadi)
"""
import json
import os
import platform
import sys
import time

import casadi as ca


def main():
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    x = ca.SX.sym("x", 4)
    p = ca.SX.sym("p", 0)
    f = x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2]
    g = ca.vertcat(x[0] * x[1] * x[2] * x[3], ca.sumsqr(x))
    ca.Function("nlp", [x, p], [f, g], ["x", "p"], ["f", "g"]).save(
        os.path.join(out, "hs071.casadi"))
    inst = {
        "schema": "mpc-compare/nlp-instance/v1",
        "name": "hs071",
        "function_file": "hs071.casadi",
        "function_kind": "SX",
        "n_x": 4, "n_p": 0, "n_g": 2,
        "x0": [1.0, 5.0, 5.0, 1.0], "p": [],
        "lbx": [1.0] * 4, "ubx": [5.0] * 4,
        "lbg": [25.0, 40.0], "ubg": [None, 40.0],
        "lam_x0": None, "lam_g0": None,
        "solver": "ipopt",
        "options": {
            "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
            "record_time": True, "ipopt.hessian_approximation": "exact", "ipopt.tol": 1e-10,
        },
        "provenance": {
            "tool": "hs071_instance.py", "tool_version": "1",
            "casadi_version": ca.__version__, "ipopt_version": "n/a",
            "command": sys.argv,
            "machine": {
                "os": platform.system().lower(), "arch": platform.machine(),
                "cpus": os.cpu_count() or 1,
                "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
            },
            "created_unix": int(time.time()),
        },
    }
    with open(os.path.join(out, "hs071.json"), "w") as fh:
        json.dump(inst, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
