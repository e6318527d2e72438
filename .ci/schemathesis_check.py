#!/usr/bin/env python3
"""Fuzz the served OpenAPI document with schemathesis and judge the findings (issue 7).

Runs `schemathesis run URL/api/openapi.json --checks all -n 40 --seed 1` (schemathesis from
the venv that .ci/run creates, pinned to 4.32.5) with an NDJSON report, then reads every
failed check. It passes only if there is

- no 5xx (a 503 counts too: `not_a_server_error`),
- no failure of a response against its schema, content type, headers or status code,
- no schema-violating request accepted,
- no schema-valid request refused, EXCEPT the semantic refusals that JSON Schema cannot
  express, listed in README.md ("Tests of the studio"): a 422 whose `field` is one of
  SEMANTIC below — matrix shapes and ranks (a plant matrix, an LMI request's matrices,
  surface.F or its eigenvalues), sizes that depend on the plant order (simulation.history,
  observer_guess), and relations between members or with the plant (step ≤ horizon, Ts a
  multiple of h, d(t) within d̄ and τD, φ2d_min ≤ φ2d_max, tol_secs ≤ d_cap, the work limits).

Usage: schemathesis_check.py SCHEMATHESIS_BINARY BASE_URL REPORT_DIR
"""
import base64
import glob
import json
import re
import shutil
import subprocess
import sys

SEMANTIC = re.compile(
    r"^(plant\.(A|Ad|B|C|D|Dd|E|Ed|delay\.[a-z_]+)"
    r"|A|Ad|J|Jd|D|Dd|E|Ed|tol_secs"
    r"|surface\.(F|eigenvalues)"
    r"|settings\.phi2d_min"
    r"|simulation(\.(horizon|step|sample_period|history(\.[a-z0-9_\[\]]+)?|observer_guess|delay\.[a-z0-9_]+"
    r"|record_every|max_trace_points|monte_carlo\.runs|scenarios\[\d+\]\.switch_period))?)$"
)


def body_of(message):
    raw = (message or {}).get("content") or (message or {}).get("body") or {}
    if isinstance(raw, dict) and "$base64" in raw:
        try:
            return base64.b64decode(raw["$base64"]).decode("utf-8", "replace")
        except ValueError:
            return ""
    if isinstance(raw, dict) and "string" in raw:
        return raw["string"]
    return raw if isinstance(raw, str) else json.dumps(raw)


def main():
    st, base, report_dir = sys.argv[1:4]
    shutil.rmtree(report_dir, ignore_errors=True)  # judge this run's report, never an older one
    cmd = [st, "run", f"{base}/api/openapi.json", "--checks", "all", "-n", "40", "--seed", "1",
           "--report", "ndjson", "--report-dir", report_dir, "--no-color"]
    print("==", " ".join(cmd))
    run = subprocess.run(cmd, capture_output=True, text=True)
    summary = run.stdout[run.stdout.find("SUMMARY"):] if "SUMMARY" in run.stdout else run.stdout[-3000:]
    print(summary.strip())
    files = sorted(glob.glob(f"{report_dir}/*.ndjson"))
    if run.returncode not in (0, 1):  # 0: nothing found, 1: findings (judged below)
        print(f"FAIL: schemathesis exited with {run.returncode}:", run.stderr[-2000:])
        sys.exit(1)
    if not files:
        print("FAIL: schemathesis wrote no report:", run.stderr[-2000:])
        sys.exit(1)
    allowed, failures, scenarios = {}, [], 0
    for line in open(files[-1]):
        event = json.loads(line)
        sf = event.get("ScenarioFinished")
        if not sf:
            continue
        scenarios += 1
        rec = sf["recorder"]
        for case_id, checks in rec.get("checks", {}).items():
            for c in checks:
                if c.get("status") != "failure":
                    continue
                info = (c.get("failure_info") or {}).get("failure") or {}
                code, op = info.get("code", c["name"]), info.get("operation", rec.get("label"))
                response = ((rec.get("interactions") or {}).get(case_id) or {}).get("response") or {}
                status = response.get("status_code")
                text = body_of(response)
                field = None
                try:
                    field = json.loads(text).get("field")
                except (ValueError, AttributeError):
                    pass
                if c["name"] == "positive_data_acceptance" and status == 422 and field and SEMANTIC.match(field):
                    allowed[(op, field)] = allowed.get((op, field), 0) + 1
                    continue
                failures.append(f"{op}: {c['name']} ({code}) -> {status}: {text[:300]}")
    print(f"== {scenarios} scenarios; semantic refusals (allowed, see README):")
    for (op, field), n in sorted(allowed.items()):
        print(f"   {op}: {field} ({n})")
    for f in sorted(set(failures)):
        print("FAIL:", f)
    sys.exit(1 if failures or scenarios == 0 else 0)


if __name__ == "__main__":
    main()
