description: Stage motor_id (fit of the DC motor transfer function (10)).
type: object
additionalProperties: false
required: [motors, structure, validation_fraction, n_starts, max_lag, known]
properties:
  motors:
    type: array
    items: {enum: [drive, steer]}
    uniqueItems: true
  structure: {enum: [second_order, first_order]}
  validation_fraction: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
  n_starts: {type: integer, minimum: 0}
  max_lag: {type: integer, minimum: 1}
  input_delay_samples: {type: integer}
  fastest_time_constant_s: {type: ["number", "null"], exclusiveMinimum: 0}
  resample_dt: {type: ["number", "null"], exclusiveMinimum: 0}
  max_gap_s: {type: ["number", "null"], exclusiveMinimum: 0}
  known:
    type: object
    additionalProperties: false
    properties:
      drive: {$ref: "#/$defs/known"}
      steer: {$ref: "#/$defs/known"}
$defs:
  known:
    type: object
    additionalProperties: false
    properties:
      K_m_equals_K_b: {type: boolean}
      J: {type: number, exclusiveMinimum: 0}
      K_m: {type: number, exclusiveMinimum: 0}
      K_b: {type: number, exclusiveMinimum: 0}
      R: {type: number, exclusiveMinimum: 0}
      L: {type: number, exclusiveMinimum: 0}
      K_f: {type: number, minimum: 0}
      gear_ratio: {type: number, exclusiveMinimum: 0}
