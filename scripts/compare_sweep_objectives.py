#!/usr/bin/env python3
"""Compare the accumulated objectives of the units two sweeps have in common (same unit hash =
same settings), from their result files DIR/units/<hash>.json (full precision, not the rounded
table). Prints the number of common units, the largest absolute and relative difference, and
exits 1 if any relative difference exceeds --rtol (default 1e-9).

Usage: scripts/compare_sweep_objectives.py SWEEP_A SWEEP_B [--rtol R]
"""
import argparse
import json
import pathlib
import sys


def objectives(d: pathlib.Path) -> dict:
    out = {}
    for f in sorted((d / "units").glob("*.json")):
        try:
            v = json.loads(f.read_text())
        except (OSError, ValueError):
            continue
        r = v.get("result")
        if r is not None:
            out[f.stem] = (v.get("model"), v.get("controller"), r["accumulated_objective"])
    return out


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("a", type=pathlib.Path)
    p.add_argument("b", type=pathlib.Path)
    p.add_argument("--rtol", type=float, default=1e-9)
    args = p.parse_args()
    a, b = objectives(args.a), objectives(args.b)
    common = sorted(set(a) & set(b))
    if not common:
        print(f"no unit has a result in both {args.a} and {args.b}", file=sys.stderr)
        return 1
    worst_abs = worst_rel = 0.0
    bad = []
    for h in common:
        ja, jb = a[h][2], b[h][2]
        d = abs(ja - jb)
        rel = d / max(abs(jb), 1e-300)
        worst_abs, worst_rel = max(worst_abs, d), max(worst_rel, rel)
        if rel > args.rtol:
            bad.append((h, a[h][0], a[h][1], ja, jb))
    print(f"{len(common)} units in both: largest |difference| {worst_abs:.3e}, relative {worst_rel:.3e}")
    for h, m, c, ja, jb in bad:
        print(f"  {h} {m} {c}: {ja!r} vs {jb!r}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
