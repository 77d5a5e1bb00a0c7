"""carfuse.model: the vehicle (1)–(9) and DC motor (10) models."""

from carfuse.model.motor import MotorParams, simulate_bench_zoh, state_space, tf_coefficients
from carfuse.model.vehicle import RHO_NAMES, RHO_UNITS, VehicleParams, regressor

__all__ = [
    "MotorParams",
    "simulate_bench_zoh",
    "state_space",
    "tf_coefficients",
    "RHO_NAMES",
    "RHO_UNITS",
    "VehicleParams",
    "regressor",
]
