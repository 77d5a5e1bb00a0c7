# carfuse default configuration: the reproduction of Aminian & Khayatian (2009).
#
# Every key is validated against workflow/schemas/config.schema.yaml before any job
# runs; a mistyped key or an out-of-range value is refused with its name.
# Units are SI unless stated. The paper gives no numeric vehicle or motor values:
# every physical default below is OURS (a plausible 1/8-scale car-like robot) and is
# marked as such; the sensor-error defaults follow the paper where it gives numbers.

# Seed of the whole reproduction; each scenario adds its own offset (below), and
# every noise stream is derived from (seed, stream name).
seed: 20090101

# Absolute time of the first sample of every simulated bag [ns since the Unix epoch].
# A fixed value keeps the bags byte-identical from run to run.
start_time_ns: 1700000000000000000

# ---------------------------------------------------------------------------
# Vehicle: geometry and the dynamic parameters of (1)-(9). All defaults are ours.
vehicle:
  r: 0.05        # wheel radius [m]
  L: 0.25        # track, left-right wheel distance of one axle [m]
  a: 0.15        # reference point (centre of mass) to front axle [m]
  b: 0.15        # rear axle to reference point [m]  (SPEC section 1: b, not a)
  m: 5.0         # mass [kg]
  I_z: 0.08      # yaw inertia about the centre of mass [kg m^2]
  J_d: 1.5e-3    # drive-train inertia reflected to the front-left wheel (incl. motor rotor x gear^2) [kg m^2]
  c_d: 1.0e-5    # quadratic rolling/air loss N7, torque = c_d w1|w1| [N m s^2/rad^2]
  Fk_d: 0.02     # drive Coulomb friction torque [N m]
  Fs_d: 0.03     # drive static (breakaway) friction torque [N m]
  Fv_d: 0.01     # drive viscous friction, per forward speed [N m s/m]
  Vs_d: 0.05     # drive Stribeck velocity [m/s]
  alpha_d: 2.0   # drive Stribeck exponent [-]
  eps_d: 0.005   # drive smooth-sign width, sgn(v) ~ tanh(v/eps) [m/s]
  J_s: 2.0e-3    # steering inertia N1 (incl. steering-motor rotor x gear^2) [kg m^2]
  c_sa: 1.0e-4   # self-aligning moment N4 = c_sa sin(d)cos(d) w1|w1| [N m s^2/rad^2]
  k_c: 0.5       # steering centring stiffness [N m/rad]
  Fk_s: 0.01     # steering Coulomb friction [N m]
  Fs_s: 0.015    # steering static friction [N m]
  Fv_s: 0.01     # steering viscous friction [N m s/rad]
  Vs_s: 0.1      # steering Stribeck velocity [rad/s]
  alpha_s: 2.0   # steering Stribeck exponent [-]
  eps_s: 0.01    # steering smooth-sign width [rad/s]

# DC motors, equation (10). All defaults are ours. J and K_f are the unloaded
# rotor's (the motor bench); on the vehicle they are part of J_d/J_s and Fv.
motors:
  drive:
    R: 1.0           # armature resistance [ohm]
    L: 1.0e-3        # armature inductance [H]  (L/R = 1 ms)
    K_m: 0.01        # torque constant [N m/A]
    K_b: 0.01        # back-EMF constant [V s/rad]
    J: 1.0e-5        # rotor inertia on the bench [kg m^2]
    K_f: 1.0e-5      # rotor viscous friction on the bench [N m s/rad]
    gear_ratio: 10.0 # motor turns per wheel turn [-]
  steer:
    R: 2.0
    L: 2.0e-3
    K_m: 0.02
    K_b: 0.02
    J: 2.0e-6
    K_f: 5.0e-6
    gear_ratio: 20.0

