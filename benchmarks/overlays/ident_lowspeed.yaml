# Proposed addition to config/config.yaml (issue 16, floor 1): a second identification
# log that holds the drive at low speeds, so that the Stribeck peak of the drive
# friction (Fs_d, Vs_d, alpha_d) is determined. Merged by the benchmarks with
# --overlay, and by Snakemake with --configfile (mappings merge, lists are replaced).
#
# Why (measured, benchmarks/bench_ident_seeds.py): on the default seed's `ident` log
# the drive never dwells below ~3 V_s (it crosses zero speed only in transients), so
# Fs_d trades against the shape (V_s, alpha) (correlation -0.99): Fs_d +33 %, relative
# standard error 47 % (with the true motors +33 % too: not the motor identification).
# Given the shape, Fs_d would have a 3.5 % standard error. The levels: the drive's
# breakaway voltage is Fs_d R / (n K_m) = 0.3 V and its back-EMF K_b n / r = 2 V per
# m/s, so holds of +-0.7 V span 0 to ~0.25 m/s = 0 to 5 V_s of the default robot.
scenarios:
  ident_lowspeed:         # slow drive, both directions: the friction curve near zero speed
    kind: vehicle
    seed_offset: 6
    duration_s: 30.0
    sample_time_s: 0.01
    input_hold: zoh
    inputs:
      drive_voltage:
        - {kind: random_steps, low: -0.7, high: 0.7, min_hold_s: 1.0, max_hold_s: 4.0}
      steer_voltage:
        - {kind: random_steps, low: -1.2, high: 1.2, min_hold_s: 0.3, max_hold_s: 2.0}
simulate:
  scenarios: [paper, stationary, motor_bench_drive, motor_bench_steer, ident, ident_holdout, ident_lowspeed]
logs:
  ident:
    - results/simulate/ident.mcap
    - results/simulate/ident_lowspeed.mcap
