"""carfuse.plots: the figures and tables of the reproduction, in one style.

Modules
-------
style
    The fixed estimator → colour/line style/label map, rc parameters and the
    byte-reproducible :func:`~carfuse.plots.style.save_figure`.
signals
    Figures 5–10 (motor currents, tachometer, accelerometer, compass) from a bag.
estimates
    Figures 11–16 (position, position error, heading, heading error) and the
    single-run estimator comparison, from ``fusion/estimates.parquet``.
diagnostics
    Beyond the paper: observability along the run, Monte-Carlo envelopes, NEES/NIS.
tables
    The reproduction table (every number of SPEC §9 beside ours), identified
    parameters, estimator tables, and their CSV/Markdown/LaTeX/HTML writers.
motor_id, vehicle_id
    Figures of the identification stages (Bode, residual tests, validation; torque
    fit, re-simulation, output-error fit per run, identifiability).
report_check
    Checks of the Snakemake HTML report (embedded results, images, headless browser).

The library never imports Snakemake; the workflow's rules call
:mod:`carfuse.stages.figures` and :mod:`carfuse.stages.tables`.
"""

__all__: list[str] = []