# Sensor error models, SPEC section 6 (sensors.py documents the equations).
sensors:
  # The tachometer uses the paper's own a = 0.8, k^2 = 0.0242; the paper's drifts are
  # then reproduced by the `paper` scenario's manoeuvre (its steering amplitude), not by
  # inflated noise. The accelerometer's paper variance 0.0166 has no unit (a random walk
  # of 0.0166 (m/s^2)^2 per sample would drift ~240 m in 20 s), and the compass
  # gives none: these two are set so that the sensor-only errors grow like the paper's
  # (SPEC section 9, rows 3, 4, 6, 7, within +-30 %), measured by the Monte-Carlo
  # campaign (fusion.mc.*, 100 seeds).
  accelerometer:          # ADXL202-like, 2 axes at the reference point
    white_std: 0.003      # white noise per sample [m/s^2]
    bias_rw_density: 5.0e-5 # random-walk bias (34)-(35), increment std = density*sqrt(dt) [m/s^2/sqrt(s)]
    bias_init:            # bias at t = 0 [m/s^2]
      x: 0.0
      y: 0.0
  tachometer:             # Gauss-Markov error (43): d(i) = a d(i-1) + k n(i)
    a: 0.8                # pole at reference_dt_s (the paper: a = 0.8, i.e. -0.2/T)
    k2: 0.0242            # k^2, driving-noise variance [(rad/s)^2] at reference_dt_s (the paper's
                          # "variance 0.0242", read as k^2 of (43) in (rad/s)^2)
    reference_dt_s: 0.048 # sample time at which a, k2 hold [s]
  compass:                # Gauss-Markov error (45)
    beta_per_s: 1.0       # 1/time constant [1/s] ((45): d(dtheta_c)/dt = -dtheta_c)
    stationary_std: 0.0065 # standard deviation of the error [rad]
  potentiometer:
    white_std: 0.0        # [rad]; the paper takes the potentiometer as error-free
  current:                # motor current sensors
    drive:
      white_std: 0.005    # [A]
    steer:
      white_std: 0.002    # [A]

# ---------------------------------------------------------------------------
# Scenarios: each becomes results/simulate/<name>.mcap (a ROS 2 bag).
# kind: vehicle (vehicle + motors + all sensors) or bench (one motor, rotor load only).
# inputs: lists of components that add up (carfuse/sim/inputs.py lists the kinds).
scenarios:
  paper:                  # the paper's section-5 run: sawtooth drive voltage
    kind: vehicle
    seed_offset: 0
    duration_s: 20.0
    sample_time_s: 0.048  # T; the OCR's "0.048 ms" read as seconds (SPEC section 6)
    inputs:
      # The sawtooth drops over fall_s = 10 T (the paper does not say how fast): a drop
      # within one sample is a specific-force jump that dead reckoning at T = 48 ms
      # integrates with a velocity error J (tau - T/2), which no sensor-error model
      # carries; over 10 samples the jump is resolved and the drifts are the sensors'.
      # The run starts from rest with the voltage faded in over the same 10 T: switched
      # on at t = 0+ the first interval's acceleration step left every run's
      # accelerometer dead reckoning with the same -5 mm/s velocity error (-0.10 m in X
      # at 20 s with noise-free sensors; 0.003 m with the fade), a start-up artefact.
      drive_voltage:
        - {kind: sawtooth, low: 1.0, high: 4.0, period_s: 5.0, fall_s: 0.48}   # [V]
        - {kind: window, start_s: 0.0, end_s: 1.0e+6, ramp_s: 0.48}
      # The odometry heading drift of (36), (43) grows as r tan(delta)/l times the
      # integrated tachometer error (independent of the speed), so the paper's 0.04 rad
      # with its k^2 = 0.0242 needs |delta| up to ~0.35 rad (rms tan(delta) 0.27): a sine
      # of 1.0 V on this steering motor (the paper shows a turning manoeuvre, no number).
      steer_voltage:
        - {kind: sine, amplitude: 1.0, period_s: 10.0}             # [V]
  stationary:             # at rest, for noise characterisation
    kind: vehicle
    seed_offset: 1
    duration_s: 1800.0
    sample_time_s: 0.048
    inputs: {}
  motor_bench_drive:      # drive motor on the bench, rich excitation, 10 kHz
    kind: bench
    motor: drive
    seed_offset: 2
    duration_s: 2.0
    sample_time_s: 1.0e-4
    inputs:
      voltage:
        - {kind: random_steps, low: -2.0, high: 2.0, min_hold_s: 0.002, max_hold_s: 0.2}
  motor_bench_steer:
    kind: bench
    motor: steer
    seed_offset: 3
    duration_s: 2.0
    sample_time_s: 1.0e-4
    inputs:
      voltage:
        - {kind: random_steps, low: -1.0, high: 1.0, min_hold_s: 0.002, max_hold_s: 0.2}
  ident:                  # varied manoeuvres for vehicle identification, 100 Hz
    kind: vehicle
    seed_offset: 4
    duration_s: 60.0
    sample_time_s: 0.01
    input_hold: zoh       # the voltages a digital controller applies: held between samples
    inputs:
      drive_voltage:
        - {kind: random_steps, low: -1.5, high: 5.0, min_hold_s: 0.5, max_hold_s: 3.0}
        - {kind: chirp, amplitude: 0.8, f0_hz: 0.05, f1_hz: 2.0}
      steer_voltage:
        - {kind: random_steps, low: -1.2, high: 1.2, min_hold_s: 0.3, max_hold_s: 2.0}
  ident_holdout:          # a second, independent manoeuvre log, held out for validation
    kind: vehicle
    seed_offset: 5
    duration_s: 30.0
    sample_time_s: 0.01
    input_hold: zoh
    inputs:
      drive_voltage:
        - {kind: random_steps, low: -1.0, high: 4.5, min_hold_s: 0.5, max_hold_s: 3.0}
      steer_voltage:
        - {kind: sine, amplitude: 0.8, period_s: 6.0}

