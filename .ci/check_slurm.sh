#!/usr/bin/env bash
# The sharded batch on a real (single-node) Slurm, against the same batch on one machine.
# Usage: .ci/check_slurm.sh BINARY RERUN_CLI ARTIFACTS_DIR   (Slurm up, SLURM_CONF set: .ci/slurm.sh)
#
# 1. The example Monte Carlo batch (examples/matched.json, 2 scenarios × 5 runs, short horizon)
#    is simulated on this machine: local.json + local.rrd.
# 2. `ftsmc-studio slurm --shards 3` writes the sbatch script; `sbatch` runs it: a 3-task array
#    (`simulate --shard I/3`) and the merge it submits (`--dependency=afterok`).
# 3. The merged result must be local.json byte for byte from `runs` on, and equal in `design`
#    but for its wall-clock timings (.ci/same_result.py), the merged recording must pass
#    `rerun rrd verify` and hold the same data as local.rrd (`rerun rrd compare --unordered`,
#    every chunk but the recordings' own start-time property).
# 4. The same batch through `serve --executor slurm --slurm-shards 3` (POST /api/jobs): the
#    job's result equals the local one (.ci/slurm_job_check.py), its recording is verified and
#    compared the same way.
# Every wait is bounded (120 s for the whole job) and fails with the job's state and logs.
set -euo pipefail

bin="$1"
rerun_cli="$2"
artifacts="$3"
here="$(cd "$(dirname "$0")/.." && pwd)"
work="$(mktemp -d /tmp/ftsmc-slurm-check.XXXXXX)"
mkdir -p "$work/local" "$work/cluster" "$artifacts"

python3 - "$here/examples/matched.json" "$work/request.json" <<'EOF'
import json, sys
v = json.load(open(sys.argv[1]))
s = v["simulation"]
s["horizon"] = 0.2
s["step"] = 0.001
s["max_trace_points"] = 50
s["scenarios"] = [
    {"uncertainty": "none", "disturbance": "none", "seed": 1},
    {"uncertainty": "adversarial", "disturbance": "adversarial", "seed": 2},
]
s["monte_carlo"] = {"runs": 5, "seed": 3, "x0_spread": 0.2}
s["record_runs"] = 10
json.dump(v, open(sys.argv[2], "w"), indent=2)
EOF

# 1. One machine. `--out merged.rrd` from its own directory, so its `recording` member is the
#    same text as the merge's (which writes merged.rrd in the Slurm work directory).
(cd "$work/local" && "$bin" simulate "$work/request.json" --out merged.rrd >local.json)

# 2. The cluster.
"$bin" slurm "$work/request.json" --shards 3 --time 00:05:00 --cpus-per-task 1 \
  --workdir "$work/cluster" --out "$work/job.sh"
cp "$work/job.sh" "$artifacts/slurm-job.sh"
array="$(sbatch --parsable "$work/job.sh")"
echo "== submitted the 3-task array as job $array"
deadline=$((SECONDS + 120))
fail() {
  echo "Slurm check FAILED: $1" >&2
  squeue -a >&2 || true
  scontrol show job "$array" >&2 || true
  [ -s "$work/cluster/merge.jobid" ] && scontrol show job "$(cat "$work/cluster/merge.jobid")" >&2 || true
  cp "$work"/cluster/slurm-*.out "$artifacts/" 2>/dev/null || true
  tail -n 5 "$work"/cluster/slurm-*.out >&2 || true
  exit 1
}
# `rerun rrd compare --unordered A B`, where the only chunks allowed to differ are the
# recordings' own `/__properties` (their start time, which differs between any two recordings).
same_recording() {
  local out rc=0
  out="$("$rerun_cli" rrd compare --unordered "$1" "$2" 2>&1)" || rc=$?
  [ "$rc" -eq 0 ] && return 0
  local paths
  paths="$(printf '%s\n' "$out" | sed -n 's/.*rerun:entity_path: \([^ ]*\).*/\1/p' | sort -u)"
  if [ "$paths" = "/__properties" ]; then return 0; fi
  printf '%s\n' "$out" | head -n 60 >&2
  return 1
}
while [ ! -s "$work/cluster/merged.json" ]; do
  [ "$SECONDS" -lt "$deadline" ] || fail "no merged.json after 120 s"
  if [ -s "$work/cluster/merge.jobid" ]; then
    m="$(cat "$work/cluster/merge.jobid")"
    state="$(scontrol show job "$m" 2>/dev/null | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p')"
    case "$state" in
      FAILED | CANCELLED | TIMEOUT | NODE_FAIL | OUT_OF_MEMORY) fail "the merge job $m ended $state" ;;
    esac
  fi
  state="$(scontrol show job "$array" 2>/dev/null | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' | sort -u | tr '\n' ' ')"
  case "$state" in
    *FAILED* | *CANCELLED* | *TIMEOUT*) fail "an array task ended: $state" ;;
  esac
  sleep 0.5
done
cp "$work"/cluster/slurm-*.out "$artifacts/" 2>/dev/null || true
echo "== the merge finished: $(ls "$work/cluster" | tr '\n' ' ')"

# 3. Bit for bit, and a valid recording with the same data.
python3 "$here/.ci/same_result.py" "$work/local/local.json" "$work/cluster/merged.json" --bytes \
  || fail "the merged result differs from the one-machine result"
"$rerun_cli" rrd verify "$work/cluster/merged.rrd" || fail "rerun rrd verify refused merged.rrd"
same_recording "$work/local/merged.rrd" "$work/cluster/merged.rrd" \
  || fail "the merged recording does not hold the one-machine recording's data"
runs="$(python3 -c "import json,sys; print(len(json.load(open(sys.argv[1]))['runs']))" "$work/cluster/merged.json")"
echo "== Slurm CLI: 3 shards of $runs runs merged; merged.json = local.json (byte for byte from runs on); merged.rrd verified and equal to local.rrd"
cp "$work/cluster/merged.json" "$artifacts/slurm-merged.json"

# 4. The same batch as a job of `serve --executor slurm --slurm-shards 3`.
mkdir -p "$work/data"
"$bin" serve --addr 127.0.0.1:18091 --data-dir "$work/data" --executor slurm --slurm-shards 3 \
  --slurm-time 00:05:00 >"$artifacts/slurm-server.log" 2>&1 &
srv=$!
trap 'kill "$srv" 2>/dev/null || true' EXIT
python3 "$here/.ci/slurm_job_check.py" http://127.0.0.1:18091 "$work/request.json" "$work/local/local.json" \
  "$work/served.rrd" || fail "the job of serve --executor slurm (artifacts/slurm-server.log)"
"$rerun_cli" rrd verify "$work/served.rrd" || fail "rerun rrd verify refused the served job's recording"
same_recording "$work/local/merged.rrd" "$work/served.rrd" \
  || fail "the served job's recording does not hold the one-machine recording's data"
kill "$srv" 2>/dev/null || true
wait "$srv" 2>/dev/null || true
trap - EXIT
rm -rf "$work"
