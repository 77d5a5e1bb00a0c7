"""Input profiles for the simulator: motor voltages as sums of simple components.

A profile is a list of components (one mapping each) that are added. Kinds:

``constant``  ``value`` [V]
``sawtooth``  ``low``, ``high`` [V], ``period_s`` [s], optional ``phase_s`` [s]: rises
              linearly from ``low`` to ``high`` and drops back (the paper's drive input);
              optional ``fall_s`` [s] (default 0: an instantaneous drop): the drop is a
              linear ramp of that duration at the end of each period, so the input is
              continuous (rise over ``period_s − fall_s``)
``sine``      ``amplitude``, ``period_s``, optional ``offset``, ``phase_s``
``square``    ``amplitude``, ``period_s``, optional ``offset``, ``phase_s``
``chirp``     ``amplitude``, ``f0_hz``, ``f1_hz``, optional ``offset``: linear sweep over
              the run
``random_steps`` ``low``, ``high`` [V], ``min_hold_s``, ``max_hold_s`` [s]: levels drawn
              uniformly, each held for a uniformly drawn time (needs a generator)
``ramp``      ``start``, ``end`` [V] linear over the run
``window``    ``start_s``, ``end_s``: multiplies everything before it in the list by the
              indicator of ``[start_s, end_s)`` (e.g. to start a run at rest); optional
              ``ramp_s`` [s] (default 0): the edges are linear fades of that duration,
              so the input is continuous (e.g. a soft start from rest)

Discontinuities (sawtooth drops, steps, square edges, windows) are returned as
breakpoints so the integrator can restart there instead of stepping across them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["InputProfile", "build_profile", "INPUT_KINDS"]

INPUT_KINDS = (
    "constant",
    "sawtooth",
    "sine",
    "square",
    "chirp",
    "random_steps",
    "ramp",
    "window",
)


@dataclass(frozen=True)
class InputProfile:
    """A scalar input ``u(t)`` with its discontinuity instants.

    Attributes
    ----------
    fn : callable
        Vectorised ``u(t)`` for ``t`` in seconds.
    breakpoints : ndarray
        Sorted instants [s] in ``(0, duration)`` where ``u`` jumps.
    """

    fn: Callable[[np.ndarray], np.ndarray]
    breakpoints: np.ndarray

    def __call__(self, t):
        return self.fn(np.asarray(t, dtype=float))


def _req(c: Mapping, key: str, where: str) -> float:
    if key not in c:
        raise ValueError(f"{where}: input component of kind '{c.get('kind')}' needs key '{key}'")
    return float(c[key])


def build_profile(
    components: Sequence[Mapping],
    duration: float,
    rng: np.random.Generator | None = None,
    where: str = "input",
) -> InputProfile:
    """Build an :class:`InputProfile` from config components.

    Parameters
    ----------
    components : sequence of mapping
        See the module docstring.
    duration : float
        Run length [s] (chirps sweep over it; breakpoints are clipped to it).
    rng : numpy.random.Generator, optional
        Needed by ``random_steps``.
    where : str
        Named in error messages (e.g. ``scenarios.paper.inputs.drive_voltage``).

    Returns
    -------
    InputProfile
        The sum of the components; its breakpoints are where it jumps.

    Examples
    --------
    A 1 V offset plus a ±0.5 V square wave of period 2 s, over 4 s:

    >>> u = build_profile([{"kind": "constant", "value": 1.0},
    ...                    {"kind": "square", "amplitude": 0.5, "period_s": 2.0}], 4.0)
    >>> u([0.0, 0.5, 1.5, 2.5]).tolist(), u.breakpoints.tolist()
    ([1.5, 1.5, 0.5, 1.5], [1.0, 2.0, 3.0])
    """
    fns: list[Callable[[np.ndarray], np.ndarray]] = []
    bps: list[float] = []
    for i, c in enumerate(components):
        w = f"{where}[{i}]"
        kind = c.get("kind")
        if kind == "window":
            f, b = _window(c, w, list(fns))
            fns = [f]
        elif kind in _COMPONENTS:
            f, b = _COMPONENTS[kind](c, w, duration, rng)
            fns.append(f)
        else:
            raise ValueError(
                f"{w}: unknown input kind {kind!r}; expected one of {list(INPUT_KINDS)}"
            )
        bps.extend(b)

    def fn(t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        out = np.zeros_like(t)
        for f in fns:
            out = out + f(t)
        return out

    b = np.unique(np.asarray([x for x in bps if 0.0 < x < duration], dtype=float))
    return InputProfile(fn=fn, breakpoints=b)


# One builder per component kind: ``(component, where, duration [s], rng) -> (fn, breakpoints)``
# with ``fn(t)`` the component's value at times ``t`` [s] and ``breakpoints`` the instants
# [s] where it jumps or kinks (the integrator restarts there).


def _constant(c, w, duration, rng):
    """``constant``: ``value``."""
    v = _req(c, "value", w)
    return (lambda t, v=v: np.full_like(t, v)), []


def _sawtooth(c, w, duration, rng):
    """``sawtooth``: ``low`` to ``high`` over ``period_s``, back within ``fall_s`` (0: a jump)."""
    lo, hi, per = _req(c, "low", w), _req(c, "high", w), _req(c, "period_s", w)
    ph = float(c.get("phase_s", 0.0))
    fall = float(c.get("fall_s", 0.0))
    if not (math.isfinite(fall) and 0.0 <= fall < per):
        raise ValueError(f"{w}: 'fall_s' must be in [0, period_s), got {fall!r}")
    k0 = np.ceil(ph / per)
    starts = [per * k - ph for k in np.arange(k0, k0 + duration / per + 2)]
    if fall == 0.0:
        fn = lambda t, lo=lo, hi=hi, per=per, ph=ph: (  # noqa: E731
            lo + (hi - lo) * np.mod(t + ph, per) / per
        )
        return fn, starts
    rise = per - fall

    def _saw(t, lo=lo, hi=hi, per=per, ph=ph, rise=rise, fall=fall):
        m = np.mod(t + ph, per)
        up = lo + (hi - lo) * np.minimum(m, rise) / rise
        return np.where(m < rise, up, hi - (hi - lo) * (m - rise) / fall)

    # the kinks (start and end of each drop) as restart instants
    return _saw, [*starts, *(s0 - fall for s0 in starts)]


def _sine(c, w, duration, rng):
    """``sine``: ``offset + amplitude sin(2π (t + phase_s) / period_s)``."""
    A, per = _req(c, "amplitude", w), _req(c, "period_s", w)
    off, ph = float(c.get("offset", 0.0)), float(c.get("phase_s", 0.0))
    return (
        lambda t, A=A, per=per, off=off, ph=ph: off + A * np.sin(2 * np.pi * (t + ph) / per)
    ), []


def _square(c, w, duration, rng):
    """``square``: ``offset ± amplitude``, half a ``period_s`` each."""
    A, per = _req(c, "amplitude", w), _req(c, "period_s", w)
    off, ph = float(c.get("offset", 0.0)), float(c.get("phase_s", 0.0))
    fn = lambda t, A=A, per=per, off=off, ph=ph: (  # noqa: E731
        off + A * np.where(np.mod(t + ph, per) < per / 2, 1.0, -1.0)
    )
    return fn, list(np.arange(-ph, duration + per, per / 2))


def _chirp(c, w, duration, rng):
    """``chirp``: a linear sweep from ``f0_hz`` to ``f1_hz`` over the run."""
    A, f0, f1 = _req(c, "amplitude", w), _req(c, "f0_hz", w), _req(c, "f1_hz", w)
    off = float(c.get("offset", 0.0))
    k = (f1 - f0) / duration
    fn = lambda t, A=A, f0=f0, k=k, off=off: (  # noqa: E731
        off + A * np.sin(2 * np.pi * (f0 * t + 0.5 * k * t**2))
    )
    return fn, []


def _ramp(c, w, duration, rng):
    """``ramp``: ``start`` to ``end`` over the run."""
    a0, a1 = _req(c, "start", w), _req(c, "end", w)
    return (lambda t, a0=a0, a1=a1: a0 + (a1 - a0) * t / duration), []


def _random_steps(c, w, duration, rng):
    """``random_steps``: levels uniform in [``low``, ``high``], held uniform in [min, max] s."""
    if rng is None:
        raise ValueError(f"{w}: kind 'random_steps' needs a random generator")
    lo, hi = _req(c, "low", w), _req(c, "high", w)
    hmin, hmax = _req(c, "min_hold_s", w), _req(c, "max_hold_s", w)
    if not 0 < hmin <= hmax:
        raise ValueError(f"{w}: need 0 < min_hold_s <= max_hold_s, got {hmin}, {hmax}")
    edges = [0.0]
    while edges[-1] < duration:
        edges.append(edges[-1] + rng.uniform(hmin, hmax))
    levels = rng.uniform(lo, hi, size=len(edges) - 1)
    edges_a = np.asarray(edges)
    fn = lambda t, e=edges_a, lv=levels: lv[  # noqa: E731
        np.clip(np.searchsorted(e, t, side="right") - 1, 0, lv.size - 1)
    ]
    return fn, list(edges_a[1:-1])


_COMPONENTS = {
    "constant": _constant,
    "sawtooth": _sawtooth,
    "sine": _sine,
    "square": _square,
    "chirp": _chirp,
    "ramp": _ramp,
    "random_steps": _random_steps,
}


def _window(c, w, prev):
    """``window``: the components before it (``prev``) on ``[start_s, end_s)`` only.

    With ``ramp_s`` > 0 a linear fade in and out keeps the input continuous.
    """
    t0, t1 = _req(c, "start_s", w), _req(c, "end_s", w)
    ramp = float(c.get("ramp_s", 0.0))
    if not (math.isfinite(ramp) and 0.0 <= ramp <= 0.5 * (t1 - t0)):
        raise ValueError(f"{w}: 'ramp_s' must be in [0, (end_s - start_s)/2], got {ramp!r}")
    if ramp == 0.0:
        fn = lambda t, prev=prev, t0=t0, t1=t1: (  # noqa: E731
            ((t >= t0) & (t < t1)) * sum((f(t) for f in prev), np.zeros_like(t))
        )
        return fn, [t0, t1]
    fn = lambda t, prev=prev, t0=t0, t1=t1, r=ramp: (  # noqa: E731
        np.clip((t - t0) / r, 0.0, 1.0)
        * np.clip((t1 - t) / r, 0.0, 1.0)
        * sum((f(t) for f in prev), np.zeros_like(t))
    )
    return fn, [t0, t0 + ramp, t1 - ramp, t1]
