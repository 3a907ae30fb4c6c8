#!/usr/bin/env python3
"""Check that `mpc-compare reproduce` wrote every table and figure, well-formed.

Usage: scripts/check_reproduce.py DIR [PLANT ...]   (default plants: alkylation bsm1)

Checks: each table as Markdown (header + one row per model), CSV (same column count on every
line) and JSON (columns/rows); each figure as SVG (parses as XML, has a line or path per series)
and PNG (signature); report.md names every conclusion and embeds every figure; manifest.json
lists the versions and the seeds; every closed-loop row completed (no "error:" cells); the
diagnostics table of each plant (one row per surrogate, every measure a number, its JSON with
the full diagnoses) and report.md's rank correlations and diagnostics verdict on conclusion 4.
Numbers (manifest.json) against stored values, each with its tolerance and source (NUMBERS).
Exit code 1 with one line per problem.
"""
import csv
import json
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

MODELS = {
    "alkylation": ["tpwl-3", "tpwl-5", "pod-tpwl-3", "pod-tpwl-5", "subspace", "nn"],
    "bsm1": ["tpwl-1", "pod-tpwl-1", "pod-tpwl-4", "pod-tpwl-5", "subspace", "nn"],
}
VARS = {"alkylation": ["cc4", "uq5"], "bsm1": ["xs1", "qa", "kla5", "eq"]}
problems = []

# Numbers of the quick reproduction (`reproduce --quick`: 4 closed-loop steps on alkylation,
# the study's horizon 15) checked against stored values: (plant, what, stored, tolerance, source).
NUMBERS = [
    # The economic steady state: the spec's independent optimum u* = (1, 1, 1, -1, -0.8624, 1, 1)
    # (shared/models/alkylation.md §6, printed to 4 decimals: +-5e-5, plus IPOPT's tol 1e-8).
    ("alkylation", "steady_state_u", [1.0, 1.0, 1.0, -1.0, -0.8624, 1.0, 1.0], 5e-5 + 1e-8,
     "alkylation.md §6"),
    # The original model's accumulated objectives over the 4 quick steps, measured 2026-12-17 with
    # `mpc-compare solve --plant alkylation --model original --controller {mpc,empc} --steps 4`
    # (casadi backend, the same code path as the reproduction) and checked independently with
    # `--backend ipopt-debian` (Debian's Ipopt 3.11.9): MPC 9549.077382498 (2.9e-10 relative),
    # EMPC -314.194767160 (1.7e-7 relative), same iterations. Tolerance 1e-6 relative, the
    # regression test's (tests/controllers.rs::closed_loop_steps_match_stored_reference).
    ("alkylation", "original/mpc objective", 9549.077379730084, 1e-6, "solve, casadi vs ipopt-debian"),
    ("alkylation", "original/empc objective", -314.19482052832245, 1e-6, "solve, casadi vs ipopt-debian"),
]


def check_numbers(manifest):
    """The NUMBERS against a quick reproduction's manifest."""
    if not manifest.get("quick"):
        print("check_reproduce: not a --quick reproduction; stored numbers are for the quick lengths, skipped")
        return
    plants = {p["plant"]: p for p in manifest["plants"]}
    for plant, what, want, tol, source in NUMBERS:
        p = plants.get(plant)
        if p is None:
            continue
        if what == "steady_state_u":
            got = p["steady_state_u"]
            if len(got) != len(want) or any(abs(a - b) > tol for a, b in zip(got, want)):
                bad(f"{plant} {what} = {got}, stored {want} +- {tol:g} ({source})")
            continue
        run, _ = what.split(" ")
        model, ctrl = run.split("/")
        rows = [r for r in p["runs"] if r["model"] == model and r["controller"] == ctrl]
        if len(rows) != 1:
            bad(f"{plant} {run}: {len(rows)} rows in manifest.json")
            continue
        r = rows[0]
        if r.get("error") or r["failures"] != 0 or r["steps"] != 4:
            bad(f"{plant} {run}: {r['steps']} steps, {r['failures']} failures, error {r.get('error')}")
            continue
        e = abs(r["objective"] - want) / max(abs(want), 1.0)
        if not e <= tol:
            bad(f"{plant} {what} = {r['objective']!r}, stored {want!r} (relative {e:.1e} > {tol:g}; {source})")
        else:
            print(f"check_reproduce: {plant} {what} {r['objective']:.6f} matches the stored value (relative {e:.1e})")


def bad(msg):
    problems.append(msg)


def check_table(d, stem, n_rows):
    md = d / f"{stem}.md"
    if not md.is_file():
        return bad(f"missing {md}")
    rows = [l for l in md.read_text().splitlines() if l.startswith("| ")]
    if len(rows) != n_rows + 1:
        bad(f"{md}: {len(rows) - 1} rows, expected {n_rows}")
    if any("error:" in r for r in rows):
        bad(f"{md}: a run failed: " + next(r for r in rows if "error:" in r))
    c = d / f"{stem}.csv"
    if not c.is_file():
        return bad(f"missing {c}")
    lines = list(csv.reader(c.open()))
    if len(lines) != n_rows + 1 or len({len(l) for l in lines}) != 1:
        bad(f"{c}: malformed ({len(lines)} lines, widths {sorted({len(l) for l in lines})})")
    j = d / f"{stem}.json"
    try:
        t = json.loads(j.read_text())
        if len(t["rows"]) != n_rows or not t["columns"]:
            bad(f"{j}: {len(t['rows'])} rows")
    except Exception as e:  # noqa: BLE001 - any failure is a finding
        bad(f"{j}: {e}")


