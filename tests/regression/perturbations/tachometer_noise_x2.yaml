# Deliberate regression for tests/test_regression_ci.py: twice the tachometer
# noise. The Gauss-Markov error (43) d(i) = a d(i-1) + k n(i) has standard
# deviation proportional to k, so doubling it multiplies k^2 by 4:
# 0.0242 -> 0.0968 [(rad/s)^2]. Applied after config/ci.yaml (--configfile).
sensors:
  tachometer:
    k2: 0.0968
