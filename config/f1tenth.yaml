# carfuse profile: the real F1TENTH car of the FrictionMaps data set (issue 8).
#
#   snakemake --configfile config/f1tenth.yaml --config data_dir=../shared/data/f1tenth-frictionmaps
#
# The data stay where they are (data_dir, read-only); nothing is copied into the repo.
# The rule import_csv turns each run's CSV files into results/import/<run>.mcap through
# the topic map below, and the stages read those bags through the same map, exactly as
# they read the simulated ones. config/README.md ("Running on your own robot") explains
# every section; /work/shared/data/f1tenth-frictionmaps/README.md describes the data.
#
# Snakemake merges this file into config/config.yaml key by key (nested mappings merge
# recursively, lists and scalars are replaced), so only what differs is here. Entries
# of the default topic_map that this file does not mention stay (e.g. truth_vx on
# /ground_truth/odom); the imported bags have no such topic, so they are skipped.

# Base folder of the recording; override on the command line (relative to the working
# directory, the repo root).
data_dir: ../shared/data/f1tenth-frictionmaps

# The virtual robot steps aside: no simulated log is recorded.
simulate:
  scenarios: []

# Vehicle geometry of an F1TENTH car (Traxxas 1/10 chassis). a, b are the f1tenth_gym
# defaults (lf = 0.15875 m, lr = 0.17145 m), m and I_z too (3.74 kg, 0.04712 kg m^2);
# r and L are nominal (not measured here). r enters only through the tachometer,
# which the import derives as w1 = vx / r with this same r (divide_by_vehicle: r), so
# odometry r*w1 gives back the VESC speed whatever r is. The dynamic parameters keep
# the defaults until vehicle_id identifies them.
vehicle:
  r: 0.05        # wheel radius [m] (nominal)
  L: 0.25        # track [m] (nominal)
  a: 0.15875     # reference point (centre of mass) to front axle [m]
  b: 0.17145     # rear axle to reference point [m]
  m: 3.74        # mass [kg]
  I_z: 0.04712   # yaw inertia [kg m^2]

# Which recorded bag plays which role. null: this robot has no such log.
logs:
  motor_bench:
    drive: results/import/ds5_motor.mcap  # VESC telemetry at 18 Hz while driving: far too
                                          # slow for L/R (only the first-order (10) fits)
    steer: null                           # a servo steers the car: no steering motor logged
  stationary: results/import/ds2_still.mcap   # the longest still segment (4.8 s, DS2's end)
  ident: [results/import/ds5.mcap]            # the only run with motor current (drive side)
  ident_holdout: null
  # Every run is an evaluation run (issue 13 item 6): results/fusion/<run>/ and metrics
  # fusion.<run>.*. DS4 first: the primary run (figures, report) has no sampling gap
  # (DS2 has a 26 s hole, DS5 a 1.8 s IMU gap).
  evaluation:
    ds4: results/import/ds4.mcap
    ds1: results/import/ds1.mcap
    ds2: results/import/ds2.mcap
    ds3: results/import/ds3.mcap
    ds5: results/import/ds5.mcap

# Drive motor only, the first-order (10) (18 Hz cannot resolve L/R), on the VESC
# telemetry resampled onto its median interval (linear interpolation, no gap bridged:
# ds5_motor stops before the 1.6 s telemetry gap at 56.7 s).
motor_id:
  motors: [drive]
  structure: first_order
  resample_dt: 0.0544    # [s] median interval of DS5/coreData.csv
  max_gap_s: 0.3         # [s] longest interval accepted (0.28 s occurs at 56.4 s)

# No vehicle identification: the torques of (9) need both motors' models and this car
# has no steering motor (a servo), so vehicle_id cannot run (it would stop the DAG).
vehicle_id:
  enabled: false

# A recorded log has no noise-free truth of the sensors to redraw noise around: no
# Monte-Carlo campaign (it is a property of the simulated scenario). The direct UKF
# loses positive definiteness on DS4 (19 s in, with the config's noise model): left
# out here, reported in config/README.md.
# Noise: the still segment characterises the accelerometer; the VESC speed reads exactly
# 0 at rest and the IMU yaw drifts at rest (refused as non-stationary), so those two
# channels use declared models (ASSUMED, not measured: a Gauss-Markov speed error like
# the simulator's, and the yaw's drift as a random walk of 7 mrad/s over the run).
noise:
  # The gyro too (issue 13 item 6): its white part from the same still segment (the
  # filters propagate the odometry's heading with it, fusion.estimators_config.gyro).
  channels: [accel_x, accel_y, tachometer, compass, gyro_z]
  fallback:
    tachometer: {model: gauss_markov, a: 0.8, k2: 0.12, sample_time_s: 0.048}
    compass: {model: random_walk, a: 1.0, k2: 2.5e-6, sample_time_s: 0.048}

