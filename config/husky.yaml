# carfuse profile: a recorded ROS 2 bag (MCAP) of a real Clearpath Husky (issue 8).
#
#   snakemake --configfile config/husky.yaml
#
# The bag is read in place (logs.evaluation; no import: it is already MCAP with
# standard messages) through the topic map below -- no code knows this robot. The
# Husky is SKID-STEER: it has no steering angle, so the paper's car-like odometry
# (1)-(3) cannot run on it (there is no potentiometer); the bag proves the reader,
# the time base and the heading/odometry paths (tests/test_realdata.py), not the
# steering model. /work/shared/data/husky-ros2-mcap/README.md describes the data.
#
# Snakemake merges this file into config/config.yaml key by key (nested mappings
# recursively, lists and scalars replaced): entries of the default topic_map not
# named here stay and are skipped because the bag lacks their topics.

simulate:
  scenarios: []

# Nominal Husky A200 geometry (Clearpath data sheet; not measured here): 13 in wheels,
# track 0.555 m, wheelbase 0.512 m with the reference point midway. r must equal
# 1 / topic_map.tachometer.scale below (a test checks that they agree).
vehicle:
  r: 0.1651      # wheel radius [m]
  L: 0.555       # track [m]
  a: 0.256       # reference point to front axle [m]
  b: 0.256       # rear axle to reference point [m]
  m: 50.0        # mass [kg]
  I_z: 6.0       # yaw inertia [kg m^2] (box estimate m (l^2 + w^2) / 12)

logs:
  motor_bench: {drive: null, steer: null}   # no motor telemetry in the bag
  stationary: null                          # no separate still log (the bag is still
                                            # 236.6-246.2 s: too short a part of it)
  ident: []
  ident_holdout: null
  # Path relative to the working directory (the repo root); point it at your own bag
  # or a folder of split bags.
  evaluation: ../shared/data/husky-ros2-mcap/test1.mcap

topic_map:
  # Mounting, measured on this bag: the IMU is rolled 90 deg (its y axis is up:
  # mean linear_acceleration.y = +9.79 m/s^2 at any speed); body forward = -z
  # (correlates with d(vx)/dt of the odometry), body left = -x (correlates with
  # vx * yaw rate), yaw rate = +angular_velocity.y (gain 0.98 against the
  # orientation's yaw rate).
  accel_x: {topic: /imu/data, type: sensor_msgs/msg/Imu, field: linear_acceleration.z, scale: -1.0, unit: m/s^2}
  accel_y: {topic: /imu/data, type: sensor_msgs/msg/Imu, field: linear_acceleration.x, scale: -1.0, unit: m/s^2}
  gyro_z: {topic: /imu/data, type: sensor_msgs/msg/Imu, field: angular_velocity.y, unit: rad/s}
  # The IMU's orientation plays the compass. Its yaw is the heading of the IMU x
  # axis, which points to the right of the body: body heading = yaw + pi/2. The
  # IMU's world frame is not ENU (its heading differs from the GPS track by a
  # constant), so the tests compare heading changes, not absolute headings.
  compass: {topic: /imu/data, type: sensor_msgs/msg/Imu, field: orientation, transform: yaw, offset: 1.5707963267948966, unit: rad}
  # Wheel odometry of the skid-steer controller: forward speed as a wheel rate
  # w1 = vx / r (scale = 1 / vehicle.r), and the controller's yaw rate.
  tachometer: {topic: /husky_velocity_controller/odom, type: nav_msgs/msg/Odometry, field: twist.twist.linear.x, scale: 6.056935190793458, unit: rad/s}
  odom_yaw_rate: {topic: /husky_velocity_controller/odom, type: nav_msgs/msg/Odometry, field: twist.twist.angular.z, unit: rad/s}
  # Reference position: the GPS fix in a local east/north plane at (lat0, lon0) =
  # (42.375812, -71.147395) deg, by scale and offset alone: x = (lon - lon0) * kx,
  # y = (lat - lat0) * ky with the WGS84 radii at lat0 (kx = N cos(lat0) pi/180,
  # ky = M pi/180); over the 150 m of the run the flat-earth error is a few mm,
  # far below the fix's ~0.8 m standard deviation (position_covariance).
  truth_x: {topic: /fix, type: sensor_msgs/msg/NavSatFix, field: longitude, scale: 82361.4802221925, offset: 5859804.766153018, unit: m}
  truth_y: {topic: /fix, type: sensor_msgs/msg/NavSatFix, field: latitude, scale: 111080.58636462521, offset: -4707130.044637122, unit: m}

# No motor telemetry in the bag: no motor to identify.
motor_id:
  motors: []

# The Husky is skid-steer with no steering angle: the paper's car-like odometry and
# error model do not apply, so the fusion stage is off; tests/test_realdata.py
# evaluates the heading/odometry paths of this bag through the topic map.
fusion:
  enabled: false

# The evaluation bag carries no motor voltages/currents: no figures 5-6 from it.
figures:
  skip: [fig05_steer_current, fig06_drive_current]
