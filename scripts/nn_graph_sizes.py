#!/usr/bin/env python3
"""SX against MX for a trained NN surrogate: graph size and evaluation time of its outputs,
their Jacobian in 20 decision inputs and the Hessian of a weighted sum of the outputs.

Usage: scripts/nn_graph_sizes.py SURROGATE.json
SURROGATE.json: a cached NN surrogate (`<out>/cache/surrogates/<plant>-nn-*.json`). The 20
decision inputs sit at seeded random feature positions (the NLP's own positions differ; the
sizes are what the comparison is about). The numbers behind `NN_MX_MIN_WEIGHTS` and
`Transcription` in src/nlp/horizon.rs (BSM1: 1,089,980 SX instructions, 3.6 ms; 3,398 MX
nodes, 1.6 ms).
"""
import json
import sys
import time

import casadi as ca
import numpy as np


def build(sym, W, B, uidx, nin, nout):
    u = sym.sym("u", len(uidx))
    p = sym.sym("p", nin - len(uidx))
    lam = sym.sym("lam", nout)
    mask = np.zeros(nin, bool)
    mask[uidx] = True
    segs, iu, ip, j = [], 0, 0, 0
    while j < nin:
        k = j
        while k < nin and mask[k] == mask[j]:
            k += 1
        if mask[j]:
            segs.append(u[iu:iu + k - j])
            iu += k - j
        else:
            segs.append(p[ip:ip + k - j])
            ip += k - j
        j = k
    a = ca.vertcat(*segs)
    for i in range(len(W) - 1):
        z = ca.mtimes(ca.DM(W[i]), a) + ca.DM(B[i])
        a = z * (ca.tanh(z * 0.5) + 1) * 0.5
    y = ca.mtimes(ca.DM(W[-1]), a) + ca.DM(B[-1])
    return ca.Function("nn", [u, p, lam],
                       [y, ca.jacobian(y, u), ca.hessian(ca.dot(lam, y), u)[0]])


def main():
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    m = json.load(open(sys.argv[1]))["surrogate"]["model"]
    W = [np.array(l["w"]) for l in m["layers"]]
    B = [np.array(l["b"]) for l in m["layers"]]
    nin, nout = W[0].shape[1], W[-1].shape[0]
    rng = np.random.default_rng(0)
    uidx = np.sort(rng.choice(nin, 20, replace=False))
    args = [rng.normal(size=20), rng.normal(size=nin - 20), rng.normal(size=nout)]
    print(f"{sum(w.size for w in W)} weights, {nin} -> {nout}")
    ref = None
    for sym in (ca.SX, ca.MX):
        t = time.time()
        f = build(sym, W, B, uidx, nin, nout)
        built = time.time() - t
        out = f(*args)
        n = 200
        t = time.perf_counter()
        for _ in range(n):
            f(*args)
        per = (time.perf_counter() - t) / n
        line = (f"{sym.__name__}: build {built:.2f} s, {1e3 * per:.2f} ms per evaluation, "
                f"{f.n_instructions()} instructions")
        if ref is None:
            ref = out
        else:
            diff = max(float(ca.mmax(ca.fabs(a - b))) for a, b in zip(out, ref))
            line += f", max difference to SX {diff:.1e}"
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
