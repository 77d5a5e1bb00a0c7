# Section `log_policy`: what carfuse.logs.timebase.clean_signals does with defects of
# recorded logs (its CleanPolicy documents each choice). Every repair is counted into
# the stage's metrics as <stage>.repairs.<what>. Each `default` here is CleanPolicy's
# (tests/test_config_schema.py fails when the two disagree).
type: object
additionalProperties: false
properties:
  nonfinite: {enum: [drop, error], default: drop, description: "NaN/inf values or times"}
  duplicates: {enum: [drop, keep, error], default: drop, description: "a stamp repeating the previous one"}
  non_monotonic: {enum: [sort, error], default: sort, description: "a stamp earlier than its predecessor"}
  stamp_jumps: {enum: [drop, error], default: drop, description: "samples cut off by steps between stamps longer than max_jump_s"}
  max_jump_s:
    type: [number, "null"]
    exclusiveMinimum: 0
    default: null
    description: "[s]; null: 1 s or 20 median sample intervals, whichever is longer"
  max_drop_fraction: {type: number, minimum: 0, maximum: 1, default: 0.01, description: "largest fraction of a signal stamp_jumps may drop"}
  gaps: {enum: [flag, error], default: flag, description: "intervals longer than the gap threshold: counted and never bridged (flag), or an error"}
  max_gap_s: {type: [number, "null"], exclusiveMinimum: 0, default: null, description: "[s]; null: gap_factor x median interval"}
  gap_factor: {type: number, exclusiveMinimum: 0, default: 5.0, description: "see max_gap_s"}
  outliers: {enum: [drop, error], default: drop, description: "values outside the signal's physical range (carfuse.logs.signals.PLAUSIBLE_RANGES)"}
  max_wheel_rate_rad_s: {type: number, exclusiveMinimum: 0, default: 1000.0, description: "[rad/s] the tachometer's physical range, the robot's declaration (1000: a 5 cm wheel at 50 m/s)"}
  truncated_rows: {enum: [drop, error], default: drop, description: "a CSV's last row cut by an interrupted write"}
