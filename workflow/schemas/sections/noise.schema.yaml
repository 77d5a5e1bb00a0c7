description: Stage noise (inverse shaping filter, whiteness tests, composite model on the Allan variance).
type: object
additionalProperties: false
required: [channels, options]
properties:
  fallback:
    type: object
    description: per-sensor noise models used without a still log (keys as in a noise artifact)
    propertyNames: {enum: [accel_x, accel_y, accel_z, gyro_x, gyro_y, gyro_z, tachometer, compass, potentiometer, mag_x, mag_y, mag_z]}
    additionalProperties:
      type: object
      required: [model]
      properties:
        model: {enum: [white, gauss_markov, random_walk, random_walk_plus_white, gauss_markov_plus_white]}
  channels:
    type: array
    items: {enum: [accel_x, accel_y, accel_z, gyro_x, gyro_y, gyro_z, tachometer, compass, potentiometer, mag_x, mag_y, mag_z]}
    uniqueItems: true
    minItems: 1
  options:
    type: object
    additionalProperties: false
    properties:
      criterion: {enum: [bic, aic]}
      ar1_method: {enum: [mle, ols, yule_walker]}
      max_ar_order: {type: integer, minimum: 1}
      ljung_box_lags: {type: array, items: {type: integer, minimum: 1}, minItems: 1}
      alpha_whiteness: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      alpha_unit_root: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      alpha_stationarity: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      on_nonstationary: {enum: [raise, trim]}
      max_trims: {type: integer, minimum: 0}
      min_samples: {type: integer, minimum: 2}
      target_a_se: {type: ["number", "null"], exclusiveMinimum: 0}
      target_k2_rel_se: {type: ["number", "null"], exclusiveMinimum: 0}
      max_dt_jitter: {type: number, exclusiveMinimum: 0}
      allan_per_decade: {type: integer, minimum: 1}
      allan_max_fraction: {type: number, exclusiveMinimum: 0, maximum: 0.5}
      allan_ci: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      time_domain_max_samples: {type: integer, minimum: 1000, description: "leading samples the time-domain fits and tests use (the Allan variance uses all)"}
