#!/usr/bin/env python3
"""Compare the LMI and design results of the two BLAS/LAPACK backends (tests/lmi_backends.rs).

Verdicts, statuses and design verdicts (valid, failed condition ids) must be identical.
Margins are compared relative to the solver's accuracy: clarabel stops at a relative gap and
feasibility residual of 1e-8, so each margin is only known to about `margin_tol` (1e-8 × the
data scale, recorded per entry). A margin whose magnitude exceeds 10 × margin_tol on either
side must agree to 1e-6 relative; a smaller one is noise and is compared by verdict only (the
script lists those). Bisected delays must agree within two bisection tolerances. Every entry is recorded for both
LMI solvers: the studio's interior-point method (no LAPACK: the two files should agree
exactly) and clarabel (keys ending in `_clarabel`; its PSD cones use LAPACK).
Exit 1 with the differences otherwise.
"""
import json
import sys

a = json.load(open(sys.argv[1]))
b = json.load(open(sys.argv[2]))
bad, noise = [], []
if a.keys() != b.keys():
    bad.append(f"different keys: {sorted(a.keys() ^ b.keys())}")
for k in sorted(a.keys() & b.keys()):
    x, y = a[k], b[k]
    if isinstance(x, dict) and "margin" in x:
        for f in ("feasible", "status"):
            if x[f] != y[f]:
                bad.append(f"{k}.{f}: {x[f]} vs {y[f]}")
        mx, my = x["margin"], y["margin"]
        floor = 10 * max(x["margin_tol"], y["margin_tol"])
        if max(abs(mx), abs(my)) <= floor:
            noise.append(f"{k}: {mx:.3e} vs {my:.3e} (noise floor {floor:.1e})")
        elif abs(mx - my) > 1e-6 * max(abs(mx), abs(my)):
            bad.append(f"{k}.margin: {mx} vs {my}")
    elif isinstance(x, dict):  # a design verdict
        if x != y:
            bad.append(f"{k}: {x} vs {y}")
    elif k.endswith("_h_max"):
        tol = 2 * a[k.replace("_h_max", "_tol")]
        if abs(x - y) > tol:
            bad.append(f"{k}: {x} vs {y} (tol {tol})")
for line in noise:
    print("LMI margin at the solver's noise level, compared by verdict only:", line)
for line in bad:
    print("LMI backends disagree:", line)
print(f"LMI backends compared: {len(a)} entries, {len(noise)} at the noise floor, {len(bad)} disagreements")
sys.exit(1 if bad else 0)
