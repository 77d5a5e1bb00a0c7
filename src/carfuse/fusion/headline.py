r"""The headline run as a typical draw of the Monte-Carlo campaign (issue 17).

The report's single run (figures 12–14, the ``ours`` column of the reproduction table,
``fusion.paper.*``) is one draw of the sensor noise on the campaign's truth. Drawn with
the config's seed, it is as likely as any other draw to sit in a tail: with the nine
§9 numbers each outside its [p5, p95] interval with probability 0.1, about half of all
seeds put at least one number there (the default seed put the fused heading error at
the 0.03 quantile). A reader shown one run expects a representative one.

So with ``fusion.mc.headline: typical`` the headline is the campaign member that is
central in every number at once: the run :math:`i^*` minimising

.. math::

    c_i = \max_j \left| q_{ij} - \tfrac12 \right|, \qquad
    q_{ij} = \frac{\#\{l : x_{lj} < x_{ij}\} + \tfrac12\,\#\{l : x_{lj} = x_{ij}\}}{N},

the largest distance from the median, in quantile, over the metrics :math:`j` (the
mid-rank empirical CDF of :func:`carfuse.fusion.montecarlo.headline_quantiles`, so the
quantile reported afterwards is the one minimised here); ties go to the lowest run
index. Its sensors are redrawn on the truth by
:func:`carfuse.fusion.montecarlo.redraw_sensors` with that run's seed, the very log the
campaign filtered. The rule is fixed before any result is seen and depends on no seed
of ours; the run index and its centrality are reported (``fusion.<run>.headline.*``).
``headline: log`` keeps the evaluation log's own draw.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from carfuse.fusion.errors import FusionInputError

__all__ = ["HEADLINE_MODES", "midrank_quantiles", "typical_run"]

#: ``fusion.mc.headline``: ``typical`` (the campaign's most central run) or ``log``.
HEADLINE_MODES = ("typical", "log")


def midrank_quantiles(x) -> np.ndarray:
    r"""Mid-rank empirical CDF of every sample among its own column, shape like ``x``.

    Parameters
    ----------
    x : array_like, shape (N,) or (N, M)

    Returns
    -------
    ndarray
        :math:`(\#\{x_l < x_i\} + \#\{x_l = x_i\}/2)/N` per column, in (0, 1).

    Examples
    --------
    >>> midrank_quantiles([3.0, 1.0, 2.0, 2.0]).tolist()
    [0.875, 0.125, 0.5, 0.5]
    """
    from scipy.stats import rankdata

    a = np.asarray(x, float)
    return (rankdata(a, method="average", axis=0) - 0.5) / a.shape[0]


def typical_run(table: pd.DataFrame, columns: Sequence[str]) -> tuple[int, float]:
    """The campaign's most central run: ``(seed index, centrality c)``.

    Parameters
    ----------
    table : DataFrame
        Per-run rows with a ``seed`` column (the run index) and the metric columns
        (:func:`carfuse.fusion.montecarlo.aggregate_mc`'s table).
    columns : sequence of str
        The metrics that must all be typical, e.g. ``kf_observable.pos_err_x_max_m``.

    Returns
    -------
    (int, float)
        The run index minimising :math:`c_i = \\max_j |q_{ij} − 1/2|` and that c.

    Raises
    ------
    FusionInputError
        A column is missing or holds a non-finite value, or the table is empty.

    Examples
    --------
    >>> tab = pd.DataFrame({"seed": [0, 1, 2], "a": [1.0, 2.0, 3.0], "b": [3.0, 2.0, 1.0]})
    >>> typical_run(tab, ["a", "b"])
    (1, 0.0)
    """
    missing = [c for c in ["seed", *columns] if c not in table]
    if missing:
        raise FusionInputError(f"headline: the Monte-Carlo table has no column(s) {missing}")
    if len(table) == 0 or not columns:
        raise FusionInputError("headline: needs at least one run and one metric")
    x = table[list(columns)].to_numpy(float)
    bad = ~np.isfinite(x)
    if bad.any():
        cols = [c for c, b in zip(columns, bad.any(axis=0), strict=True) if b]
        raise FusionInputError(f"headline: non-finite Monte-Carlo values in {cols}")
    c = np.abs(midrank_quantiles(x) - 0.5).max(axis=1)
    seeds = table["seed"].to_numpy(int)
    order = np.lexsort((seeds, c))  # smallest c, then the lowest index
    return int(seeds[order[0]]), float(c[order[0]])
