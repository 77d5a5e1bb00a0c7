# Deliberate regression for tests/test_regression_ci.py: the paper's run is 10 s
# instead of 20 s. Applied after config/ci.yaml (--configfile); moves at least
# simulate.paper.duration_s and simulate.paper.n_samples.
scenarios:
  paper:
    duration_s: 10.0
