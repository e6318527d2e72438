#!/usr/bin/env bash
# Side-by-side timing of the studio's /api/lmi and CVXPY + Clarabel on the observer LMI (17).
# Makes a venv with cvxpy and clarabel from PyPI (once, under the target dir), builds and
# starts the studio on 127.0.0.1:18080 with its response cache off, runs cvxpy_peer.py with
# the given arguments (e.g. --sizes 2,4,8,16,32 --json artifacts/peer.json), stops the studio.
set -euo pipefail
cd "$(dirname "$0")/../.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/ftsmc-studio/target}"
venv="$CARGO_TARGET_DIR/peers-venv"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check "cvxpy==1.9.3" "clarabel==0.11.1" numpy
fi
cargo build --release --quiet
"$CARGO_TARGET_DIR/release/ftsmc-studio" serve --addr 127.0.0.1:18080 --data-dir "$CARGO_TARGET_DIR/peers-data" \
  --cache-entries 0 >/dev/null 2>&1 &
pid=$!
trap 'kill $pid 2>/dev/null || true' EXIT
for _ in $(seq 1 100); do
  curl -sf http://127.0.0.1:18080/api/health >/dev/null 2>&1 && break
  sleep 0.1
done
"$venv/bin/python" benches/peers/cvxpy_peer.py --url http://127.0.0.1:18080 "$@"
