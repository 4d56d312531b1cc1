#!/usr/bin/env python3
"""Effect of the robust term on convergence: Case 1, model-based ILC only, for
several μ with sgn() and with sat() at several boundary-layer widths.

    cargo build --release && python3 scripts/mu_sweep.py [configs/case1.toml]

Prints a markdown table: RMSE x and z at iterations 30 and 90, and the torque
chatter of iteration 90 (mean |τ₁(i+1) − τ₁(i)| over the iteration, N·m per
sample) read from trace.csv.
"""
import csv
import json
import os
import re
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXE = os.path.join(ROOT, "target", "release", "deltacell")
BASE = sys.argv[1] if len(sys.argv) > 1 else os.path.join(ROOT, "configs", "case1.toml")

CASES = [(0.0, "sat", 0.1)]
for mu in (0.05, 0.5, 2.0, 18.0):
    CASES += [(mu, "sign", None), (mu, "sat", 0.01), (mu, "sat", 0.1), (mu, "sat", 1.0)]


def run(mu, robust, width, tmp):
    text = open(BASE).read()
    text = re.sub(r"^mu = .*$", f"mu = {mu}", text, count=1, flags=re.M)
    text = re.sub(r'^robust = .*$', f'robust = "{robust}"', text, count=1, flags=re.M)
    if width is None:
        text = re.sub(r"^sat_width = .*$\n", "", text, count=1, flags=re.M)
    else:
        text = re.sub(r"^sat_width = .*$", f"sat_width = {width}", text, count=1, flags=re.M)
    cfg = os.path.join(tmp, "sweep.toml")
    open(cfg, "w").write(text)
    out = os.path.join(tmp, "out")
    subprocess.run([EXE, "sim", cfg, "--controller", "mbilc", "--out", out], check=True, stdout=subprocess.DEVNULL)
    s = json.load(open(os.path.join(out, "summary.json")))
    its = {m["k"]: m for m in s["controllers"][0]["iterations"]}
    taus = [float(r["tau_1"]) for r in csv.DictReader(open(os.path.join(out, "trace.csv"))) if r["k"] == "90"]
    chatter = sum(abs(b - a) for a, b in zip(taus, taus[1:])) / (len(taus) - 1)
    return its, chatter


print("| μ (rad/s²) | φ | RMSE x k=30 | RMSE x k=90 | RMSE z k=90 | chatter k=90 (N·m/sample) |")
print("|---|---|---|---|---|---|")
with tempfile.TemporaryDirectory() as tmp:
    for mu, robust, width in CASES:
        its, chatter = run(mu, robust, width, tmp)
        phi = "sgn" if robust == "sign" else f"sat, width {width} rad/s"
        print(f"| {mu} | {phi} | {its[30]['rmse_mm']['x']:.3f} | {its[90]['rmse_mm']['x']:.3f} | "
              f"{its[90]['rmse_mm']['z']:.3f} | {chatter:.4f} |")
