# Section `log_policy`: what carfuse.logs.timebase.clean_signals does with defects of
# recorded logs (its CleanPolicy documents each choice). Every repair is counted into
# the stage's metrics as <stage>.repairs.<what>.
type: object
additionalProperties: false
properties:
  nonfinite: {enum: [drop, error], description: "NaN/inf values or times"}
  duplicates: {enum: [drop, keep, error], description: "a stamp repeating the previous one"}
  non_monotonic: {enum: [sort, error], description: "a stamp earlier than its predecessor"}
  stamp_jumps: {enum: [drop, error], description: "stamps farther than max_jump_s from the median"}
  max_jump_s: {type: number, exclusiveMinimum: 0, description: "[s], default 86400"}
  max_drop_fraction: {type: number, minimum: 0, maximum: 1, description: "default 0.01"}
  gaps: {enum: [flag, error], description: "intervals longer than the gap threshold"}
  max_gap_s: {type: [number, "null"], exclusiveMinimum: 0, description: "[s]; null: gap_factor x median interval"}
  gap_factor: {type: number, exclusiveMinimum: 0, description: "default 5"}
