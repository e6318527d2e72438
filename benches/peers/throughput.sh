#!/usr/bin/env bash
# /api/design throughput at 32 connections (wrk, Debian's package), uncached and with every
# request distinct (benches/peers/design_post.lua), first on an idle studio, then with a
# background batch job running. Usage: benches/peers/throughput.sh [seconds, default 20]
set -euo pipefail
cd "$(dirname "$0")/../.."
secs="${1:-20}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/ftsmc-studio/target}"
command -v wrk >/dev/null || { echo "needs wrk (apt-get install wrk)" >&2; exit 1; }
cargo build --release --quiet
port=18090
"$CARGO_TARGET_DIR/release/ftsmc-studio" serve --addr 127.0.0.1:$port --data-dir "$CARGO_TARGET_DIR/throughput-data" \
  --cache-entries 0 >/dev/null 2>&1 &
pid=$!
trap 'kill $pid 2>/dev/null || true' EXIT
for _ in $(seq 1 100); do curl -sf http://127.0.0.1:$port/api/health >/dev/null && break; sleep 0.1; done
echo "== idle studio: POST /api/design, 32 connections, ${secs} s"
wrk -t2 -c32 -d"${secs}s" --timeout 10s -s benches/peers/design_post.lua http://127.0.0.1:$port | grep -E "^(requests|throughput)"
echo "== with a batch job running (examples/matched.json, 1000 Monte Carlo runs, T = 20 s, h = 1e-4: 2e8 steps)"
python3 - "$port" <<'PY'
import json, sys, urllib.request
port = sys.argv[1]
req = json.load(open("examples/matched.json"))
req["simulation"]["horizon"] = 20.0
req["simulation"]["step"] = 1e-4
req["simulation"]["monte_carlo"] = {"runs": 1000, "seed": 1}
r = urllib.request.Request(f"http://127.0.0.1:{port}/api/jobs", json.dumps(req).encode(), {"Content-Type": "application/json"})
print("job:", json.load(urllib.request.urlopen(r))["id"])
PY
wrk -t2 -c32 -d"${secs}s" --timeout 10s -s benches/peers/design_post.lua http://127.0.0.1:$port | grep -E "^(requests|throughput)"
curl -s http://127.0.0.1:$port/api/health | python3 -c 'import json,sys; h=json.load(sys.stdin); print("jobs after:", h["jobs"])'