fusion:
  noise_settings:
    # DECLARED, not measured: a MEMS gyro's zero-rate offset changes at each power-up
    # (the BMI160 of a VESC 6 states +-3 deg/s = 0.052 rad/s), which the still log of
    # another run cannot measure (it read -0.0071 rad/s at rest at the end of DS2).
    gyro_bias_std_rad_s: 0.05
  estimators_config:
    estimators: [odometry, accelerometer, compass, kf_full, kf_observable, rts]
    # Start from the log, not from config.yaml's paper start (origin, heading 0, at
    # rest): the runs start anywhere on the map (DS4 at (-2.26, -0.59) m, 0.36 rad;
    # DS1 at 1.9 m/s), heading from the IMU yaw (aligned at import), speed from the
    # VESC, position the reference's first sample (the known start on the map).
    initial_state: log
    start_position: reference
    # The chi2 gate with its re-admission rule (issue 13 item 2): 1 in 1e4 good samples
    # rejected (chi2_1 15.1); a component rejected 5 times in a row (0.2 s at the
    # IMU's 24-30 Hz: DECLARED, the longest outlier burst to ride out) is re-admitted
    # with the covariance inflated. Measured: 0-2 rejections per run, the floors
    # table unchanged (without the gyro heading this gate had locked out the IMU yaw).
    nis_gate: 0.9999
    nis_readmit_after: 5
    # Across the VESC log's gaps (19-29 per run, DS2 a 26 s hole) the odometry gets the
    # process noise of "any turn, any motion" (FusionConfig.gap_noise): DS2's position
    # ratio 1.19 -> 0.79 with it.
    gap_noise: true
    # The gyro bias from the run's own still parts (carfuse.fusion.gyro_bias): where the
    # wheels stand still the car does not turn, so the gyro reads its bias. DECLARED:
    # the VESC reports exactly 0 at rest, and 0.01 rad/s (0.5 mm/s at r = 0.05 m) is
    # the same still threshold as ds2_still's import below. Without it the IMU yaw,
    # which is the same gyro integrated (same bias), made the filter read the yaw's
    # own drift as the gyro's bias (prior 0.05 rad/s): heading ratio DS1 2.35 -> 0.37.
    still_wheel_rate_rad_s: 0.01
    # The IMU yaw (compass role) is the VESC's own integral of its gyro, with a scale
    # error of its own (carfuse.fusion.error_model feature compass_scale): measured
    # without the reference, yaw = k * integral(gyro) + c t by least squares gives
    # k = 1.040-1.067 on DS1-DS5. DECLARED prior std 0.1: wider than that (the VESC
    # firmware states no accuracy for its yaw); 0.05, 0.3 and 1.0 give the same heading
    # ratios to 0.005, position ratios to 0.03 (config/README.md). Without it
    # y = theta_o - theta_c read that scale as the yaw's random walk (DS2 heading ratio
    # 1.70 -> 1.53, DS5 0.44 -> 0.34; position DS2 0.85 -> 0.69, DS5 0.64 -> 0.51).
    # NOT modelled: the gyro's own scale factor (gyro_scale_std). The car has no
    # heading sensor independent of its gyro, so that scale is unobservable here; with
    # it (prior 1 %) the filter moved it to +1.6 % on DS1 (the reference's fit: +0.2 %;
    # heading ratio 0.37 -> 0.87, 2.85 with a 2 % prior).
    compass_scale_std: 0.1
  mc:
    n_runs: 0

# Where each signal lives in the imported bags. Topic names follow a ROS F1TENTH stack;
# the message types are standard ROS 2 ones (carfuse_msgs/MotorState for the VESC's
# motor voltage/current, which vesc_msgs/VescStateStamped carries on the real car).
topic_map:
  # IMU of the VESC: the import turns the axes into the body frame (see imu below).
  accel_x: {topic: /sensors/imu/raw, type: sensor_msgs/msg/Imu, field: linear_acceleration.x, unit: m/s^2}
  accel_y: {topic: /sensors/imu/raw, type: sensor_msgs/msg/Imu, field: linear_acceleration.y, unit: m/s^2}
  # The F1TENTH has no compass: the IMU's own yaw estimate (gyro-integrated, relative
  # to where it started, drifting) plays the compass role.
  compass: {topic: /sensors/imu/raw, type: sensor_msgs/msg/Imu, field: orientation, transform: yaw, unit: rad}
  gyro_z: {topic: /sensors/imu/raw, type: sensor_msgs/msg/Imu, field: angular_velocity.z, unit: rad/s}
  # The VESC's speed as the front-left wheel rate w1 = vx / r (the car has no wheel encoder).
  tachometer: {topic: /wheel/tachometer, type: sensor_msgs/msg/JointState, field: "velocity[name=front_left_wheel]", unit: rad/s}
  # CAVEAT: the steering COMMAND sent to the servo, not a measured angle (no potentiometer).
  potentiometer: {topic: /steering/command, type: sensor_msgs/msg/JointState, field: "position[name=steering]", unit: rad}
  drive_voltage: {topic: /sensors/core, type: carfuse_msgs/msg/MotorState, field: voltage, unit: V}
  drive_current: {topic: /sensors/core, type: carfuse_msgs/msg/MotorState, field: current, unit: A}
  # Reference ("ground truth"): the lidar particle filter's pose on a known map.
  truth_x: {topic: /pf/pose, type: geometry_msgs/msg/PoseStamped, field: pose.position.x, unit: m, frame_id: map}
  truth_y: {topic: /pf/pose, type: geometry_msgs/msg/PoseStamped, field: pose.position.y, unit: m, frame_id: map}
  truth_theta: {topic: /pf/pose, type: geometry_msgs/msg/PoseStamped, field: pose.orientation, transform: yaw, unit: rad, frame_id: map}

