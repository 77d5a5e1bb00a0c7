#!/usr/bin/env bash
# Stop what .ci/slurm/start.sh started, by the process ids it recorded.
set -u
STATE=${CARFUSE_SLURM_STATE:-/tmp/carfuse-slurm}
[[ -f "$STATE/pids" ]] || exit 0
tac "$STATE/pids" | while read -r name pid; do
  [[ -n "${pid:-}" ]] || continue
  if kill -0 "$pid" 2>/dev/null; then
    kill "$pid" 2>/dev/null && printf '[slurm-stop] stopped %s (pid %s)\n' "$name" "$pid"
    for _ in $(seq 1 20); do kill -0 "$pid" 2>/dev/null || break; sleep 0.25; done
  fi
done
: > "$STATE/pids"
