#!/usr/bin/env python3
"""The full design of each shipped example through `POST /api/design`, in alternating requests
to two studios: BASE (e.g. a build of the commit an issue started from) and NEW (its response
cache off, `--cache-entries 0`), each over one kept-alive HTTP connection, so neither process
start nor connection set-up is timed — the design as the web page and scripts get it. Every
request is distinct (plant.k_xi moves by 1e-9 per repetition, the same value for both builds),
so no cache could serve a repeat. NEW is also timed with its delay charts off
(`options.delay_chart: false`). Prints medians and ratios; every response must be HTTP 200.

Usage: benches/peers/design_pairs_http.py BASE_BINARY NEW_BINARY [repetitions, default 20]
"""
import copy, http.client, json, os, shutil, statistics, subprocess, sys, tempfile, time

base, new = sys.argv[1], sys.argv[2]
reps = int(sys.argv[3]) if len(sys.argv) > 3 else 20
root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")
tmp = tempfile.mkdtemp()


def serve(binary, port, extra):
    data = os.path.join(tmp, f"data-{port}")
    p = subprocess.Popen([binary, "serve", "--addr", f"127.0.0.1:{port}", "--data-dir", data, *extra],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=root)
    for _ in range(200):
        try:
            c = http.client.HTTPConnection("127.0.0.1", port, timeout=600)
            c.request("GET", "/api/health")
            c.getresponse().read()
            return p, c
        except OSError:
            time.sleep(0.05)
    p.kill()
    sys.exit(f"{binary} did not come up on port {port}")


def post(conn, body):
    t = time.perf_counter()
    conn.request("POST", "/api/design", body, {"Content-Type": "application/json"})
    r = conn.getresponse()
    r.read()
    ms = (time.perf_counter() - t) * 1e3
    if r.status != 200:
        sys.exit(f"HTTP {r.status} from /api/design")
    return ms


pb, cb = serve(base, 18181, [])
pn, cn = serve(new, 18182, ["--cache-entries", "0"])
try:
    for ex in ["matched", "mismatched", "route_a_unrealizable", "infeasible"]:
        req = json.load(open(os.path.join(root, "examples", f"{ex}.json")))
        t = {"base": [], "new": [], "off": []}
        for k in range(reps + 2):
            r = copy.deepcopy(req)
            r["plant"]["k_xi"] = r["plant"]["k_xi"] + 1e-9 * (k + 1)
            on = json.dumps(r)
            r.setdefault("options", {})["delay_chart"] = False
            off = json.dumps(r)
            ms = (post(cb, on), post(cn, on), post(cn, off))
            if k >= 2:  # two warm-up requests per example and build
                for key, v in zip(("base", "new", "off"), ms):
                    t[key].append(v)
        m = {k: statistics.median(v) for k, v in t.items()}
        print(f"{ex:22s} base {m['base']:7.2f} ms  new {m['new']:6.2f} ms ({m['base'] / m['new']:5.2f}x)"
              f"  charts off {m['off']:6.2f} ms ({m['base'] / m['off']:5.2f}x)", flush=True)
finally:
    for p in (pb, pn):
        p.kill()
        p.wait()
    shutil.rmtree(tmp, ignore_errors=True)
