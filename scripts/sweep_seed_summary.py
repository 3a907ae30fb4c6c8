#!/usr/bin/env python3
"""Summarise a collected sweep over its data seeds: the units of `sweep collect`'s
DIR/collect/sweep.json grouped by every setting except the data seed, with per group the number
of seeds with results, the economic loss against the original model (mean, min, max over the
seeds, %) and the mean solve time per step (mean over the seeds, s). Markdown on stdout, one
table per plant and controller, rows in the order of the sweep.

Usage: scripts/sweep_seed_summary.py DIR/collect/sweep.json
"""
import json
import sys
from collections import OrderedDict


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__.strip().splitlines()[-1], file=sys.stderr)
        return 2
    t = json.load(open(sys.argv[1]))
    cols = t["columns"]
    ix = {c: i for i, c in enumerate(cols)}
    setting_cols = ["model", "POD order", "subspace order", "NN hidden", "horizon", "steps",
                    "degree", "max_iter", "warm", "ipopt", "backend"]
    groups = OrderedDict()
    for r in t["rows"]:
        if r[ix["status"]] != "done":
            continue
        key = (r[ix["plant"]], r[ix["controller"]]) + tuple(r[ix[c]] for c in setting_cols)
        g = groups.setdefault(key, {"loss": [], "time": [], "fail": 0})
        loss = r[ix["loss vs original (%)"]]
        if loss != "-":
            g["loss"].append(float(loss))
        g["time"].append(float(r[ix["mean solve (s)"]]))
        g["fail"] += int(r[ix["failures"]])
    tables = OrderedDict()
    for key, g in groups.items():
        tables.setdefault(key[:2], []).append((key, g))
    for (plant, controller), rows in tables.items():
        print(f"\n#### {plant}, {controller}\n")
        print("| model | POD order | subspace order | seeds | loss mean (%) | loss min..max (%) | mean solve (s) | failed steps |")
        print("|---|---|---|---|---|---|---|---|")
        for key, g in rows:
            model, pod, sub = key[2], key[3], key[4]
            n = len(g["time"])
            if g["loss"]:
                lm = sum(g["loss"]) / len(g["loss"])
                span = f"{min(g['loss']):.2f}..{max(g['loss']):.2f}"
                lm = f"{lm:.2f}"
            else:
                lm, span = "-", "-"
            tm = sum(g["time"]) / n
            print(f"| {model} | {pod} | {sub} | {n} | {lm} | {span} | {tm:.3f} | {g['fail']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
