"""Tests of carfuse.plots.noise: figures build, draw into given axes, render
reproducibly, and write nothing themselves."""

from __future__ import annotations

import io
import math
import os

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")

from matplotlib.figure import Figure  # noqa: E402

from carfuse.noise import characterise_channel, whiten  # noqa: E402
from carfuse.noise import models as M  # noqa: E402
from carfuse.plots import noise as P  # noqa: E402

T = 0.048


@pytest.fixture(scope="module")
def channel():
    n = 8000
    t = np.arange(n) * T
    model = M.NoiseModel("gauss_markov", T, a=math.exp(-T), k2=1e-4 * (1 - math.exp(-2 * T)))
    y = M.simulate(model, n, np.random.default_rng(0))
    r = characterise_channel(t, y, "compass")
    return r, whiten(y, r)


def test_each_plot_returns_a_figure_and_uses_given_axes(channel, tmp_path):
    r, n = channel
    before = set(os.listdir(tmp_path))
    for fn, args in (
        (P.plot_innovation_acf, (n,)),
        (P.plot_innovation_histogram, (n,)),
        (P.plot_allan, (r["allan"],)),
    ):
        fig = fn(*args)
        assert isinstance(fig, Figure) and len(fig.axes) == 1
        assert fig.axes[0].has_data()
        host = Figure()
        ax = host.add_subplot(1, 1, 1)
        assert fn(*args, ax=ax) is host and ax.has_data()
    fig = P.channel_figure(n, r)
    assert len(fig.axes) == 3
    assert set(os.listdir(tmp_path)) == before  # nothing written by the plots
    # The ACF panel draws the band at 1.96/sqrt(M).
    ax = P.plot_innovation_acf(n).axes[0]
    assert any(
        f"±{1.959964 / math.sqrt(n.size):.2g}" in t.get_text() for t in ax.get_legend().get_texts()
    )


def test_svg_is_byte_reproducible(channel):
    # svg.hashsalt fixed by the module, no date metadata: two renders, same bytes.
    r, n = channel
    assert matplotlib.rcParams["svg.hashsalt"] is not None
    out = []
    for _ in range(2):
        buf = io.BytesIO()
        P.channel_figure(n, r).savefig(buf, format="svg", metadata={"Date": None})
        out.append(buf.getvalue())
    assert out[0] == out[1]
    buf = io.BytesIO()
    P.plot_allan(r["allan"], unit="rad").savefig(buf, format="png")
    assert buf.getvalue()[:8] == b"\x89PNG\r\n\x1a\n"
