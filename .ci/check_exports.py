#!/usr/bin/env python3
"""Re-run every example's LMIs outside the studio and compare the verdicts (issue 11).

For each design request in examples/ (a JSON object with a "plant"):

1. `ftsmc-studio design EX` gives the studio's result; every LMI result in it is found by
   walking the document (objects with "criterion" and "feasible"), independently of the
   export's own embedded copy;
2. `ftsmc-studio export cvxpy EX` is run with this Python (a venv with cvxpy and clarabel
   from PyPI); its last output line maps each criterion to {feasible, margin};
3. every verdict must equal the studio's (true / false / null alike), and every decided
   margin must agree within MARGIN_TOL (SPEC §7 states feasibility to 1e-7 of the data's
   scale; the margins are relative ones of the equilibrated problem, whose data scale is 1);
4. `ftsmc-studio export yalmip EX` must parse in Octave (`__parse_file__`), and its data part
   must run in Octave and define one problem per criterion, with the same names.

Usage: check_exports.py BINARY [OCTAVE]   (exit 1 on any disagreement)
"""
import json
import os
import subprocess
import sys
import tempfile

MARGIN_TOL = 1e-7
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def studio_lmis(doc):
    """{key: (feasible, margin)} with the export's names (see server/export/mod.rs)."""
    out = {}
    obs, sl = doc["observer"], doc["sliding"]
    out[obs["lmi"]["criterion"]] = obs["lmi"]
    for section, part in (("observer", obs), ("sliding", sl)):
        for c in (part.get("delay_chart") or {}).get("certified", []):
            out[f"{section}.delay_chart.{c['result']['criterion']}"] = c["result"]
    out[sl["paper"]["criterion"]] = sl["paper"]
    out[sl["lk_delay_independent"]["criterion"]] = sl["lk_delay_independent"]
    if sl.get("delay_dependent"):
        r = sl["delay_dependent"]["result"]
        out[f"sliding.delay_dependent.{r['criterion']}"] = r
    return out


def main():
    binary = sys.argv[1]
    octave = sys.argv[2] if len(sys.argv) > 2 else None
    failures, checked, worst = [], 0, 0.0
    examples = sorted(f for f in os.listdir(os.path.join(ROOT, "examples")) if f.endswith(".json"))
    with tempfile.TemporaryDirectory() as tmp:
        for name in examples:
            path = os.path.join(ROOT, "examples", name)
            with open(path) as f:
                if "plant" not in json.load(f):
                    continue
            d = subprocess.run([binary, "design", path], capture_output=True, text=True)
            if d.returncode not in (0, 2):
                failures.append(f"{name}: design failed: {d.stderr.strip()}")
                continue
            studio = studio_lmis(json.loads(d.stdout))
            script = os.path.join(tmp, name.replace(".json", "_lmis.py"))
            subprocess.run([binary, "export", "cvxpy", path, "--out", script], check=True)
            run = subprocess.run([sys.executable, script], capture_output=True, text=True)
            if run.returncode != 0:
                failures.append(f"{name}: the CVXPY script failed:\n{run.stderr}")
                continue
            print(f"== {name}\n{run.stdout.rstrip()}")
            theirs = json.loads(run.stdout.strip().splitlines()[-1])
            # Results without a solved problem (not exported; listed in the script's header).
            ours = {k: v for k, v in studio.items() if v.get("status") not in ("unsolved", "invalid_input", "setup_error")}
            if set(theirs) != set(ours):
                failures.append(f"{name}: criteria differ: script {sorted(theirs)} vs studio {sorted(ours)}")
            for key in sorted(set(theirs) & set(ours)):
                a, b = theirs[key], ours[key]
                checked += 1
                if a["feasible"] != b["feasible"]:
                    failures.append(f"{name}: {key}: CVXPY {a['feasible']} vs studio {b['feasible']}")
                elif b["feasible"] is not None:
                    diff = abs(a["margin"] - b["margin"])
                    worst = max(worst, diff)
                    if diff > MARGIN_TOL:
                        failures.append(f"{name}: {key}: margin {a['margin']:.9e} vs {b['margin']:.9e} (|diff| {diff:.2e})")
            if octave:
                m = os.path.join(tmp, name.replace(".json", "_lmis.m").replace("-", "_"))
                subprocess.run([binary, "export", "yalmip", path, "--out", m], check=True)
                with open(m) as f:
                    text = f.read()
                data = text.split("% The margin program and the verdict")[0]
                data_file = os.path.join(tmp, "data_part.m")
                with open(data_file, "w") as f:
                    f.write(data)
                probe = (
                    f"__parse_file__('{m}'); run('{data_file}'); "
                    "for q = 1:numel(problems), printf('%s\\n', problems{q}.key); end"
                )
                o = subprocess.run([octave, "-q", "--no-gui", "--eval", probe], capture_output=True, text=True)
                keys = [k for k in o.stdout.splitlines() if k.strip()]
                if o.returncode != 0:
                    failures.append(f"{name}: Octave rejects the YALMIP script:\n{o.stderr}")
                elif sorted(keys) != sorted(theirs):
                    failures.append(f"{name}: the YALMIP script's criteria {keys} differ from {sorted(theirs)}")
                else:
                    print(f"   YALMIP script: parses in Octave, data defines the same {len(keys)} criteria")
    print(f"== {checked} criteria compared; largest margin difference {worst:.2e} (tolerance {MARGIN_TOL:.0e})")
    for f in failures:
        print("FAIL:", f)
    sys.exit(1 if failures or checked == 0 else 0)


if __name__ == "__main__":
    main()
