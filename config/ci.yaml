# carfuse CI profile: the whole chain, small but real (issue 9).
#
#   snakemake -s <repo>/Snakefile -d <workdir> --configfile <repo>/config/ci.yaml
#
# How the files combine (the Snakefile's carfuse.config.workflow_config, which merges
# as Snakemake 9's `snakemake.utils.update_config` does): config/config.yaml beside the
# Snakefile (no copy in the work directory needed) is loaded first; then every
# `--configfile` in command-line order, then `--config KEY=VALUE`, are applied on top,
# which merges nested mappings key by key (recursively) but REPLACES lists and
# scalars whole. So this file only names what it changes; an `inputs:` list given
# here would replace the default list, not extend it; and an entry of `scenarios`
# cannot be deleted from here (deselect it with the list `simulate.scenarios`).
# `--config` parses nested values as strings, so perturbations of nested numbers go
# in an extra `--configfile` instead.
#
# Budget: one CI run <= 2-3 min on 2 cores from a warm environment, so that
# `python -m carfuse.regression derive-tolerances --seeds 8` stays feasible.
# Only sections that exist in config/config.yaml appear here (the schema refuses
# unknown keys). When a stage's section lands with something long in it, add its
# short version here, then regenerate the baseline (tests/regression/README.md).
# `derive-tolerances` shifts every integer seed key of the merged config (`seed`,
# `fusion.mc.base_seed`, ...) per run, so a stage seeded from its own key varies too.

scenarios:
  # The paper's section-5 run is 20 s at T = 0.048 s already: kept whole, it is the
  # run the fusion stage is scored on.
  stationary:
    # [s] 18750 samples at 0.048 s (default 1800 s). Not shorter: with 300 s the noise
    # stage refused the accelerometer log as not stationary (its random-walk bias
    # looked like a trend) at 2 of 9 master seeds; with 900 s at 0 of 12 (measured).
    duration_s: 900.0
  motor_bench_drive:
    duration_s: 0.5       # [s] 5000 samples at 10 kHz (default 2 s)
  motor_bench_steer:
    duration_s: 0.5       # [s]
  # ident (60 s) and ident_holdout (30 s) keep their default length: with 30 s / 15 s
  # the vehicle_id stage failed at the CI seed 20090101 ("VehicleParams.I_z must be
  # > 0, got -0.167"); with 60 s / 30 s it passed at that seed.

fusion:
  mc:
    n_runs: 24            # a few dozen Monte-Carlo seeds (default 100)
    runs_per_shard: 12    # two shards, one per core