# ---------------------------------------------------------------------------
# Stage simulate: which scenarios to record (a profile for a real robot may record
# none), and whether the paper's trajectory simulation uses the identified model.
simulate:
  scenarios: [paper, stationary, motor_bench_drive, motor_bench_steer, ident, ident_holdout]
  use_identified: false        # true: simulate `identified_scenarios` with results/vehicle_id/params.json
  identified_scenarios: [paper]

# ---------------------------------------------------------------------------
# Logs: which bag plays which role for the stages. The defaults are the simulated
# bags above (outputs of the rule simulate); a profile for a real robot points
# them at recorded ROS 2 bags (data/raw/...) or at bags imported from CSV
# (results/import/<name>.mcap). The stages' rules are the same either way.
logs:
  motor_bench:                 # voltage in, current out, sampled fast (motor_id)
    drive: results/simulate/motor_bench_drive.mcap
    steer: results/simulate/motor_bench_steer.mcap
  stationary: results/simulate/stationary.mcap   # the vehicle at rest (noise)
  ident:                       # manoeuvres for vehicle identification (vehicle_id)
    - results/simulate/ident.mcap
  ident_holdout: results/simulate/ident_holdout.mcap  # held out for validation
  evaluation: results/simulate/paper.mcap        # the run the estimators are compared on (fusion):
                                                 # one bag = one run named after its stem (`paper`),
                                                 # or a mapping run -> bag (several runs, the first
                                                 # primary; metrics fusion.<run>.<estimator>.*)

# ---------------------------------------------------------------------------
# Stage motor_id: fit (10) to each bench log in logs.motor_bench (SPEC section 3).
motor_id:
  motors: [drive, steer]       # which motors to identify (a car may have no steering motor)
  structure: second_order      # second_order = (10); first_order = its L -> 0 limit (slow logs)
  validation_fraction: 0.3     # last 30 % of the log held out for validation (MATLAB `compare`)
  n_starts: 3                  # extra output-error starts from a pole grid
  max_lag: 25                  # lags of the residual ACF / cross-correlation tests
  input_delay_samples: 0       # current sampled before the voltage acts (bench DAC convention)
  fastest_time_constant_s: null  # declared electrical L/R [s] to refuse too-slow logs early; null: check after the fit
  resample_dt: null            # [s] resample a jittery log onto this grid; null: require a uniform log
  max_gap_s: null              # [s] split at gaps longer than this when resampling
  known:                       # extra facts that make the physical parameters identifiable
    drive: {K_m_equals_K_b: true, J: 1.0e-5, gear_ratio: 10.0}   # J from the motor's datasheet [kg m^2]
    steer: {K_m_equals_K_b: true, J: 2.0e-6, gear_ratio: 20.0}

# ---------------------------------------------------------------------------
# Stage vehicle_id: rho of (9) by weighted least squares from logs.ident, the Stribeck
# shapes by separable least squares, validated on logs.ident_holdout (SPEC section 2).
vehicle_id:
  enabled: true                # false: no vehicle identification (e.g. no steering motor)
  settings:                    # carfuse.ident.vehicle.VehicleIdSettings fields (documented there);
                               # unset ones take the defaults (Savitzky-Golay differentiation, IRLS
                               # weights, (V_s, alpha) fitted, singular-value threshold for identifiability)
    output_error: true         # refine the LS estimate by output error (multiple shooting on the
                               # measured wheel rate and steering angle, carfuse.ident.output_error;
                               # exact Jacobian by forward sensitivities). Measured on this machine
                               # (2 shared cores): the stage 15 s CPU with it against 9 s without
                               # (+8 s once, compiling the kernels into the numba cache); all 13 rho
                               # inside their 95 % intervals, 12 within 3.1 % (Fs_d not identified)

