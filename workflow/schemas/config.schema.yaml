$schema: "https://json-schema.org/draft/2020-12/schema"
description: >-
  carfuse configuration. Every mapping refuses unknown keys
  (additionalProperties false), so a typo is an error that names the key. Each
  stage's own section lives in sections/<stage>.schema.yaml.
type: object
additionalProperties: false
required: [seed, start_time_ns, vehicle, motors, sensors, scenarios, simulate, logs, topic_map,
           motor_id, vehicle_id, noise, fusion]
$defs:
  posnum: {type: number, exclusiveMinimum: 0}
  nonneg: {type: number, minimum: 0}
  motor:
    type: object
    additionalProperties: false
    required: [R, L, K_m, K_b, J, K_f, gear_ratio]
    properties:
      R: {$ref: "#/$defs/posnum", description: "armature resistance [ohm]"}
      L: {$ref: "#/$defs/posnum", description: "armature inductance [H]"}
      K_m: {$ref: "#/$defs/posnum", description: "torque constant [N m/A]"}
      K_b: {$ref: "#/$defs/posnum", description: "back-EMF constant [V s/rad]"}
      J: {$ref: "#/$defs/posnum", description: "bench rotor inertia [kg m^2]"}
      K_f: {$ref: "#/$defs/nonneg", description: "bench rotor viscous friction [N m s/rad]"}
      gear_ratio: {$ref: "#/$defs/posnum", description: "motor turns per wheel turn [-]"}
  input_component:
    type: object
    required: [kind]
    properties:
      kind: {enum: [constant, sawtooth, sine, square, chirp, random_steps, ramp, window]}
      value: {type: number}
      low: {type: number}
      high: {type: number}
      period_s: {$ref: "#/$defs/posnum"}
      phase_s: {type: number}
      fall_s: {$ref: "#/$defs/nonneg", description: "sawtooth: duration of the drop [s] (0: instantaneous)"}
      amplitude: {type: number}
      offset: {type: number}
      f0_hz: {$ref: "#/$defs/nonneg"}
      f1_hz: {$ref: "#/$defs/nonneg"}
      min_hold_s: {$ref: "#/$defs/posnum"}
      max_hold_s: {$ref: "#/$defs/posnum"}
      start: {type: number}
      end: {type: number}
      start_s: {type: number}
      end_s: {type: number}
      ramp_s: {$ref: "#/$defs/nonneg", description: "window: linear fade at each edge [s] (0: a step)"}
    additionalProperties: false
  log_path:
    description: a bag (.mcap), a folder of bags, or null (no such log)
    anyOf:
      - {type: string, minLength: 1}
      - {type: "null"}
  input_list:
    type: array
    items: {$ref: "#/$defs/input_component"}
  topic_entry:
    type: object
    additionalProperties: false
    required: [topic, type, field]
    properties:
      topic: {type: string, pattern: "^/"}
      type: {type: string, pattern: "^[A-Za-z0-9_]+/msg/[A-Za-z0-9_]+$"}
      field: {type: string, minLength: 1}
      transform: {enum: [yaw]}
      scale: {type: number}
      offset: {type: number}
      unit: {type: string}
      stamp: {enum: [header, log]}
      clock_offset_s: {type: number}
      frame_id: {type: string}
