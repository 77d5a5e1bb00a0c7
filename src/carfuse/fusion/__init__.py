"""carfuse.fusion: navigation, error model, filters, observability and Monte-Carlo (SPEC §4–§9).

Modules
-------
``navigation``
    Single-sensor navigation: odometry (1)–(3), accelerometer mechanisation (21),
    compass; signal alignment and gaps.
``error_model``
    The 11-state error model (40)–(50): A(t) along the navigation, C; the model
    assembled from the sensors present (:class:`~carfuse.fusion.error_model.ErrorStateModel`:
    wheel scale, steering offset/gain, gyro heading, GNSS rows).
``noise_model``
    :class:`~carfuse.fusion.noise_model.NoiseModel`: the
    :class:`~carfuse.model.sensor_error.SensorError` of each role (noise-stage artifacts
    or the simulator's sensor config) and the filter's settings.
``gyro_bias``
    The gyro's bias from the run's still parts (the prior of ``dbg``).
``magnetometer``
    Hard/soft-iron ellipse fit and heading with a declared declination.
``family``
    One virtual robot through simulate → noise → fusion, scored against the floors.
``cdkf``
    Continuous–discrete Kalman filter (11)–(18) (numba), discretisation, RTS smoother.
``observability``
    Observability matrix (51)–(53), windowed Gramians, null space, decomposition (54)–(63).
``estimators``
    :func:`~carfuse.fusion.estimators.run_estimators`: every estimator on one log,
    the paper's observable-subsystem filter (54)–(65), NEES/NIS, metrics.
``montecarlo``
    Sharded Monte-Carlo (:func:`~carfuse.fusion.montecarlo.run_mc_shard`,
    :func:`~carfuse.fusion.montecarlo.aggregate_mc`).
``synthetic``
    Smooth kinematic test trajectories with exact truth.
``prefilter``, ``ukf``
    Accelerometer pre-filters (SPEC §5) and the direct nonlinear filters.

Metric keys (``fusion.`` prefix): ``<estimator>.pos_err_{x,y}_{max,rms}_m``,
``<estimator>.heading_err_{max,rms}_rad``, ``<filter>.nees_in_bounds_fraction``,
``<filter>.nis_in_bounds_fraction``, ``<filter>.nees_mean``, ``<filter>.nis_mean``,
``<filter>.nis_rejected`` (χ² gate), ``calibration.<state>[_std]``, ``derived.r_*``,
``gyro_bias.{estimate_rad_s,std_rad_s,tau_rad_s,segments_used,segments_rejected}``
(the bias prior from the still parts, when ``still_wheel_rate_rad_s`` is set),
``observability.rank_{min,max}``, ``observability.gramian_rank_{min,max}``,
``observability.null_space_angle_to_spec_rad``, ``checks.rts_rms_not_worse_than_kf_full``,
and from the Monte-Carlo ``mc.<estimator>.<metric>_{mean,median,p95}``,
``mc.<filter>.anees_in_bounds_fraction``, ``mc.checks.*``, ``mc.n_runs``.
Submodules are imported on demand (the filter kernel loads numba).
"""

__all__ = [
    "cdkf",
    "error_model",
    "errors",
    "estimators",
    "family",
    "gyro_bias",
    "magnetometer",
    "montecarlo",
    "navigation",
    "noise_model",
    "observability",
    "prefilter",
    "synthetic",
    "ukf",
]
