"""The estimators' names, importable without the filters (a workflow's parse time).

:mod:`carfuse.fusion.estimators` loads numba and scipy.stats; Snakemake's parse only
needs the names (the output files per estimator, the run names it must not clash
with), so they live here and :mod:`carfuse.fusion.estimators` re-exports them.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from carfuse.fusion.errors import FusionConfigError

__all__ = [
    "ESTIMATORS",
    "FILTER_ESTIMATORS",
    "DEFAULT_ESTIMATORS",
    "check_estimators",
    "configured_estimators",
]

#: All estimator names (metric names).
ESTIMATORS = ("odometry", "accelerometer", "compass", "kf_full", "kf_observable", "rts", "ukf")
#: Estimators with a covariance of the error state (NEES).
FILTER_ESTIMATORS = ("kf_full", "kf_observable", "rts")
#: ``FusionConfig.estimators``' default (every estimator but the UKF).
DEFAULT_ESTIMATORS = ("odometry", "accelerometer", "compass", "kf_full", "kf_observable", "rts")


def check_estimators(estimators: Iterable[str]) -> tuple[str, ...]:
    """The estimators as a tuple, checked: known names, ``rts`` only with ``kf_full``.

    Raises
    ------
    FusionConfigError
        Naming ``fusion.estimators`` and what was expected.

    Examples
    --------
    >>> check_estimators(["odometry", "kf_full", "rts"])
    ('odometry', 'kf_full', 'rts')
    """
    est = tuple(estimators)
    bad = [e for e in est if e not in ESTIMATORS]
    if bad:
        raise FusionConfigError(
            f"fusion.estimators: unknown {bad}; expected a subset of {ESTIMATORS}"
        )
    if "rts" in est and "kf_full" not in est:
        raise FusionConfigError("fusion.estimators: 'rts' needs 'kf_full'")
    return est


def configured_estimators(estimators_config: Mapping | None) -> tuple[str, ...]:
    """The estimators a ``fusion.estimators_config`` mapping selects (checked), the
    default when it names none. The other settings are checked by ``FusionConfig``
    when a job builds it."""
    est = (estimators_config or {}).get("estimators")
    return check_estimators(DEFAULT_ESTIMATORS if est is None else est)
