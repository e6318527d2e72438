#!/usr/bin/env bash
# A single-node Slurm for CI (Debian's slurm-wlm 22.05 + munge), started as plain processes
# (no systemd). Usage:
#   .ci/slurm.sh start   install when missing, write slurm.conf, start munged, slurmctld and
#                        slurmd, wait (bounded) until the node is idle
#   .ci/slurm.sh stop    stop the three daemons this script started (by their pid files)
# Everything lives under $SLURM_CI_DIR (default /tmp/ftsmc-slurm): config, spool, logs, pids.
set -euo pipefail

dir="${SLURM_CI_DIR:-/tmp/ftsmc-slurm}"
host="$(hostname -s)"

stop() {
  for d in slurmd slurmctld munged; do
    pidf="$dir/$d.pid"
    [ -f "$pidf" ] || continue
    pid="$(cat "$pidf")"
    if kill -0 "$pid" 2>/dev/null; then
      kill "$pid" 2>/dev/null || true
      for _ in $(seq 1 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
      kill -9 "$pid" 2>/dev/null || true
    fi
    rm -f "$pidf"
  done
}

start() {
  if ! command -v slurmctld >/dev/null 2>&1 || ! command -v munged >/dev/null 2>&1; then
    echo "== apt-get install --no-install-recommends slurm-wlm munge"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null
  fi
  stop
  mkdir -p "$dir"/{spool/ctld,spool/d,log,munge,munge-key}
  chmod 755 "$dir" "$dir/munge"
  chmod 700 "$dir/munge-key"
  chown munge:munge "$dir/munge" "$dir/munge-key"
  # munge: a key of our own (1 KiB, in a directory only munge reads), its socket, pid and log
  # under $dir/munge (the socket's directory must be searchable by every user).
  key="$dir/munge-key/munge.key"
  if [ ! -s "$key" ]; then
    dd if=/dev/urandom of="$key" bs=1024 count=1 status=none
  fi
  chown munge:munge "$key"
  chmod 400 "$key"
  sock="$dir/munge/munge.socket.2"
  su -s /bin/sh munge -c "/usr/sbin/munged --key-file=$key --socket=$sock --pid-file=$dir/munge/munged.pid --log-file=$dir/munge/munged.log --seed-file=$dir/munge/munged.seed"
  cp "$dir/munge/munged.pid" "$dir/munged.pid"
  cpus="$(nproc)"
  mem="$(awk '/MemTotal/ {print int($2 / 1024 * 0.9)}' /proc/meminfo)"
  cat >"$dir/slurm.conf" <<EOF
ClusterName=ftsmc-ci
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$sock
CredType=cred/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
ReturnToService=2
SlurmctldPort=16817
SlurmdPort=16818
StateSaveLocation=$dir/spool/ctld
SlurmdSpoolDir=$dir/spool/d
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
SlurmctldTimeout=30
SlurmdTimeout=30
InactiveLimit=0
MinJobAge=300
KillWait=5
Waittime=0
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=ci Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
  export SLURM_CONF="$dir/slurm.conf"
  /usr/sbin/slurmctld -f "$SLURM_CONF"
  /usr/sbin/slurmd -f "$SLURM_CONF"
  # Bounded wait: the node must be idle within 30 s.
  for _ in $(seq 1 60); do
    if [ "$(sinfo -h -n "$host" -o %t 2>/dev/null)" = "idle" ]; then
      echo "== slurm up: $(sinfo -h -o '%P %a %D %t %C')"
      return 0
    fi
    sleep 0.5
  done
  echo "Slurm did not come up within 30 s (node state: '$(sinfo -h -n "$host" -o %t 2>&1)'); logs:" >&2
  tail -n 20 "$dir/log/slurmctld.log" "$dir/log/slurmd.log" "$dir/munge/munged.log" >&2 || true
  stop
  return 1
}

case "${1:-}" in
  start) start ;;
  stop) stop ;;
  *) echo "usage: $0 start|stop" >&2; exit 2 ;;
esac