# ---------------------------------------------------------------------------
# Stage noise: inverse shaping filter (32) per sensor from logs.stationary (SPEC 6).
noise:
  channels: [accel_x, accel_y, tachometer, compass]   # the fusion stage needs these four (also: accel_z, gyro_x/y/z, potentiometer, mag_x/y/z)
  options:                     # carfuse.noise.NoiseOptions
    criterion: bic             # information criterion among the models that pass (bic | aic)
    ar1_method: mle            # the inverse shaping filter's fit (mle | ols | yule_walker)
    max_ar_order: 5            # richest AR(p) tried when AR(1) is rejected
    ljung_box_lags: [5, 10, 20, 50]  # [samples]
    alpha_whiteness: 0.01      # family-wise level of the whiteness tests
    alpha_unit_root: 0.05      # ADF / KPSS level (random-walk detection)
    alpha_stationarity: 1.0e-5 # per check of the not-stationary detectors (moving, step, trend)
    on_nonstationary: raise    # raise | trim (keep the longest still segment)
    min_samples: 200
    target_a_se: null          # required standard error of a; a shorter log is refused saying how long it must be
  fallback: {}                 # per-sensor models used when there is no still log (logs.stationary: null)
                               # or a channel cannot be characterised, e.g.
                               # tachometer: {model: gauss_markov, a: 0.8, k2: 0.0242, sample_time_s: 0.048}

