"""Vehicle: from a driving cycle to the battery current profile and a pulse procedure
(METHOD.md §5–6).

:mod:`.drivecycles` (bundled and user cycles), :mod:`.motor` (efficiency maps,
torque envelopes), :mod:`.config` (vehicle, motor and pack configuration,
TOML and presets), :mod:`.road_load` (backward-facing road load, drivetrain,
battery power demand), :mod:`.drive` (the drive simulation coupled to the
pack ECM, limits, energy balance), :mod:`.profile` (the profile Parquet and
its metadata), :mod:`.phases` (phase statistics, histograms, scaling),
:mod:`.procedure` (constant-current pulse procedure synthesis).
"""
from .config import VehicleConfig, load_vehicle
from .drive import DriveResult, simulate_drive
from .drivecycles import DriveCycle, available_cycles, load_cycle
from .phases import PhaseThresholds, profile_statistics
from .procedure import Procedure, procedure_from_profile

__all__ = ["load_cycle", "available_cycles", "DriveCycle", "load_vehicle", "VehicleConfig", "simulate_drive",
           "DriveResult", "PhaseThresholds", "profile_statistics", "Procedure", "procedure_from_profile"]
