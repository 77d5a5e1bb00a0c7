r"""Permanent-magnet DC motor: armature and load dynamics and the transfer function (10).

The armature circuit and the mechanical load of the paper's section 3 are

.. math::

    L \dot I + R I + K_b \omega = V_{app}, \qquad J \dot\omega + K_f \omega = K_m I,

which give the current-to-voltage transfer function of equation (10)

.. math::

    \frac{I(s)}{V_{app}(s)} = \frac{J s + K_f}{L J s^2 + (R J + K_f L) s + (K_m K_b + R K_f)}.

Only four coefficients of (10) are identifiable from current and voltage (one zero,
two poles and a gain); we use the monic normalisation

.. math::

    \frac{I(s)}{V(s)} = \frac{b_1 s + b_0}{s^2 + a_1 s + a_0},\quad
    b_1 = \frac{1}{L},\ b_0 = \frac{K_f}{L J},\ a_1 = \frac{R}{L} + \frac{K_f}{J},\
    a_0 = \frac{K_m K_b + R K_f}{L J}.

On the vehicle the motor drives the wheel through a gear of ratio ``n`` (motor turns
per wheel turn): the wheel torque is ``n K_m I`` and the back-EMF is ``K_b n ω_wheel``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.linalg import expm

from carfuse.errors import ParameterError

__all__ = [
    "MotorParams",
    "tf_coefficients",
    "state_space",
    "simulate_bench_zoh",
]


@dataclass(frozen=True)
class MotorParams:
    """Physical parameters of a DC motor and its gearbox (all SI).

    Attributes
    ----------
    R : float
        Armature resistance [ohm].
    L : float
        Armature inductance [H].
    K_m : float
        Torque constant [N m / A].
    K_b : float
        Back-EMF constant [V s / rad] (equal to ``K_m`` in SI for an ideal motor).
    J : float
        Rotor (+ unloaded gearbox) inertia seen by the shaft on the bench [kg m^2].
    K_f : float
        Viscous friction of the shaft on the bench [N m s / rad].
    gear_ratio : float
        Motor revolutions per wheel (or steering-axis) revolution [-].
    """

    R: float
    L: float
    K_m: float
    K_b: float
    J: float
    K_f: float
    gear_ratio: float = 1.0

    def __post_init__(self) -> None:
        for name in ("R", "L", "K_m", "K_b", "J", "gear_ratio"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ParameterError(
                    f"MotorParams.{name} must be a positive finite number, got {value!r}"
                )
        if not np.isfinite(self.K_f) or self.K_f < 0:
            raise ParameterError(f"MotorParams.K_f must be >= 0 and finite, got {self.K_f!r}")

    @classmethod
    def from_dict(cls, d: dict) -> MotorParams:
        """Build from a config mapping with the attribute names as keys."""
        return cls(**{k: float(v) for k, v in d.items()})

    def to_dict(self) -> dict:
        """Plain-dict form (for JSON artifacts)."""
        return asdict(self)


def tf_coefficients(p: MotorParams) -> dict[str, float]:
    """Monic coefficients of the transfer function (10).

    Parameters
    ----------
    p : MotorParams

    Returns
    -------
    dict
        ``b1`` [1/H], ``b0`` [1/(H s)], ``a1`` [1/s], ``a0`` [1/s^2] such that
        ``I(s)/V(s) = (b1 s + b0) / (s^2 + a1 s + a0)``; also the unnormalised
        numerator ``num = [J, K_f]`` and denominator
        ``den = [L J, R J + K_f L, K_m K_b + R K_f]`` of (10).

    Examples
    --------
    >>> from carfuse.model.motor import MotorParams, tf_coefficients
    >>> c = tf_coefficients(MotorParams(R=1.0, L=1e-3, K_m=0.01, K_b=0.01, J=1e-5, K_f=0.0))
    >>> round(c["b1"], 6), round(c["a1"], 6), round(c["a0"], 6)   # 1/L, R/L, K_m K_b/(L J)
    (1000.0, 1000.0, 10000.0)
    """
    LJ = p.L * p.J
    num = [p.J, p.K_f]  # (10) numerator
    den = [LJ, p.R * p.J + p.K_f * p.L, p.K_m * p.K_b + p.R * p.K_f]  # (10) denominator
    return {
        "b1": num[0] / LJ,
        "b0": num[1] / LJ,
        "a1": den[1] / LJ,
        "a0": den[2] / LJ,
        "num": num,
        "den": den,
    }


def state_space(p: MotorParams) -> tuple[np.ndarray, np.ndarray]:
    """Continuous state-space form of the bench motor, state ``[I, omega]``.

    Returns
    -------
    A : ndarray, shape (2, 2)
    B : ndarray, shape (2,)
        ``d/dt [I, ω] = A [I, ω] + B V``.
    """
    A = np.array(
        [
            [-p.R / p.L, -p.K_b / p.L],  # armature: L İ = V − R I − K_b ω
            [p.K_m / p.J, -p.K_f / p.J],  # load: J ω̇ = K_m I − K_f ω
        ]
    )
    B = np.array([1.0 / p.L, 0.0])
    return A, B


def simulate_bench_zoh(
    p: MotorParams, voltage: np.ndarray, dt: float, x0: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Exact response of the bench motor to a zero-order-held voltage.

    The voltage is held constant over each sample interval (a DAC or PWM average),
    so the discretisation with the matrix exponential is exact, not an approximation.

    Parameters
    ----------
    p : MotorParams
    voltage : ndarray, shape (N,)
        Applied voltage [V]; ``voltage[k]`` is held on ``[k dt, (k+1) dt)``.
    dt : float
        Sample interval [s].
    x0 : ndarray, shape (2,), optional
        Initial ``[I, ω]`` [A, rad/s]; zeros by default.

    Returns
    -------
    current : ndarray, shape (N,)
        Current [A] at the sample instants ``k dt``.
    speed : ndarray, shape (N,)
        Shaft speed [rad/s] at the sample instants.
    """
    A, B = state_space(p)
    M = np.zeros((3, 3))
    M[:2, :2] = A * dt
    M[:2, 2] = B * dt
    E = expm(M)
    Ad, Bd = E[:2, :2], E[:2, 2]
    x = np.zeros(2) if x0 is None else np.asarray(x0, dtype=float).copy()
    v = np.asarray(voltage, dtype=float)
    out = np.empty((v.size, 2))
    for k in range(v.size):
        out[k] = x
        x = Ad @ x + Bd * v[k]
    return out[:, 0], out[:, 1]