# ---------------------------------------------------------------------------
# Stage fusion: the estimators on logs.evaluation (SPEC sections 4-9). The filters'
# Q and R come from the noise stage's artifacts (results/noise/<sensor>.json).
fusion:
  enabled: true                # false: no fusion (e.g. a robot without the paper's sensor set)
  use_identified: false        # true: vehicle geometry/parameters from results/vehicle_id/params.json
  noise_settings:              # filter settings of the error model beyond the sensor noise
    # e1, e2 of (46)-(47): a 1e-7 m regulariser plus their derived noise, the position
    # jitter r T^4/16 of the sampled white accelerometer noise (fusion/derived_noise.py;
    # measured on 100 Monte-Carlo runs of `paper`: y1, y2 normalised innovations 0.97,
    # against 0.55 with the former typed 1e-4 m). `derived` instead takes the RMS
    # per-step difference of spline and trapezoid integration of the log itself
    # (fusion.estimators.derived_measurement_noise: 9.5e-5 m, 4.5e-5 rad on `paper`).
    r_position_m: 1.0e-7       # [m]
    r_heading_rad: 1.0e-5      # std of the heading-difference noise e3 [rad] (y3 innovations 0.97)
  estimators_config:           # carfuse.fusion.FusionConfig (documented there)
    estimators: [odometry, accelerometer, compass, kf_full, kf_observable, rts, ukf]
    nav_method: spline         # integration of the navigation equations (spline | trapezoid | euler)
    nav_substeps: 8            # internal substeps per sample of the navigation integration
    accel_method: null         # accelerometer mechanisation, null = nav_method; leapfrog: each sample's noise
                               # enters the velocity once and the filters carry its exact discrete model
                               # (carfuse.fusion.leapfrog: NIS consistent, but the NEES then exposes the
                               # integration error at the sawtooth's kinks; measured there, issue 17)
    linearisation: midpoint    # where A(t) is evaluated: navigation | midpoint (nav and causal estimate) | split
                               # (FusionConfig). split on 100 MC runs of `paper`: kf_full ANEES in band 0.18 -> 0.47,
                               # rts 0.08 -> 0.68; but on the robot family (bench_vehicle_family --robots 20 --mc 20)
                               # robots 8, 9, 12, 15 get worse (e.g. 15: position ratio 0.08 -> 0.38), so not the default
    relinearise_passes: 10     # at most (a compute bound): a robot whose odometry drifts far needs several
    relinearise_tol: 0.1       # stop once a pass moves A's linearisation point by < 0.1 sigma, RMS over the
                               # log's instants of each instant's own sigma (the MSE it leaves: +tol^2 = 1 %)
    relinearise_method: gauss_newton  # filtered passes: the iterated (Gauss-Newton) filter, still causal; or
                               # fixed_point (A at the previous pass's midpoint; contracts only ~0.6-0.9 per pass
                               # on long logs). Measured (benchmarks/bench_relinearise.py --accuracy): 0.1 h
                               # kinematic log kf_full position RMS x/y 0.039/0.045 m against 0.47/0.52 m, 4 passes
                               # against 10 (the cap, unconverged); 100 MC runs of `paper` ANEES in band kf 0.177
                               # (0.180), rts 0.072 (0.077), ANIS 0.739 (0.739), 2.0 passes per run (2.47).
                               # relinearise_at: likelihood keeps the fixed point as its filtered candidate
                               # (family robot 15: the Gauss-Newton one loses the pick to the smoothed point)
    tach_model: ar1_linear     # the tachometer error as sampled (AR(1), linear in between): the odometry's
                               # one-step error is then what the model says (measured: 0.78 of it with continuous)
    accel_noise: continuous    # the accelerometer's white noise as continuous (default) or as the integrated samples
                               # (sampled: carfuse.fusion.sampled_accel, +6 states). 100 MC runs of `paper`
                               # (benchmarks/bench_mc_consistency.py), fraction of instants in the 95 % band,
                               # ANEES kf_full / rts, ANIS: default 0.177 / 0.072 / 0.739 (fixed_point: 0.180 / 0.077 /
                               # 0.739, measured before relinearise_method gauss_newton); sampled + tach_model
                               # continuous + relinearise_at smoothed 0.875 / 0.276 / 0.904; sampled + tach_model
                               # sampled + smoothed 0.794 / 0.065 / 0.945; at ~5x the cost. Issue 17's floors (all
                               # >= 0.9) are not met by any setting (the smoother stays over-confident), so not default
    heading_column: averaged   # exact (with accel_noise sampled): the odometry's heading column's within-step
                               # variation, along the linearisation point's path (FusionConfig.heading_column)
    linearisation_noise: none  # derived (with relinearise_at smoothed): Q of dX_o, dY_o plus the odometry secant's
                               # error at the smoothed estimate, (D1) of carfuse.fusion.derived_noise. With sampled +
                               # tach_model sampled + smoothed + heading_column exact, 100 MC runs, base seed 1:
                               # ANEES kf_full 0.573, rts 0.062, ANIS 0.947 (0.938 / 0.827 / 0.952 with the former
                               # smoother, whose pseudo-inverse hid the over-confidence), at ~60x the default's cost
                               # per run (1.1-1.4 s against 0.019 s): not default
    accel_step_noise: false    # the sampling error of specific-force jumps: the paper scenario has none (its
                               # drop and start are 10-sample ramps), and on white noise alone the term's
                               # max(0, e^2 - 5r) h^2/12 is > 0 on average: measured ANEES 0.77 -> 0.83 n without it.
                               # true for a log with steps in the acceleration (instant sawtooth drops, bumps)
    observability: true        # rank (51)-(53) and windowed Gramian along the run
    obs_window: 50             # samples per Gramian window
    obs_stride: 10             # samples between windows
    observable_recompute_y: true  # the paper's (64)-(65) recomputation of dY_o, dY_a
    nees_confidence: 0.95      # two-sided chi^2 band of the NEES/NIS checks
    nis_gate: 1.0              # chi^2_1 gate quantile of every innovation; 1 = off (FusionConfig says why)
    # Where the navigations start. The paper's run starts at rest at a known pose (the
    # scenario's declared origin, SPEC section 9): a declaration, not the log's truth.
    # A recorded log uses `initial_state: log` (heading from the compass, speed from the
    # wheels, position initial_pose[:2] or the log frame's origin).
    initial_state: declared
    initial_pose: [0.0, 0.0, 0.0]   # [m, m, rad]
    initial_velocity: [0.0, 0.0]    # [m/s]
    error_states: []           # optional: wheel_scale, steering_offset, steering_gain (gyro_z is automatic)
  mc:                          # Monte-Carlo campaign: truth kept, sensor noise redrawn per seed
    n_runs: 100                # runs per noise level (0: no campaign)
    runs_per_shard: 25         # seeds per Snakemake job (a job should be seconds to minutes)
    base_seed: 1               # seed s draws from SeedSequence(base_seed, spawn_key=(s,))
    noise_scales: [1.0]        # grid of sensor-noise multipliers (the filters keep the nominal model)
    estimators: [odometry, accelerometer, compass, kf_full, kf_observable, rts]  # the UKF is left out (not batched)
    headline: typical          # the headline run (figures, fusion.paper.*) is the campaign's most central draw:
                               # the run nearest the median in all §9 numbers at once, its sensors redrawn
                               # with that run's seed (carfuse.fusion.headline; `log`: the bag's own draw)

