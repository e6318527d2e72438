#!/usr/bin/env bash
# The bit-for-bit request set (issue 7): every output of the studio's command line on it, with
# the fields that measure time or name a random recording removed, written to OUTDIR. Run it
# with a build of two commits and `diff -r` the two directories: a refactoring that keeps the
# results leaves no difference.
#   benches/bitcheck/run.sh BINARY OUTDIR
# Requests: `design`, `surfaces` and `export cvxpy` of every design example, `delay` of
# examples/delay_gu.json, and `simulate` of the six requests here (adversarial scenarios,
# Monte Carlo, zero-order hold with a sinusoidal delay, open loop, d below the step, a boundary
# layer), each at T ≤ 2 s.
set -euo pipefail
bin=$1; out=$2
here="$(cd "$(dirname "$0")" && pwd)"; root="$(cd "$here/../.." && pwd)"
mkdir -p "$out"
strip() {
  python3 -c '
import json, sys
VOLATILE = ("_ms", "recording", "recording_id", "elapsed_secs")
def clean(v):
    if isinstance(v, dict):
        return {k: clean(x) for k, x in v.items() if not (k.endswith("_ms") or k in VOLATILE)}
    if isinstance(v, list):
        return [clean(x) for x in v]
    return v
json.dump(clean(json.load(sys.stdin)), sys.stdout, indent=1, sort_keys=True)
print()'
}
for ex in infeasible matched mismatched route_a_unrealizable tradeoff; do
  f="$root/examples/$ex.json"
  { "$bin" design "$f" || [ $? -eq 2 ]; } 2>/dev/null | strip > "$out/design_$ex.json"
  "$bin" surfaces "$f" 2>/dev/null | strip > "$out/surfaces_$ex.json"
  "$bin" export cvxpy "$f" > "$out/export_$ex.py"
done
"$bin" delay "$root/examples/delay_gu.json" 2>/dev/null | strip > "$out/delay_gu.json"
for f in "$here"/sim_*.json; do
  "$bin" simulate "$f" 2>/dev/null | strip > "$out/$(basename "$f")"
done
echo "wrote $(ls "$out" | wc -l) outputs to $out"
