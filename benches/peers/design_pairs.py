#!/usr/bin/env python3
"""The full design of each shipped example, CLI wall time (process start included), in
alternating runs of two builds: BASE (e.g. a build of the commit an issue started from) and NEW,
NEW also with its delay charts off (`options.delay_chart: false`). Prints medians and ratios.

Usage: benches/peers/design_pairs.py BASE_BINARY NEW_BINARY [repetitions, default 10]
"""
import json, os, statistics, subprocess, sys, tempfile, time

base, new = sys.argv[1], sys.argv[2]
reps = int(sys.argv[3]) if len(sys.argv) > 3 else 10
root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")
tmp = tempfile.mkdtemp()


def run(args):
    t = time.perf_counter()
    subprocess.run(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return (time.perf_counter() - t) * 1e3


for ex in ["matched", "mismatched", "route_a_unrealizable", "infeasible"]:
    path = os.path.join(root, "examples", f"{ex}.json")
    req = json.load(open(path))
    req.setdefault("options", {})["delay_chart"] = False
    off = os.path.join(tmp, f"{ex}.json")
    json.dump(req, open(off, "w"))
    t = {"base": [], "new": [], "off": []}
    for _ in range(reps):
        t["base"].append(run([base, "design", path]))
        t["new"].append(run([new, "design", path]))
        t["off"].append(run([new, "design", off]))
    m = {k: statistics.median(v) for k, v in t.items()}
    print(f"{ex:22s} base {m['base']:6.1f} ms  new {m['new']:6.1f} ms ({m['base'] / m['new']:.2f}x)"
          f"  charts off {m['off']:6.1f} ms ({m['base'] / m['off']:.2f}x)", flush=True)
vb = statistics.median(run([base, "--version"]) for _ in range(20))
vn = statistics.median(run([new, "--version"]) for _ in range(20))
print(f"process start (--version): base {vb:.1f} ms, new {vn:.1f} ms")