# ---------------------------------------------------------------------------
# Topic map: signal name -> where it lives in a ROS 2 bag. The simulator writes
# bags with this map and every stage reads through it, so a robot with other
# topic names or message types is read by editing this section, not code.
# Optional per signal: scale, offset (value = raw*scale + offset), unit,
# transform (yaw: quaternion -> heading), stamp (header|log), clock_offset_s.
topic_map:
  accel_x: {topic: /imu/data_raw, type: sensor_msgs/msg/Imu, field: linear_acceleration.x, unit: m/s^2}
  accel_y: {topic: /imu/data_raw, type: sensor_msgs/msg/Imu, field: linear_acceleration.y, unit: m/s^2}
  tachometer: {topic: /wheel/tachometer, type: sensor_msgs/msg/JointState, field: "velocity[name=front_left_wheel]", unit: rad/s}
  potentiometer: {topic: /steering/potentiometer, type: sensor_msgs/msg/JointState, field: "position[name=steering]", unit: rad}
  compass: {topic: /compass/heading, type: sensor_msgs/msg/Imu, field: orientation, transform: yaw, unit: rad}
  gyro_z: {topic: /imu/data_raw, type: sensor_msgs/msg/Imu, field: angular_velocity.z, unit: rad/s}  # optional: written when sensors.gyro is set
  drive_voltage: {topic: /motor/drive, type: carfuse_msgs/msg/MotorState, field: voltage, unit: V}
  drive_current: {topic: /motor/drive, type: carfuse_msgs/msg/MotorState, field: current, unit: A}
  steer_voltage: {topic: /motor/steer, type: carfuse_msgs/msg/MotorState, field: voltage, unit: V}
  steer_current: {topic: /motor/steer, type: carfuse_msgs/msg/MotorState, field: current, unit: A}
  truth_x: {topic: /ground_truth/odom, type: nav_msgs/msg/Odometry, field: pose.pose.position.x, unit: m}
  truth_y: {topic: /ground_truth/odom, type: nav_msgs/msg/Odometry, field: pose.pose.position.y, unit: m}
  truth_theta: {topic: /ground_truth/odom, type: nav_msgs/msg/Odometry, field: pose.pose.orientation, transform: yaw, unit: rad}
  truth_vx: {topic: /ground_truth/odom, type: nav_msgs/msg/Odometry, field: twist.twist.linear.x, unit: m/s}
  truth_vy: {topic: /ground_truth/odom, type: nav_msgs/msg/Odometry, field: twist.twist.linear.y, unit: m/s}
  truth_yaw_rate: {topic: /ground_truth/odom, type: nav_msgs/msg/Odometry, field: twist.twist.angular.z, unit: rad/s}
  truth_wheel_angle: {topic: /ground_truth/joint_states, type: sensor_msgs/msg/JointState, field: "position[name=front_left_wheel]", unit: rad}
  truth_delta: {topic: /ground_truth/joint_states, type: sensor_msgs/msg/JointState, field: "position[name=steering]", unit: rad}
  truth_omega1: {topic: /ground_truth/joint_states, type: sensor_msgs/msg/JointState, field: "velocity[name=front_left_wheel]", unit: rad/s}
  truth_omega_delta: {topic: /ground_truth/joint_states, type: sensor_msgs/msg/JointState, field: "velocity[name=steering]", unit: rad/s}
  truth_tau_d: {topic: /ground_truth/joint_states, type: sensor_msgs/msg/JointState, field: "effort[name=front_left_wheel]", unit: N m}
  truth_tau_s: {topic: /ground_truth/joint_states, type: sensor_msgs/msg/JointState, field: "effort[name=steering]", unit: N m}
  truth_accel_x: {topic: /ground_truth/accel, type: sensor_msgs/msg/Imu, field: linear_acceleration.x, unit: m/s^2}
  truth_accel_y: {topic: /ground_truth/accel, type: sensor_msgs/msg/Imu, field: linear_acceleration.y, unit: m/s^2}
  truth_motor_speed: {topic: /ground_truth/motor, type: carfuse_msgs/msg/MotorState, field: velocity, unit: rad/s}
  truth_motor_current: {topic: /ground_truth/motor, type: carfuse_msgs/msg/MotorState, field: current, unit: A}
