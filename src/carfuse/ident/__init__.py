"""carfuse.ident: identification of the motor transfer function (10) and the vehicle (9).

Motor identification lives in :mod:`carfuse.ident.motor` (fit, model, metrics), its
figures in :mod:`carfuse.plots.motor_id` (not imported here: it needs matplotlib).
Logs of any source come in through :mod:`carfuse.logs` (CSV files by
:func:`carfuse.logs.import_csv_log`; jittery logs split and resampled by
:func:`carfuse.logs.uniform_segments`).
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

from carfuse.ident.vehicle import (  # noqa: E402 (grouped by topic: motor, then vehicle)
    IdentifiabilityError,
    IdentifiabilityWarning,
    VehicleIdError,
    VehicleIdSettings,
    identify_vehicle,
    predict_torques,
    validate_resimulation,
    vehicle_id_metrics,
    vehicle_params_from_result,
)

__all__ += [
    "IdentifiabilityError",
    "IdentifiabilityWarning",
    "VehicleIdError",
    "VehicleIdSettings",
    "identify_vehicle",
    "predict_torques",
    "validate_resimulation",
    "vehicle_id_metrics",
    "vehicle_params_from_result",
]
