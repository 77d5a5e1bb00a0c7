# Snakemake profile for a SLURM cluster (snakemake-executor-plugin-slurm >= 2).
# On a login node, from the repository root:
#   .venv/bin/snakemake --profile workflow/profiles/slurm
# Snakemake itself stays on the login node (it submits and polls, using little CPU);
# each job becomes one sbatch job, so Monte-Carlo shards and per-bag jobs spread over
# the nodes. Adapt slurm_partition (and slurm_account, or keep slurm-no-account) to
# your site: `sinfo` lists the partitions. The repository (and its .venv) and the
# working directory must be on a file system the compute nodes share.
executor: slurm
jobs: 100                       # jobs queued at once
latency-wait: 60                # shared file systems can lag behind job ends [s]
retries: 2                      # a killed or failed job is resubmitted twice, then reported
                                # (fusion_mc and fusion_mc_merge ask more memory and time per attempt)
rerun-incomplete: true
keep-going: true                # independent jobs go on when one fails
printshellcmds: true
slurm-no-account: true          # sites without accounting; remove and set slurm_account otherwise
# Job states from squeue (sites without an accounting database, no sacct). squeue
# keeps an ended job for MinJobAge (`scontrol show config`; default 300 s), which
# must exceed 3x the polling interval below; with sacct available and a smaller
# MinJobAge the plugin switches to sacct by itself.
slurm-status-command: squeue
slurm-keep-successful-logs: true  # keep SLURM's per-job logs (job ids) under .snakemake/slurm_logs
# Polling: squeue is asked 40 s after a job ended, +10 s per check that sees none
# end (the plugin's rule). Shards of minutes (fusion.mc.runs_per_shard) keep this
# small; lower it only on a test cluster (make test-cluster uses 1 s).
slurm-init-seconds-before-status-checks: 40
default-resources:
  slurm_partition: debug        # the partition of .ci/slurm/start.sh; set yours
  mem_mb: 1000
  runtime: 30                   # [min]
  cpus_per_task: 1
