# Deliberate regression for tests/test_regression_ci.py: a mistuned filter.
# MULTIPLICATIVE FACTORS on the CI configuration's values
# (carfuse.regression.scale_config), so the perturbation follows the defaults.
# The standard deviation of the position-difference "measurement" noise e1, e2 of
# the error-model Kalman filter x 100 (variance x 1e4): the filter weighs the
# odometry/accelerometer position difference far less (a smaller gain). Only the
# fusion stage and what follows it rerun.
fusion:
  noise_settings:
    r_position_m: 100.0
