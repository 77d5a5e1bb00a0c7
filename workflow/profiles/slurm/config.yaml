# Snakemake profile for a SLURM cluster (snakemake-executor-plugin-slurm).
# On a login node, from the repository root:
#   .venv/bin/snakemake --profile workflow/profiles/slurm
# Each job becomes one sbatch job; Monte-Carlo shards and per-bag jobs spread over
# the nodes. Adapt slurm_partition (and slurm_account, or keep slurm-no-account)
# to your site; `sinfo` lists the partitions.
executor: slurm
jobs: 100                       # jobs queued at once
latency-wait: 60                # shared file systems can lag behind job ends [s]
retries: 2                      # a killed or failed job is resubmitted twice, then reported
rerun-incomplete: true
keep-going: true                # independent jobs go on when one fails
printshellcmds: true
slurm-no-account: true          # sites without accounting; remove and set slurm_account otherwise
slurm-status-command: squeue    # sites without an accounting database (no sacct)
slurm-keep-successful-logs: true  # keep SLURM's per-job logs (job ids) under .snakemake/slurm_logs
default-resources:
  slurm_partition: debug
  mem_mb: 1000
  runtime: 30                   # [min]
  cpus_per_task: 1
