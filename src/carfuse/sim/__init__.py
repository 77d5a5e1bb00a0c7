"""carfuse.sim: the virtual robot (inputs, integration, sensor error models, scenarios)."""

from carfuse.sim.inputs import INPUT_KINDS, InputProfile, build_profile
from carfuse.sim.scenarios import SimResult, resimulate, sample_times, signal_frame, simulate
from carfuse.sim.sensors import apply_sensor_models, sim_sensor_errors, stream
from carfuse.sim.vehicle_sim import STATE_NAMES, VehicleTrajectory, simulate_vehicle

__all__ = [
    "INPUT_KINDS",
    "InputProfile",
    "build_profile",
    "SimResult",
    "simulate",
    "resimulate",
    "sample_times",
    "signal_frame",
    "apply_sensor_models",
    "sim_sensor_errors",
    "stream",
    "STATE_NAMES",
    "VehicleTrajectory",
    "simulate_vehicle",
]
