#!/usr/bin/env bash
# Stop what .ci/slurm/start.sh started, by the process ids it recorded, and remove the
# slurm.conf it wrote: with that file left behind and no controller, every `scontrol`
# (and snakemake-executor-plugin-slurm runs `scontrol show config` when it is imported,
# i.e. at every `snakemake` start) waits ~9 s for a timeout; without it, it fails at
# once (measured 9.0 s against 0.006 s). start.sh writes the file again when needed.
set -u
STATE=${CARFUSE_SLURM_STATE:-/tmp/carfuse-slurm}
MARK="# Written by carfuse .ci/slurm/start.sh"
[[ -f "$STATE/pids" ]] || exit 0
stopped=0
while read -r name pid; do
  [[ -n "${pid:-}" ]] || continue
  if kill -0 "$pid" 2>/dev/null; then
    kill "$pid" 2>/dev/null && printf '[slurm-stop] stopped %s (pid %s)\n' "$name" "$pid"
    for _ in $(seq 1 20); do kill -0 "$pid" 2>/dev/null || break; sleep 0.25; done
  fi
  stopped=1
done < <(tac "$STATE/pids")
: > "$STATE/pids"
# only a file this project wrote, and only when this call stopped what it started (a
# SLURM that was already running is not ours: start.sh recorded nothing for it)
if [[ $stopped -eq 1 ]] && grep -qF "$MARK" /etc/slurm/slurm.conf 2>/dev/null; then
  rm -f /etc/slurm/slurm.conf && echo "[slurm-stop] removed /etc/slurm/slurm.conf (ours)"
fi
