#!/usr/bin/env python3
"""Markdown tables shaped like the paper's Table 2 from one or more summary.json.

    python3 scripts/paper_tables.py runs/case1/summary.json [more...]

Columns: iterations 1, 10, 30, 50 and the last that ran (90 when complete).
"""
import json
import sys

WANTED = [1, 10, 30, 50, 90]
ROWS = [
    ("RMSE x (mm)", lambda m: m["rmse_mm"]["x"]),
    ("MaxAE x (mm)", lambda m: m["maxae_mm"]["x"]),
    ("RMSE z (mm)", lambda m: m["rmse_mm"]["z"]),
    ("MaxAE z (mm)", lambda m: m["maxae_mm"]["z"]),
    ("torque RMS joint 1 (N·m)", lambda m: m["torque_rms_nm"][0]),
]


def fmt(v):
    if v >= 100:
        return f"{v:.0f}"
    if v >= 10:
        return f"{v:.1f}"
    return f"{v:.2f}" if v >= 1 else f"{v:.3f}"


def table(path):
    s = json.load(open(path))
    out = [f"`{s['config']}` ({s['mode']}, seed {s['seed']})", ""]
    for c in s["controllers"]:
        its = {m["k"]: m for m in c["iterations"]}
        ks = [k for k in WANTED if k in its]
        last = max(its) if its else None
        if last is not None and last not in ks:
            ks.append(last)
        out.append(f"| {c['name']} | " + " | ".join(f"k={k}" for k in ks) + " |")
        out.append("|---" * (len(ks) + 1) + "|")
        for label, f in ROWS:
            out.append(f"| {label} | " + " | ".join(fmt(f(its[k])) for k in ks) + " |")
        if c.get("failure"):
            out.append(f"\nstopped: {c['failure']}")
        out.append("")
    return "\n".join(out)


if __name__ == "__main__":
    for p in sys.argv[1:]:
        print(table(p))
