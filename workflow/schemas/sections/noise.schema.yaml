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
      additionalProperties: false
      # The keys carfuse.fusion.noise_model.SensorNoise.from_dict reads (a test keeps
      # this list and that reader in step).
      properties:
        model: {enum: [white, gauss_markov, random_walk, random_walk_plus_white, gauss_markov_plus_white]}
        a: {type: number, minimum: 0, maximum: 1, description: "AR(1) pole at sample_time_s [-]"}
        k2: {type: number, minimum: 0, description: "AR(1) driving-noise variance [unit^2]"}
        sample_time_s: {type: number, exclusiveMinimum: 0, description: "[s] the T of a and k2"}
        beta_per_s: {type: number, minimum: 0, description: "Gauss-Markov rate [1/s] (with q_continuous, instead of a, k2)"}
        q_continuous: {type: number, minimum: 0, description: "continuous driving-noise intensity [unit^2/s]"}
        r_white: {type: number, minimum: 0, description: "white measurement-noise variance [unit^2]"}
        white_var: {type: number, minimum: 0, description: "alias of r_white"}
        init_std: {type: number, minimum: 0, description: "initial error spread [unit]"}
  channels:
    type: array
    items: {enum: [accel_x, accel_y, accel_z, gyro_x, gyro_y, gyro_z, tachometer, compass, potentiometer, mag_x, mag_y, mag_z]}
    uniqueItems: true
    minItems: 1
  options:
    # carfuse.noise.NoiseOptions: each `default` is that dataclass's
    # (tests/test_config_schema.py fails when they disagree)
    type: object
    additionalProperties: false
    properties:
      criterion: {enum: [bic, aic], default: bic}
      ar1_method: {enum: [mle, ols, yule_walker], default: mle}
      max_ar_order: {type: integer, minimum: 1, default: 5}
      ljung_box_lags: {type: array, items: {type: integer, minimum: 1}, minItems: 1, default: [5, 10, 20, 50]}
      alpha_whiteness: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, default: 0.01}
      alpha_unit_root: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, default: 0.05}
      alpha_stationarity: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, default: 1.0e-5}
      on_nonstationary: {enum: [raise, trim], default: raise}
      max_trims: {type: integer, minimum: 0, default: 3}
      min_samples: {type: integer, minimum: 2, default: 200}
      target_a_se: {type: ["number", "null"], exclusiveMinimum: 0, default: null}
      target_k2_rel_se: {type: ["number", "null"], exclusiveMinimum: 0, default: null}
      max_dt_jitter: {type: number, exclusiveMinimum: 0, default: 0.05}
      allan_per_decade: {type: integer, minimum: 1, default: 10}
      allan_max_fraction: {type: number, exclusiveMinimum: 0, maximum: 0.5, default: 0.25}
      allan_ci: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, default: 0.95}
      time_domain_max_samples: {type: integer, minimum: 1000, default: 65536, description: "leading samples the time-domain fits and tests use (the Allan variance uses all)"}