properties:
  seed: {type: integer, minimum: 0, description: "master seed of the run"}
  start_time_ns:
    type: integer
    minimum: 0
    maximum: 9223372036854775807
    description: "absolute time of the first sample [ns]; a ROS 2 stamp is int64 ns"
  limits:
    type: object
    additionalProperties: false
    description: >-
      sizes a config may imply, checked before any job (carfuse.config.check_sizes);
      the defaults are declarations about the machine a run is for
    properties:
      max_memory_mb:
        type: number
        exclusiveMinimum: 0
        default: 8000
        description: "[MB] memory one job may take (a laptop's 8 GB); a simulated scenario or Monte-Carlo merge estimated above it is refused"
      max_samples:
        type: number
        exclusiveMinimum: 0
        default: 1.0e+8
        description: "samples per simulated scenario (duration_s / sample_time_s)"
      max_mc_runs:
        type: integer
        minimum: 0
        default: 100000
        description: "fusion.mc.n_runs"
      max_jobs:
        type: integer
        minimum: 1
        default: 10000
        description: "Monte-Carlo shard jobs (shards x noise levels) Snakemake is asked to schedule"
  vehicle:
    type: object
    additionalProperties: false
    required: [r, L, a, b, m, I_z, J_d, c_d, Fk_d, Fs_d, Fv_d, Vs_d, alpha_d, eps_d,
               J_s, c_sa, k_c, Fk_s, Fs_s, Fv_s, Vs_s, alpha_s, eps_s]
    properties:
      r: {$ref: "#/$defs/posnum"}
      L: {$ref: "#/$defs/posnum"}
      a: {$ref: "#/$defs/posnum"}
      b: {$ref: "#/$defs/posnum"}
      m: {$ref: "#/$defs/posnum"}
      I_z: {$ref: "#/$defs/posnum"}
      J_d: {$ref: "#/$defs/nonneg"}
      c_d: {$ref: "#/$defs/nonneg"}
      Fk_d: {$ref: "#/$defs/nonneg"}
      Fs_d: {$ref: "#/$defs/nonneg"}
      Fv_d: {$ref: "#/$defs/nonneg"}
      Vs_d: {$ref: "#/$defs/posnum"}
      alpha_d: {$ref: "#/$defs/posnum"}
      eps_d: {$ref: "#/$defs/posnum"}
      J_s: {$ref: "#/$defs/posnum"}
      c_sa: {type: number}
      k_c: {$ref: "#/$defs/nonneg"}
      Fk_s: {$ref: "#/$defs/nonneg"}
      Fs_s: {$ref: "#/$defs/nonneg"}
      Fv_s: {$ref: "#/$defs/nonneg"}
      Vs_s: {$ref: "#/$defs/posnum"}
      alpha_s: {$ref: "#/$defs/posnum"}
      eps_s: {$ref: "#/$defs/posnum"}
  motors:
    type: object
    additionalProperties: false
    required: [drive, steer]
    properties:
      drive: {$ref: "#/$defs/motor"}
      steer: {$ref: "#/$defs/motor"}
  sensors:
    type: object
    additionalProperties: false
    required: [accelerometer, tachometer, compass, potentiometer, current]
    properties:
      accelerometer:
        type: object
        additionalProperties: false
        required: [white_std, bias_rw_density, bias_init]
        properties:
          white_std: {$ref: "#/$defs/nonneg"}
          bias_rw_density: {$ref: "#/$defs/nonneg"}
          bias_init:
            type: object
            additionalProperties: false
            required: [x, y]
            properties: {x: {type: number}, y: {type: number}}
      tachometer:
        type: object
        additionalProperties: false
        required: [a, k2, reference_dt_s]
        properties:
          a: {type: number, minimum: 0, exclusiveMaximum: 1}
          k2: {$ref: "#/$defs/nonneg"}
          reference_dt_s: {$ref: "#/$defs/posnum"}
      compass:
        type: object
        additionalProperties: false
        required: [beta_per_s, stationary_std]
        properties:
          beta_per_s: {$ref: "#/$defs/posnum"}
          stationary_std: {$ref: "#/$defs/nonneg"}
      potentiometer:
        type: object
        additionalProperties: false
        required: [white_std]
        properties:
          white_std: {$ref: "#/$defs/nonneg"}
      current:
        type: object
        additionalProperties: false
        required: [drive, steer]
        properties:
          drive:
            type: object
            additionalProperties: false
            required: [white_std]
            properties: {white_std: {$ref: "#/$defs/nonneg"}}
          steer:
            type: object
            additionalProperties: false
            required: [white_std]
            properties: {white_std: {$ref: "#/$defs/nonneg"}}
  scenarios:
    type: object
    minProperties: 1
    propertyNames: {pattern: "^[a-z][a-z0-9_]*$"}
    additionalProperties:
      type: object
      additionalProperties: false
      required: [kind, duration_s, sample_time_s]
      properties:
        kind: {enum: [vehicle, bench]}
        motor: {enum: [drive, steer]}
        seed_offset: {type: integer, minimum: 0}
        input_hold: {enum: [continuous, zoh]}  # zoh: voltages held between samples
        duration_s: {$ref: "#/$defs/posnum"}
        sample_time_s: {$ref: "#/$defs/posnum"}
        initial:
          type: object
          additionalProperties: false
          properties:
            x: {type: number}
            y: {type: number}
            theta: {type: number}
            delta: {type: number}
            omega1: {type: number}
            omega_delta: {type: number}
            drive_current: {type: number}
            steer_current: {type: number}
            wheel_angle: {type: number}
        inputs:
          type: object
          additionalProperties: false
          properties:
            drive_voltage: {$ref: "#/$defs/input_list"}
            steer_voltage: {$ref: "#/$defs/input_list"}
            voltage: {$ref: "#/$defs/input_list"}
  simulate:
    type: object
    additionalProperties: false
    required: [scenarios, use_identified, identified_scenarios]
    properties:
      scenarios: {type: array, items: {type: string}, uniqueItems: true}
      use_identified: {type: boolean}
      identified_scenarios: {type: array, items: {type: string}, uniqueItems: true}
  logs:
    type: object
    additionalProperties: false
    description: >-
      which bag plays which role (paths relative to the working directory): an .mcap
      file or a folder of split bags (rosbag2); null = the robot has no such log (a
      profile cannot delete a key of the default config, only set it to null)
    properties:
      motor_bench:
        type: object
        additionalProperties: false
        properties:
          drive: {$ref: "#/$defs/log_path"}
          steer: {$ref: "#/$defs/log_path"}
      stationary: {$ref: "#/$defs/log_path"}
      ident:
        type: array
        items: {type: string, minLength: 1}
      ident_holdout: {$ref: "#/$defs/log_path"}
      evaluation:
        description: >-
          the evaluation run(s) of the fusion stage: one bag (a run named after its
          stem) or a mapping run name -> bag (null drops a run); the first is primary
        anyOf:
          - {$ref: "#/$defs/log_path"}
          - type: object
            propertyNames: {pattern: "^[a-z][a-z0-9_]*$"}
            additionalProperties: {$ref: "#/$defs/log_path"}
  data_dir: {type: string, minLength: 1, description: "base folder of recorded logs to import (import.csv)"}
  import: {$ref: "sections/import.schema.yaml"}
  log_policy: {$ref: "sections/log_policy.schema.yaml"}
  motor_id: {$ref: "sections/motor_id.schema.yaml"}
  vehicle_id:
    type: object
    additionalProperties: false
    required: [enabled, settings]
    properties:
      enabled: {type: boolean}
      settings: {type: object, description: "carfuse.ident.vehicle.VehicleIdSettings fields (checked by the library)"}
  noise: {$ref: "sections/noise.schema.yaml"}
  fusion: {$ref: "sections/fusion.schema.yaml"}
  figures:
    type: object
    additionalProperties: false
    properties:
      skip:
        type: array
        items: {type: string, pattern: "^[a-z0-9_]+$"}
        description: figure ids (results/figures/<id>.png) a log cannot feed
  topic_map:
    type: object
    propertyNames: {pattern: "^[a-z][a-z0-9_]*$"}
    additionalProperties: {$ref: "#/$defs/topic_entry"}
