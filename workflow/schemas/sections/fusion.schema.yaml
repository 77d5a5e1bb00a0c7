description: Stage fusion (estimators, observability, Monte-Carlo).
type: object
additionalProperties: false
required: [enabled, use_identified, noise_settings, estimators_config, mc]
$defs:
  # carfuse.fusion.estimators.ESTIMATORS (tests/test_config_schema.py keeps them equal)
  estimator: {enum: [odometry, accelerometer, compass, kf_full, kf_observable, rts, ukf]}
properties:
  enabled: {type: boolean}
  use_identified: {type: boolean}
  noise_settings:
    type: object
    description: extra carfuse.fusion.NoiseModel fields (checked by the library)
  magnetometer:
    type: object
    additionalProperties: false
    description: the compass role from mag_x, mag_y when the log has no compass
    properties:
      declination_rad: {type: number, description: "declared declination, east positive [rad]"}
  estimators_config:
    type: object
    description: >-
      carfuse.fusion.FusionConfig fields (unknown keys are refused by the library);
      each `default` is that dataclass's (tests/test_config_schema.py keeps them equal)
    properties:
      estimators: {type: array, items: {$ref: "#/$defs/estimator"}, uniqueItems: true, minItems: 1, default: [odometry, accelerometer, compass, kf_full, kf_observable, rts]}
      nav_method: {enum: [spline, trapezoid, euler], default: spline}
      accel_method: {enum: [leapfrog, spline, trapezoid, euler, null], default: null}
      nav_substeps: {type: integer, minimum: 1, default: 8}
      linearisation: {enum: [navigation, midpoint, split], default: midpoint}
      relinearise_at: {enum: [filtered, smoothed, likelihood], default: filtered}
      relinearise_method: {enum: [fixed_point, gauss_newton], default: fixed_point}
      tach_model: {enum: [ar1_linear, continuous, sampled], default: continuous}
      accel_noise: {enum: [continuous, sampled], default: continuous}
      heading_column: {enum: [averaged, exact], default: averaged}
      linearisation_noise: {enum: [none, derived], default: none}
      relinearise_passes: {type: integer, minimum: 1, default: 1}
      relinearise_tol: {type: ["number", "null"], exclusiveMinimum: 0, default: null}
      accel_step_noise: {type: boolean, default: true}
      observability: {type: boolean, default: true}
      obs_window: {type: integer, minimum: 1, default: 50}
      obs_stride: {type: integer, minimum: 1, default: 10}
      observable_recompute_y: {type: boolean, default: true}
      gap_noise: {type: boolean, default: false}
      nees_confidence: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, default: 0.95}
  mc:
    type: object
    additionalProperties: false
    required: [n_runs, runs_per_shard, base_seed, noise_scales]
    properties:
      n_runs: {type: integer, minimum: 0}
      runs_per_shard: {type: integer, minimum: 1}
      base_seed: {type: integer, minimum: 0}
      noise_scales: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 1}
      estimators: {type: array, items: {$ref: "#/$defs/estimator"}, uniqueItems: true, default: [odometry, accelerometer, compass, kf_full, kf_observable, rts]}
      headline: {enum: [typical, log], default: log, description: "the primary run shown as the headline: the campaign's most central draw (typical, carfuse.fusion.headline) or the evaluation log's own draw (log)"}
