#!/usr/bin/env python3
"""CVXPY + Clarabel against the studio's /api/lmi on the same observer LMI (17).

Data (the issue's): J = diag(-1, ..., -r), Jd = 0.3 R with R = numpy.random.default_rng(0)
.standard_normal((r, r)), seeded afresh for every r; tau_d = 0. The CVXPY model is the
issue's: maximise t subject to M + tI <= 0, 1e-6 I <= K1 <= I, K2 >= 1e-6 I, with
M = [[J'K1 + K1 J + K2, K1 Jd], [Jd'K1, -K2]]. Each timing is wall time: the CVXPY side
builds the model and solves it (qdldl and faer); the studio side is one HTTP round trip
over a kept-alive connection to a studio started with its response cache off, so every
request is computed. The two sides alternate, repetition by repetition.

Usage: cvxpy_peer.py [--url http://127.0.0.1:18080] [--sizes 2,4,8,16,32] [--json out.json]
Run through benches/peers/run.sh, which makes the venv and starts the studio.
"""

import argparse
import http.client
import json
import statistics
import time
import urllib.parse

import cvxpy as cp
import numpy as np


def data(r):
    rng = np.random.default_rng(0)
    R = rng.standard_normal((r, r))
    return np.diag(-np.arange(1.0, r + 1.0)), 0.3 * R


def cvxpy_solve(J, Jd, method):
    t0 = time.perf_counter()
    r = J.shape[0]
    K1 = cp.Variable((r, r), symmetric=True)
    K2 = cp.Variable((r, r), symmetric=True)
    t = cp.Variable()
    M = cp.bmat([[J.T @ K1 + K1 @ J + K2, K1 @ Jd], [Jd.T @ K1, -K2]])
    M = (M + M.T) / 2
    I2, I = np.eye(2 * r), np.eye(r)
    cons = [M + t * I2 << 0, K1 >> 1e-6 * I, K1 << I, K2 >> 1e-6 * I]
    prob = cp.Problem(cp.Maximize(t), cons)
    prob.solve(solver=cp.CLARABEL, direct_solve_method=method, time_limit=600.0)
    ms = (time.perf_counter() - t0) * 1e3
    return ms, prob.status, float(t.value) if t.value is not None else float("nan"), prob.solver_stats.num_iters


class Studio:
    def __init__(self, url):
        u = urllib.parse.urlparse(url)
        self.conn = http.client.HTTPConnection(u.hostname, u.port or 80, timeout=600)

    def lmi(self, J, Jd):
        body = json.dumps(
            {"criterion": "observer_17", "J": J.tolist(), "Jd": Jd.tolist(), "settings": {"time_limit_secs": 60}}
        )
        t0 = time.perf_counter()
        self.conn.request("POST", "/api/lmi", body, {"Content-Type": "application/json"})
        resp = self.conn.getresponse()
        payload = resp.read()
        ms = (time.perf_counter() - t0) * 1e3
        if resp.status != 200:
            raise SystemExit(f"studio answered {resp.status}: {payload[:300]!r}")
        v = json.loads(payload)
        if v.get("cached"):
            raise SystemExit("the studio served a cached answer: start it with --cache-entries 0")
        return ms, v["status"], v["feasible"], v["margin"], v["iterations"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", default="http://127.0.0.1:18080")
    ap.add_argument("--sizes", default="2,4,8,16,32")
    ap.add_argument("--json")
    args = ap.parse_args()
    studio = Studio(args.url)
    rows = []
    print(f"cvxpy {cp.__version__}, numpy {np.__version__}")
    print(
        f"{'r':>3} {'studio ms':>10} {'iters':>5} {'cvxpy qdldl ms':>15} {'cvxpy faer ms':>14}"
        f" {'vs qdldl':>9} {'vs faer':>8}  studio status / cvxpy status"
    )
    for r in [int(s) for s in args.sizes.split(",") if s]:
        J, Jd = data(r)
        reps = 10 if r <= 8 else (3 if r <= 16 else 1)
        methods = ["qdldl", "faer"] if r <= 16 else ["faer"]
        # One untimed warm-up of each side (imports, first connection, page faults).
        studio.lmi(J, Jd)
        cvxpy_solve(J, Jd, "faer")
        st, cq, cf = [], [], []
        for _ in range(reps):
            s = studio.lmi(J, Jd)
            st.append(s)
            for m in methods:
                c = cvxpy_solve(J, Jd, m)
                (cq if m == "qdldl" else cf).append(c)
        s_ms = statistics.median(x[0] for x in st)
        q_ms = statistics.median(x[0] for x in cq) if cq else float("nan")
        f_ms = statistics.median(x[0] for x in cf)
        row = {
            "r": r,
            "studio_ms": s_ms,
            "studio_iterations": st[-1][4],
            "studio_status": st[-1][1],
            "studio_feasible": st[-1][2],
            "studio_margin": st[-1][3],
            "cvxpy_qdldl_ms": q_ms if cq else None,
            "cvxpy_faer_ms": f_ms,
            "cvxpy_status": cf[-1][1],
            "cvxpy_t": cf[-1][2],
            "cvxpy_iterations": cf[-1][3],
            "ratio_vs_qdldl": q_ms / s_ms if cq else None,
            "ratio_vs_faer": f_ms / s_ms,
            "repetitions": reps,
        }
        rows.append(row)
        q_txt = f"{q_ms:15.1f}" if cq else f"{'—':>15}"
        rq = f"{q_ms / s_ms:8.1f}x" if cq else f"{'—':>9}"
        print(
            f"{r:>3} {s_ms:10.1f} {st[-1][4]:>5} {q_txt} {f_ms:14.1f} {rq} {f_ms / s_ms:7.1f}x"
            f"  {st[-1][1]} (feasible {st[-1][2]}) / {cf[-1][1]}",
            flush=True,
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
