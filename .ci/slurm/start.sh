#!/usr/bin/env bash
# Start a single-node SLURM (Debian packages, munge, slurmctld, slurmd) as root,
# without systemd, for `make test-cluster`. Everything lives under $STATE (default
# /tmp/carfuse-slurm); the daemons' process ids are written to $STATE/pids so that
# stop.sh ends exactly what this script started.
#
# Exit codes: 0 started; 3 cannot start here (not root, no apt, install failed) —
# the caller reports that plainly and skips the cluster test.
#
# Idempotent: a SLURM that already answers (started by an earlier call, or a real
# site's) is used as it is and nothing is recorded, so stop.sh leaves it alone; a
# nested call (`.ci/run` starts, then `make test-cluster` starts again) keeps the
# first call's record. slurm.conf is written only when absent or written by us.
set -euo pipefail
STATE=${CARFUSE_SLURM_STATE:-/tmp/carfuse-slurm}
mkdir -p "$STATE"
touch "$STATE/pids"
# The daemons fork into the background: their pid is the one in their pid file (or,
# failing that, the newest process of that name once the fork has happened).
daemon_pid() {
  local name=$1 file=$2
  for _ in $(seq 1 40); do
    if [[ -s $file ]] && kill -0 "$(cat "$file")" 2>/dev/null; then cat "$file"; return; fi
    sleep 0.25
  done
  pgrep -xn "$name"
}
log() { printf '[slurm-start] %s\n' "$*"; }
MARK="# Written by carfuse .ci/slurm/start.sh"

slurm_up() { sinfo -h -o '%T' 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; }
if command -v sinfo >/dev/null && slurm_up; then
  log "SLURM already up: $(sinfo -h -o '%P %T %c CPUs' | head -n1) (left as it is)"
  exit 0
fi

if [[ $(id -u) -ne 0 ]]; then log "not root: cannot install or start SLURM"; exit 3; fi
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v munged >/dev/null; then
  if ! command -v apt-get >/dev/null; then log "no apt-get: cannot install SLURM"; exit 3; fi
  log "installing slurmctld slurmd slurm-client munge (Debian packages)"
  if ! { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurmctld slurmd slurm-client munge; } >"$STATE/apt.log" 2>&1; then
    log "apt-get install failed (see $STATE/apt.log)"; exit 3
  fi
  INSTALLED=1
fi

HOST=$(hostname -s)
CPUS=$(nproc)
MEM_MB=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 1024 ))
mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm /run/munge /var/lib/munge /var/log/munge /etc/munge

# munge: a fresh key, then the daemon (socket in /run/munge).
if [[ ! -s /etc/munge/munge.key ]]; then
  dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key status=none
fi
chown -R munge:munge /etc/munge /var/lib/munge /var/log/munge /run/munge 2>/dev/null || true
chmod 0700 /etc/munge; chmod 0400 /etc/munge/munge.key
if pgrep -x munged >/dev/null; then
  # A munged started by the packages' install scripts just now is ours to stop too.
  if [[ ${INSTALLED:-0} -eq 1 ]]; then echo "munged $(daemon_pid munged /run/munge/munged.pid)" >> "$STATE/pids"; fi
else
  if id munge >/dev/null 2>&1; then
    runuser -u munge -- /usr/sbin/munged --force
  else
    /usr/sbin/munged --force
  fi
  sleep 0.5
  echo "munged $(daemon_pid munged /run/munge/munged.pid)" >> "$STATE/pids"
fi

if [[ -s /etc/slurm/slurm.conf ]] && ! grep -qF "$MARK" /etc/slurm/slurm.conf; then
  log "/etc/slurm/slurm.conf exists and is not ours: not overwriting a site's SLURM"; exit 3
fi
cat > /etc/slurm/slurm.conf <<CONF
$MARK: a single-node test cluster.
ClusterName=carfuse
SlurmctldHost=$HOST
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
MpiDefault=none
ReturnToService=2
SchedulerType=sched/backfill
InactiveLimit=0
KillWait=5
MinJobAge=300
NodeName=$HOST CPUs=$CPUS RealMemory=$MEM_MB State=UNKNOWN
PartitionName=debug Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
CONF

if ! pgrep -x slurmctld >/dev/null; then
  /usr/sbin/slurmctld -c -i
  echo "slurmctld $(daemon_pid slurmctld /run/slurmctld.pid)" >> "$STATE/pids"
fi
if ! pgrep -x slurmd >/dev/null; then
  /usr/sbin/slurmd -c
  echo "slurmd $(daemon_pid slurmd /run/slurmd.pid)" >> "$STATE/pids"
fi

for _ in $(seq 1 60); do
  if slurm_up; then
    log "node $HOST up: $(sinfo -h -o '%P %T %c CPUs')"
    exit 0
  fi
  scontrol update nodename="$HOST" state=resume >/dev/null 2>&1 || true
  sleep 1
done
log "SLURM did not come up within 60 s; see /var/log/slurm/"
exit 3
