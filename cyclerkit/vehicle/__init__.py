"""Vehicle: from a driving cycle to the battery current profile and a pulse procedure
(METHOD.md §5–6).

:mod:`.drivecycles` (bundled and user cycles), :mod:`.motor` (loss maps,
torque envelopes), :mod:`.config` (vehicle, motor, pack and auxiliary-load
configuration, TOML and presets), :mod:`.pack` (layout and sizing, thermal
defaults per cell format, interconnect, fitted-range checks),
:mod:`.road_load` (backward-facing road load, drivetrain, battery power
demand), :mod:`.battery` (the pack ECM solve with the SOC window),
:mod:`.drive` (the drive simulation made consistent with what the pack did),
:mod:`.trip` (distance driven, range, unmet demand, energy balance, limits),
:mod:`.profile` (the profile Parquet and its metadata), :mod:`.phases`
(phase statistics and named rule sets, histograms, scaling),
:mod:`.procedure` (constant-current pulse procedure synthesis).
"""
from .config import VehicleConfig, load_vehicle
from .drive import DriveResult, simulate_drive
from .drivecycles import DriveCycle, available_cycles, load_cycle
from .phases import PHASE_RULES, PhaseThresholds, phase_rule, profile_statistics
from .procedure import Procedure, procedure_from_profile
from .profile import PROFILE_COLUMNS

__all__ = ["load_cycle", "available_cycles", "DriveCycle", "load_vehicle", "VehicleConfig", "simulate_drive",
           "DriveResult", "PhaseThresholds", "PHASE_RULES", "phase_rule", "profile_statistics", "Procedure",
           "procedure_from_profile", "PROFILE_COLUMNS"]
