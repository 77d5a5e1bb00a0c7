# Deliberate regression for tests/test_regression_ci.py: a mistuned filter. The
# standard deviation of the position-difference "measurement" noise e1, e2 of the
# error-model Kalman filter goes from 1e-4 m to 1e-2 m (x100, variance x1e4), so
# the filter weighs the odometry/accelerometer position difference far less (a
# smaller gain). Only the fusion stage and what follows it rerun. Applied after
# config/ci.yaml (--configfile).
fusion:
  noise_settings:
    r_position_m: 1.0e-2