# The CSV files of each run (carfuse.logs.csv_import documents every key). All runs
# share the layout of DS1 (YAML anchor), DS5 adds the VESC core data.
import:
  csv:
    ds1:
      description: FrictionMaps DS1, 43 s hand-driven
      subdir: DS1
      # The IMU yaw starts from an arbitrary origin: align it once to the reference
      # heading over the first second (as a car would from a known start pose); the
      # offset goes into the metrics (import.<run>.aligned.compass_offset_rad).
      align_heading: &align {signal: compass, reference: truth_theta, window_s: 1.0}
      files: &f1tenth_files
        imu:
          path: imuData.csv
          time: {sec: s, nsec: ns}
          signals:
            # Mounting, measured on DS1/3/4/5 against the particle-filter pose: the
            # VESC IMU is turned 90 deg about z; body forward = -ay, body left = +ax
            # (correlation 0.8-0.9 with the pose's body-frame acceleration), z up
            # (wz follows the pose's yaw rate with gain 0.82-0.97). Data are in g.
            accel_x: {column: ay, scale: -9.80665, raw_unit: g, unit: m/s^2}
            accel_y: {column: ax, scale: 9.80665, raw_unit: g, unit: m/s^2}
            # phi_y [deg] turns clockwise: its rate follows the pose's yaw rate with
            # gain -0.87..-1.01, hence the negative scale (ENU, counter-clockwise).
            compass: {column: phi_y, scale: -0.017453292519943295, raw_unit: deg, unit: rad}
            gyro_z: {column: wz, scale: 0.017453292519943295, raw_unit: deg/s, unit: rad/s}
        odom:
          path: odomData.csv
          time: {sec: s, nsec: ns}
          signals:
            tachometer: {column: vx, divide_by_vehicle: r, raw_unit: m/s, unit: rad/s}
        command:
          path: commandData.csv
          time: {sec: s, nsec: ns}
          signals:
            potentiometer: {column: delta, unit: rad}
        pose:
          path: pfPoseData.csv
          time: {sec: s, nsec: ns}
          signals:
            truth_x: {column: x, unit: m}
            truth_y: {column: y, unit: m}
            truth_theta: {quaternion: [q.x, q.y, q.z, q.w], unit: rad}
    ds2:
      description: FrictionMaps DS2, 159 s (a 26 s gap at 116 s)
      subdir: DS2
      files: *f1tenth_files
      align_heading: *align
    ds3:
      description: FrictionMaps DS3, 127 s
      subdir: DS3
      files: *f1tenth_files
      align_heading: *align
    ds4:
      description: FrictionMaps DS4, 113 s
      subdir: DS4
      files: *f1tenth_files
      align_heading: *align
    ds5:
      description: FrictionMaps DS5, 116 s, with the VESC motor telemetry
      subdir: DS5
      align_heading: *align
      files:
        <<: *f1tenth_files
        core: &core
          path: coreData.csv
          time: {sec: s, nsec: ns}
          signals:
            # Armature voltage: duty cycle x battery voltage. The VESC reports the
            # motor current "positive when drawing": in the voltage's sign convention
            # it is cM * sign(DC) (this car runs its motor backwards, DC < 0).
            drive_voltage: {column: DC, multiply_by: VI, unit: V}
            drive_current: {column: cM, sign_of: DC, unit: A}
    ds5_motor:
      description: DS5's VESC telemetry up to its 1.6 s gap (56.7 s), for motor_id
      subdir: DS5
      files:
        core: *core
      crop_s: [0.0, 56.6]
    ds2_still:
      description: the car at rest at the end of DS2 (the longest still part of any run)
      subdir: DS2
      files: *f1tenth_files
      # The VESC reports vx = 0 exactly at rest; 0.01 rad/s = 0.5 mm/s at r = 0.05 m.
      still: {signal: tachometer, max_abs: 0.01, min_duration_s: 3.0}
      # The noise stage's AR fits need uniform sampling: every topic onto the IMU's
      # median interval in this segment (linear interpolation).
      resample: {dt: 0.0205, method: linear}

# Repairs of the recorded stamps (carfuse.logs.timebase.CleanPolicy); the defaults,
# spelled out. The counts go into results/import/metrics.json.
log_policy:
  nonfinite: drop
  duplicates: drop
  non_monotonic: sort
  stamp_jumps: drop
  max_jump_s: 86400.0
  max_drop_fraction: 0.01
  gaps: flag
  gap_factor: 5.0

# The evaluation bag carries no motor voltages/currents: no figures 5-6 from it.
figures:
  skip: [fig05_steer_current, fig06_drive_current]
