#!/usr/bin/env python3
"""Independent references for our identification: nfoursid (N4SID) and numpy's SVD.

Usage: scripts/crosscheck_ident.py IN.json OUT.json

IN.json: {"u": [[...], ...], "y": [[...], ...], "order": n, "block_rows": i, "markov": K,
          "snapshots": [[...], ...] (optional; states x samples)}.
OUT.json: {"markov": [D, CB, CAB, ...] (K matrices, rows of lists) from nfoursid's model of
           order n with i block rows, "singular_values": numpy SVD of the snapshots (if given),
           "versions": {...}}.
"""
import json
import os
import sys

import numpy as np
import pandas as pd
import nfoursid
from nfoursid.nfoursid import NFourSID


def main():
    if len(sys.argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    with open(sys.argv[1]) as f:
        inp = json.load(f)
    u = np.asarray(inp["u"], dtype=float)
    y = np.asarray(inp["y"], dtype=float)
    ucols = [f"u{j}" for j in range(u.shape[1])]
    ycols = [f"y{j}" for j in range(y.shape[1])]
    df = pd.DataFrame(np.hstack([u, y]), columns=ucols + ycols)
    nfs = NFourSID(df, output_columns=ycols, input_columns=ucols,
                   num_block_rows=int(inp["block_rows"]))
    nfs.subspace_identification()
    ss, _ = nfs.system_identification(rank=int(inp["order"]))
    a, b, c, d = (np.asarray(m) for m in (ss.a, ss.b, ss.c, ss.d))
    markov = [d]
    ab = b
    for _ in range(1, int(inp["markov"])):
        markov.append(c @ ab)
        ab = a @ ab
    out = {
        "markov": [m.tolist() for m in markov],
        "versions": {"nfoursid": getattr(nfoursid, "__version__", "1.0.2"),
                     "numpy": np.__version__, "pandas": pd.__version__},
    }
    if inp.get("snapshots") is not None:
        s = np.linalg.svd(np.asarray(inp["snapshots"], dtype=float), compute_uv=False)
        out["singular_values"] = s.tolist()
    tmp = sys.argv[2] + ".tmp"
    with open(tmp, "w") as f:
        json.dump(out, f)
    os.replace(tmp, sys.argv[2])
    return 0


if __name__ == "__main__":
    sys.exit(main())