def check_diagnostics(d, plant, n_rows):
    """diagnostics-<plant>.{md,csv,json}: a row per surrogate whose measures are numbers."""
    stem = f"diagnostics-{plant}"
    check_table(d, stem, n_rows)
    j = d / f"{stem}.json"
    try:
        t = json.loads(j.read_text())
        rows = t["diagnostics"]["rows"]
        if sorted(r["model"] for r in rows) != sorted(MODELS[plant]):
            bad(f"{j}: diagnosed {[r['model'] for r in rows]}, expected {MODELS[plant]}")
        for r in rows:
            for k in ["sign_agreement_nominal", "sign_agreement_optimum", "gain_error_nominal",
                      "gain_error_optimum", "regret", "closed_loop_error", "empc_loss"]:
                if not isinstance(r.get(k), (int, float)):
                    bad(f"{j}: {r['model']} {k} = {r.get(k)!r}, not a number")
            if not 0.0 <= r["sign_agreement_optimum"] <= 1.0:
                bad(f"{j}: {r['model']} sign agreement {r['sign_agreement_optimum']} outside [0, 1]")
        if len(t["diagnostics"]["correlations"]) < 5:
            bad(f"{j}: {len(t['diagnostics']['correlations'])} rank correlations, expected >= 5")
    except Exception as e:  # noqa: BLE001
        bad(f"{j}: {e}")


def check_figure(d, stem, min_series):
    svg = d / f"{stem}.svg"
    try:
        root = ET.parse(svg).getroot()
        lines = [e for e in root.iter() if e.tag.endswith(("polyline", "path"))]
        if len(lines) < min_series:
            bad(f"{svg}: {len(lines)} series, expected >= {min_series}")
        texts = " ".join(e.text or "" for e in root.iter() if e.tag.endswith("text"))
        if "[" not in texts:
            bad(f"{svg}: no axis label with units")
    except Exception as e:  # noqa: BLE001
        bad(f"{svg}: {e}")
    png = d / f"{stem}.png"
    if not png.is_file() or png.read_bytes()[:8] != b"\x89PNG\r\n\x1a\n":
        bad(f"{png}: missing or not a PNG")


def main():
    if len(sys.argv) < 2:
        print(__doc__)
        return 2
    d = Path(sys.argv[1])
    plants = sys.argv[2:] or ["alkylation", "bsm1"]
    for p in plants:
        n = len(MODELS[p])
        check_table(d, f"open-loop-{p}", n)
        check_figure(d, f"open-loop-{p}", n + 1)
        check_figure(d, f"step-{p}", n + 1)
        for ctrl in ["mpc", "empc"]:
            # The BSM1 EMPC table has the default PI strategy as its last row.
            pi = 1 if (p, ctrl) == ("bsm1", "empc") else 0
            check_table(d, f"{ctrl}-{p}", n + 1 + pi)
            for v in VARS[p]:
                check_figure(d, f"closed-loop-{p}-{ctrl}-{v}", n + 1)
            for m in ["original"] + MODELS[p]:
                r = d / "runs" / f"{p}-{m}-{ctrl}.json"
                try:
                    json.loads(r.read_text())["result"]["steps"]
                except Exception as e:  # noqa: BLE001
                    bad(f"{r}: {e}")
        check_diagnostics(d, p, n)
    if "bsm1" in plants:
        # IWA assessment of the constant-influent scenario: PI, then every model x controller.
        check_table(d, "iwa-bsm1-constant", 1 + 2 * (len(MODELS["bsm1"]) + 1))
        for v in ["snh", "ntot", "kla5", "qa"]:
            check_figure(d, f"closed-loop-bsm1-constant-{v}", 2)
    rep = d / "report.md"
    if rep.is_file():
        text = rep.read_text()
        for k in range(1, 7):
            if f"| {k}. " not in text:
                bad(f"{rep}: conclusion {k} missing")
        if "Spearman rank correlation of each diagnostic with the EMPC loss" not in text:
            bad(f"{rep}: the diagnostics' rank correlations missing")
        if "(economic-consistency diagnostics)" not in text:
            bad(f"{rep}: the diagnostics verdict on conclusion 4 missing")
        for f in d.glob("*.svg"):
            if f.stem not in text:
                bad(f"{rep}: figure {f.stem} not embedded")
    else:
        bad(f"missing {rep}")
    try:
        m = json.loads((d / "manifest.json").read_text())
        prov = m["provenance"]
        for k in ["tool_version", "casadi_version", "ipopt_version", "machine"]:
            if not prov.get(k):
                bad(f"manifest.json: provenance.{k} missing")
        for p in m["plants"]:
            if not p["data"] or any("seed" not in s for s in p["data"]):
                bad(f"manifest.json: seeds missing for {p['plant']}")
        check_numbers(m)
    except Exception as e:  # noqa: BLE001
        bad(f"manifest.json: {e}")
    for msg in problems:
        print(f"check_reproduce: {msg}")
    if not problems:
        print(f"check_reproduce: {d}: every table and figure present and well-formed")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
