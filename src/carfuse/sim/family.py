r"""A family of virtual robots: seeded random variations of a base configuration.

Shared by the identification benchmark (issue 16) and the fusion benchmark (issue 13):
robot ``index`` of family ``seed`` is a full configuration, a deep copy of the base with
the overrides below, drawn from ``np.random.SeedSequence(seed, spawn_key=(index,))``
(so robot 7 is the same whether 10 or 100 robots are drawn).

The distribution
----------------
Every factor is **log-uniform** on :data:`FACTOR_RANGE` = [0.3, 3] and independent of
the others (``f = exp(U(ln 0.3, ln 3))``, median 0.95).

Vehicle (config ``vehicle``, (1)–(9))
    Each key is multiplied by its own factor, except two physically coupled pairs:

    * static friction is never below Coulomb friction: the factor of ``Fs_d``
      (``Fs_s``) multiplies the Stribeck excess ``Fs − Fk``, so
      ``Fs = f_Fk Fk₀ + f_Fs (Fs₀ − Fk₀)``;
    * the drive-train inertia contains the motor rotor reflected through the gear
      (``J_d ≥ n² J`` , :mod:`carfuse.sim.vehicle_sim`): the factor of ``J_d`` (``J_s``)
      multiplies the remainder ``J_d₀ − n₀² J₀`` (the wheel, gear and shaft), so
      ``J_d = n² J + f_Jd (J_d₀ − n₀² J₀)`` with the drawn motor's ``n`` and ``J``.
      When the base itself has ``J_d₀ ≤ n₀² J₀`` the factor multiplies ``J_d₀``.

    Geometry (``r, L, a, b``) stays positive because every factor is.
Motors (config ``motors``, (10))
    ``R, L, J, K_f, gear_ratio`` each by their own factor; ``K_m`` and ``K_b`` share
    one factor (in SI units they are the same motor constant, and ``motor_id.known``
    may declare ``K_m_equals_K_b``). ``motor_id.known.<motor>.J`` and
    ``.gear_ratio``, where present, are set to the drawn values (they are the user's
    datasheet declarations about this robot).
Sensors (config ``sensors``)
    Noise *standard deviations* by a factor each (``white_std``, ``bias_rw_density``,
    ``bias_init.x/y``, compass ``stationary_std``, current ``white_std``; the
    tachometer's ``k2``, a variance, by the factor squared); correlation times by a
    factor each (tachometer pole ``a → a^{1/f}``, i.e. time constant × f; compass
    ``beta_per_s`` × f).
Sample rate
    One rate per robot, log-uniform on :data:`RATE_RANGE_HZ` = [10, 100] Hz, for every
    ``kind: vehicle`` scenario (``sample_time_s = 1/rate``, rounded to 1 µs so stamps
    in ns are exact). Bench scenarios keep the base's samples per electrical time
    constant (``dt × min(1, τ_e/τ_e₀)``, ``τ_e = L/R``) and stretch duration and step
    holds by ``clip(τ_m/τ_m₀, 1, 3)`` (``τ_m`` the unloaded rotor's mechanical time
    constant), as an owner designs a bench run for their motor.
Initial state
    Every vehicle scenario starts at a pose drawn uniformly, ``x, y ∈ [−2, 2]`` m,
    heading ``θ ∈ (−π, π]``; a scenario with inputs also at a forward speed
    ``v₀ ∈ U[0, 1]`` m/s (``omega1 = v₀/r``); a scenario without inputs (a still log)
    stays at rest.
Inputs
    The vehicle scenarios' voltages are rescaled so that the manoeuvre is the base's:
    drive voltages by ``(K_b n / r) / (K_b n / r)₀`` (the same no-load forward speed per
    volt), steering voltages by ``(R k_c / (n K_m)) / (R k_c / (n K_m))₀`` (the same
    static steering angle per volt, the centring spring ``k_c`` holding the angle).
    Without this a third of the robots would not move or would turn the steering
    past its stop.
Drivability (rejection)
    A draw is kept only if its motors can move it like the base: the drive breakaway
    voltage relative to the (rescaled) peak input, ``Fs_d R/(n K_m)/s_v``, and the
    steering dead band relative to the angle range, ``Fs_s/k_c``, are each at most
    :data:`DRIVABILITY_MARGIN` = 3 times the base's. Rejected draws are redrawn from
    the same generator (the count is in :func:`describe_robot`), so the family is the
    log-uniform distribution conditioned on drivability.
Seed
    The robot's own ``seed`` (its simulation noise) is drawn from the same generator.

The numbers of this module (ranges, ±2 m, 1 m/s, margin 3) are the family's
definition, written in issue 13 item 3 and issue 16 (floor 2); they are not tuned.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

__all__ = [
    "FACTOR_RANGE",
    "RATE_RANGE_HZ",
    "POSE_HALF_RANGE_M",
    "MAX_INITIAL_SPEED_MPS",
    "DRIVABILITY_MARGIN",
    "draw_robot",
    "describe_robot",
    "family",
]

FACTOR_RANGE = (0.3, 3.0)
RATE_RANGE_HZ = (10.0, 100.0)
POSE_HALF_RANGE_M = 2.0
MAX_INITIAL_SPEED_MPS = 1.0
DRIVABILITY_MARGIN = 3.0
_MAX_DRAWS = 10_000
_VOLT_KEYS = ("value", "low", "high", "amplitude", "offset", "start", "end")


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _draw_motor(rng, base: Mapping, name: str, factors: dict) -> dict:
    out = copy.deepcopy(dict(base))
    for k in ("R", "L", "J", "K_f", "gear_ratio"):
        f = _log_uniform(rng, *FACTOR_RANGE)
        factors[f"motors.{name}.{k}"] = f
        out[k] = base[k] * f
    f = _log_uniform(rng, *FACTOR_RANGE)
    factors[f"motors.{name}.K_m"] = factors[f"motors.{name}.K_b"] = f
    out["K_m"], out["K_b"] = base["K_m"] * f, base["K_b"] * f
    return out


def _coupled_inertia(base_v, base_m, motor, key, f) -> float:
    reflected0 = base_m["J"] * base_m["gear_ratio"] ** 2
    rest0 = base_v[key] - reflected0
    if rest0 <= 0.0:
        return base_v[key] * f
    return motor["J"] * motor["gear_ratio"] ** 2 + f * rest0


def _draw_vehicle(rng, base_v: Mapping, motors: Mapping, base_m: Mapping, factors: dict) -> dict:
    out = copy.deepcopy(dict(base_v))
    f = {}
    for k in sorted(base_v):
        f[k] = _log_uniform(rng, *FACTOR_RANGE)
        factors[f"vehicle.{k}"] = f[k]
        out[k] = base_v[k] * f[k]
    for side in ("d", "s"):
        fk, fs = f"Fk_{side}", f"Fs_{side}"
        excess0 = max(base_v[fs] - base_v[fk], 0.0)
        out[fs] = out[fk] + f[fs] * excess0
    motor_of = {"J_d": "drive", "J_s": "steer"}
    for key, m in motor_of.items():
        out[key] = _coupled_inertia(base_v, base_m[m], motors[m], key, f[key])
    return out


def _drive_volt_per_speed(v: Mapping, m: Mapping) -> float:
    """Volts per m/s of no-load forward speed, K_b n / r [V s/m]."""
    return m["K_b"] * m["gear_ratio"] / v["r"]


def _steer_volt_per_rad(v: Mapping, m: Mapping) -> float:
    """Volts per rad of static steering angle against the centring spring [V/rad]."""
    return m["R"] * v["k_c"] / (m["gear_ratio"] * m["K_m"])


def _input_scales(veh, mot, base_v, base_m) -> tuple[float, float]:
    s_drive = _drive_volt_per_speed(veh, mot["drive"]) / _drive_volt_per_speed(
        base_v, base_m["drive"]
    )
    if base_v["k_c"] > 0.0 and veh["k_c"] > 0.0:
        s_steer = _steer_volt_per_rad(veh, mot["steer"]) / _steer_volt_per_rad(
            base_v, base_m["steer"]
        )
    else:
        s_steer = 1.0
    return s_drive, s_steer


def _drivable(veh, mot, base_v, base_m, s_drive) -> bool:
    def breakaway(v, m):  # [V] to break the drive's static friction
        return v["Fs_d"] * m["R"] / (m["gear_ratio"] * m["K_m"])

    ratio_d = (
        breakaway(veh, mot["drive"]) / s_drive / max(breakaway(base_v, base_m["drive"]), 1e-300)
    )
    ok = ratio_d <= DRIVABILITY_MARGIN or base_v["Fs_d"] == 0.0
    if base_v["k_c"] > 0.0 and base_v["Fs_s"] > 0.0:
        ratio_s = (veh["Fs_s"] / veh["k_c"]) / (base_v["Fs_s"] / base_v["k_c"])
        ok = ok and ratio_s <= DRIVABILITY_MARGIN
    return bool(ok)


def _draw_sensors(rng, base: Mapping, factors: dict) -> dict:
    out = copy.deepcopy(dict(base))

    def fac(name: str) -> float:
        factors[f"sensors.{name}"] = f = _log_uniform(rng, *FACTOR_RANGE)
        return f

    acc = out["accelerometer"]
    acc["white_std"] *= fac("accelerometer.white_std")
    acc["bias_rw_density"] *= fac("accelerometer.bias_rw_density")
    for ax in ("x", "y"):
        acc["bias_init"][ax] *= fac(f"accelerometer.bias_init.{ax}")
    tach = out["tachometer"]
    tach["k2"] *= fac("tachometer.k2_std") ** 2
    tach["a"] = tach["a"] ** (1.0 / fac("tachometer.time_constant"))
    out["compass"]["stationary_std"] *= fac("compass.stationary_std")
    out["compass"]["beta_per_s"] *= fac("compass.beta_per_s")
    out["potentiometer"]["white_std"] *= fac("potentiometer.white_std")
    for m in sorted(out["current"]):
        out["current"][m]["white_std"] *= fac(f"current.{m}.white_std")
    return out


def _scale_inputs(components, s: float) -> list:
    out = []
    for c in components:
        c = dict(c)
        if c.get("kind") != "window":
            for k in _VOLT_KEYS:
                if k in c:
                    c[k] = float(c[k]) * s
        out.append(c)
    return out


def _bench_times(m: Mapping) -> tuple[float, float]:
    """Electrical L/R and unloaded mechanical time constant of a bench motor [s]."""
    tau_e = m["L"] / m["R"]
    damping = m["K_f"] + m["K_m"] * m["K_b"] / m["R"]
    return tau_e, m["J"] / damping


def _vehicle_scenario(sc: dict, rng, dt, s_drive, s_steer, r, desc) -> dict:
    sc["sample_time_s"] = dt
    inputs = sc.get("inputs") or {}
    if "drive_voltage" in inputs:
        inputs["drive_voltage"] = _scale_inputs(inputs["drive_voltage"], s_drive)
    if "steer_voltage" in inputs:
        inputs["steer_voltage"] = _scale_inputs(inputs["steer_voltage"], s_steer)
    init = dict(sc.get("initial") or {})
    init["x"] = float(rng.uniform(-POSE_HALF_RANGE_M, POSE_HALF_RANGE_M))
    init["y"] = float(rng.uniform(-POSE_HALF_RANGE_M, POSE_HALF_RANGE_M))
    init["theta"] = float(math.pi - rng.uniform(0.0, 2.0 * math.pi))  # (-pi, pi]
    moving = any(inputs.get(k) for k in ("drive_voltage", "steer_voltage"))
    v0 = float(rng.uniform(0.0, MAX_INITIAL_SPEED_MPS)) if moving else 0.0
    init["omega1"] = v0 / r
    sc["initial"] = init
    desc.update(init, v0_mps=v0)
    return sc


def _bench_scenario(sc: dict, motor: Mapping, base_motor: Mapping, desc: dict) -> dict:
    te, tm = _bench_times(motor)
    te0, tm0 = _bench_times(base_motor)
    stretch = float(np.clip(tm / tm0, 1.0, 3.0))
    sc["sample_time_s"] = float(sc["sample_time_s"]) * min(1.0, te / te0)
    sc["duration_s"] = float(sc["duration_s"]) * stretch
    comps = []
    for c in (sc.get("inputs") or {}).get("voltage", []):
        c = dict(c)
        for k in ("min_hold_s", "max_hold_s", "period_s"):
            if k in c:
                c[k] = float(c[k]) * stretch
        comps.append(c)
    if comps:
        sc["inputs"]["voltage"] = comps
    desc.update(sample_time_s=sc["sample_time_s"], duration_s=sc["duration_s"], stretch=stretch)
    return sc


def _draw(base: Mapping, index: int, seed: int) -> tuple[dict, dict]:
    if index < 0 or seed < 0:
        raise ValueError(f"family: index and seed must be >= 0, got index={index}, seed={seed}")
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(index),)))
    base_v, base_m = base["vehicle"], base["motors"]
    draws = 0
    while True:
        draws += 1
        if draws > _MAX_DRAWS:  # pragma: no cover - about half the draws are kept
            raise RuntimeError(f"family: no drivable robot in {_MAX_DRAWS} draws")
        factors: dict[str, float] = {}
        mot = {m: _draw_motor(rng, base_m[m], m, factors) for m in sorted(base_m)}
        veh = _draw_vehicle(rng, base_v, mot, base_m, factors)
        s_drive, s_steer = _input_scales(veh, mot, base_v, base_m)
        if _drivable(veh, mot, base_v, base_m, s_drive):
            break
    cfg = copy.deepcopy(dict(base))
    cfg["vehicle"], cfg["motors"] = veh, mot
    cfg["sensors"] = _draw_sensors(rng, base["sensors"], factors)
    rate = _log_uniform(rng, *RATE_RANGE_HZ)
    dt = round(1.0 / rate, 6)
    scen_desc: dict[str, dict] = {}
    for name in sorted(cfg.get("scenarios", {})):
        sc, d = cfg["scenarios"][name], {}
        if sc.get("kind", "vehicle") == "vehicle":
            _vehicle_scenario(sc, rng, dt, s_drive, s_steer, veh["r"], d)
        else:
            _bench_scenario(sc, mot[sc["motor"]], base_m[sc["motor"]], d)
        scen_desc[name] = d
    known = (cfg.get("motor_id") or {}).get("known") or {}
    for m, decl in known.items():
        for k in ("J", "gear_ratio"):
            if decl is not None and k in decl and m in mot:
                decl[k] = mot[m][k]
    cfg["seed"] = int(rng.integers(0, 2**31 - 1))
    desc = {
        "index": int(index),
        "family_seed": int(seed),
        "seed": cfg["seed"],
        "draws": draws,
        "factors": factors,
        "rate_hz": 1.0 / dt,
        "sample_time_s": dt,
        "input_scale": {"drive_voltage": s_drive, "steer_voltage": s_steer},
        "scenarios": scen_desc,
    }
    return cfg, desc


def draw_robot(base_config: Mapping[str, Any], index: int, seed: int) -> dict:
    """Robot ``index`` of the family ``seed``: a full configuration.

    Parameters
    ----------
    base_config : mapping
        A valid configuration (e.g. ``config/config.yaml``); not modified.
    index : int
        Robot number in the family (>= 0).
    seed : int
        Family seed (>= 0).

    Returns
    -------
    dict
        A deep copy of ``base_config`` with the drawn ``vehicle``, ``motors``,
        ``sensors``, scenario sample times, initial states and inputs, ``motor_id.known``
        declarations and ``seed`` (module docstring).

    Examples
    --------
    >>> import yaml
    >>> base = yaml.safe_load(open("config/config.yaml"))
    >>> cfg = draw_robot(base, 0, seed=1)
    >>> 0.3 * base["vehicle"]["m"] <= cfg["vehicle"]["m"] <= 3.0 * base["vehicle"]["m"]
    True
    >>> cfg == draw_robot(base, 0, seed=1)
    True
    """
    return _draw(base_config, index, seed)[0]


def describe_robot(base_config: Mapping[str, Any], index: int, seed: int) -> dict:
    """What was drawn for robot ``index`` of family ``seed``.

    Returns
    -------
    dict
        ``factors`` (config key → factor drawn; for ``Fs_*`` the factor of the excess
        over ``Fk_*``, for ``J_d``/``J_s`` that of the part beyond the reflected rotor),
        ``rate_hz``, ``sample_time_s``, ``input_scale``, per-scenario initial state /
        bench timing (``scenarios``), the robot's ``seed`` and the number of ``draws``
        (rejections + 1).

    Examples
    --------
    >>> import yaml
    >>> base = yaml.safe_load(open("config/config.yaml"))
    >>> d = describe_robot(base, 3, seed=1)
    >>> 10.0 <= d["rate_hz"] <= 100.0 + 1e-6
    True
    """
    return _draw(base_config, index, seed)[1]


def family(base_config: Mapping[str, Any], n: int, seed: int) -> Iterator[tuple[dict, dict]]:
    """Yield ``(config, description)`` of robots ``0 .. n-1`` of family ``seed``.

    Examples
    --------
    >>> import yaml
    >>> base = yaml.safe_load(open("config/config.yaml"))
    >>> [d["index"] for _, d in family(base, 3, seed=1)]
    [0, 1, 2]
    """
    for i in range(int(n)):
        yield _draw(base_config, i, seed)
