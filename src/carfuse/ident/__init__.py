"""carfuse.ident: identification of the motor transfer function (10) and the vehicle (9).

Motor identification lives in :mod:`carfuse.ident.motor` (fit, model, metrics), its
figures in :mod:`carfuse.ident.motor_plots` (not imported here: it needs matplotlib)
and third-party log adapters in :mod:`carfuse.ident.adapters`.
"""

from carfuse.ident.motor import (
    IdentificationError,
    MotorFit,
    MotorModel,
    bench_excitation,
    fit_motor,
    fit_motor_from_signals,
    motor_metrics,
    motor_model_from_dict,
    physical_parameters,
)

__all__ = [
    "IdentificationError",
    "MotorFit",
    "MotorModel",
    "bench_excitation",
    "fit_motor",
    "fit_motor_from_signals",
    "motor_metrics",
    "motor_model_from_dict",
    "physical_parameters",
]
