# Deliberate regression for tests/test_regression_ci.py: twice the tachometer noise.
# MULTIPLICATIVE FACTORS on the CI configuration's values
# (carfuse.regression.scale_config), so the perturbation follows the defaults.
# The Gauss-Markov error (43) d(i) = a d(i-1) + k n(i) has a standard deviation
# proportional to k: doubling it multiplies k^2 by 4.
sensors:
  tachometer:
    k2: 4.0
