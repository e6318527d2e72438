"""A job of `serve --executor slurm` against the same batch run on one machine.

Usage: slurm_job_check.py BASE_URL REQUEST.json LOCAL_RESULT.json OUT.rrd

Submits REQUEST.json with POST /api/jobs, polls GET /api/jobs/{id} (bounded: 120 s) until it
is finished, and requires it to have succeeded with the local result's settings, runs,
summary, warnings and theory note, and its design but for the wall-clock `*_ms` timings
(Python reads both documents' numbers to the nearest double, so == compares bits). Writes the job's recording to OUT.rrd.
"""
import json
import sys
import time
import urllib.request

from same_result import difference

base, request_path, local_path, out_rrd = sys.argv[1:5]


def get(path):
    with urllib.request.urlopen(base + path, timeout=10) as r:
        return r.read()


deadline = time.time() + 30
while True:
    try:
        get("/api/health")
        break
    except Exception:
        if time.time() > deadline:
            sys.exit(f"the studio with --executor slurm did not come up on {base}")
        time.sleep(0.2)

body = open(request_path, "rb").read()
req = urllib.request.Request(base + "/api/jobs", data=body, headers={"Content-Type": "application/json"})
with urllib.request.urlopen(req, timeout=10) as r:
    job = json.load(r)
seen = set()
deadline = time.time() + 120
while True:
    st = json.loads(get(job["status_url"]))
    seen.add(st["done_runs"])
    if st["state"] in ("succeeded", "failed"):
        break
    if time.time() > deadline:
        sys.exit(f"the Slurm-executed job did not finish within 120 s: {st}")
    time.sleep(0.3)
if st["state"] != "succeeded":
    sys.exit(f"the Slurm-executed job failed: {st.get('error')}")
local = json.load(open(local_path))
res = st["result"]
diff = difference(local, res)
if diff:
    sys.exit(f"the served Slurm result differs from the local run in {diff}")
open(out_rrd, "wb").write(get(res["recording"]))
print(
    f"== Slurm executor: job {st['id']} of {st['total_runs']} runs succeeded, progress seen at "
    f"{sorted(seen)} runs; design, settings, runs, summary equal to the local run"
)
