"""The vehicle profile on disk: one row per interval of a drive simulation
(:data:`PROFILE_COLUMNS`), written as Parquet with the metadata a later step
(``cyclerkit procedure``, schedules) needs in the schema metadata under
``cyclerkit``.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from .._io import atomic_path
from ..errors import DataError

if TYPE_CHECKING:
    from .drive import DriveResult


#: Profile columns with units and signs.
PROFILE_COLUMNS: dict[str, str] = {
    "time_s": "interval start, s (values hold for duration_s)",
    "duration_s": "interval length, s",
    "speed_start_m_s": "cycle speed at the interval start, m/s",
    "speed_end_m_s": "cycle speed at the interval end, m/s",
    "speed_m_s": "average speed over the interval, m/s",
    "acceleration_m_s2": "(v_end - v_start)/dt, m/s^2",
    "grade": "road grade, rise/run",
    "force_aero_N": "aerodynamic drag, N",
    "force_rolling_N": "rolling resistance, N",
    "force_grade_N": "grade force, N",
    "force_inertia_N": "inertia force, N",
    "tractive_force_N": "required tractive force, N (> 0 propelling)",
    "friction_brake_force_N": "force taken by the friction brakes, N (>= 0)",
    "force_shortfall_N": "tractive force the drive could not deliver, N (>= 0)",
    "wheel_torque_Nm": "required wheel torque, N m",
    "wheel_speed_rad_s": "wheel speed, rad/s",
    "motor_speed_rpm": "motor speed, rpm",
    "motor_torque_demand_Nm": "motor torque before the motor limits, N m (> 0 motoring)",
    "motor_torque_Nm": "delivered motor torque, N m (> 0 motoring, < 0 generating)",
    "motor_efficiency": "motor efficiency at the operating point",
    "motor_mech_power_W": "motor shaft power, W (> 0 motoring)",
    "motor_electrical_power_W": "motor DC power, W (> 0 drawn from the DC link)",
    "accessory_power_W": "accessory load, W (drawn)",
    "battery_power_demand_W": "battery power asked of the pack, W, + = CHARGING",
    "battery_power_W": "battery power delivered by the pack, W, + = CHARGING",
    "pack_power_W": "pack terminal power (= battery_power_W), W, + = CHARGING: the power-mode profile of the pack",
    "cell_power_W": "power of one cell (pack power / cells), W, + = CHARGING: the power-mode profile of a cell",
    "unmet_power_W": "discharge power asked of the pack and not delivered, W (>= 0)",
    "regen_refused_W": "charge power the pack refused (full at soc_max, voltage / current limit), W (>= 0): "
                       "its braking went to the friction brakes",
    "pack_current_A": "pack current, A, + = CHARGING",
    "cell_current_A": "current of one cell (pack / n_parallel), A, + = CHARGING",
    "pack_voltage_V": "pack terminal voltage at the interval start with its current applied, V",
    "cell_voltage_V": "cell terminal voltage (as pack_voltage_V), V",
    "soc_start": "state of charge, fraction, at the interval start",
    "soc": "state of charge, fraction, at the interval end",
    "temperature_C": "cell temperature, degC, at the interval end",
    "speed_achieved_m_s": "estimated average speed actually driven (trace speed minus the deficit a shortfall "
                          "opens), m/s",
    "distance_m": "distance actually driven over the interval, m (0 when not driven)",
    "driven": "the interval was driven (False from the empty cut-off on)",
    "limit_torque": "motor peak torque (constant-torque region) clipped the demand",
    "limit_power": "motor power (constant-power region of the envelope) clipped the demand",
    "limit_speed": "motor above its maximum speed",
    "limit_controller": "controller current limit clipped the motor power",
    "limit_battery_current": "pack current limit clipped the current",
    "limit_battery_voltage": "pack voltage limit clipped the current",
    "limit_battery_power": "demanded power beyond what the pack can deliver",
    "limit_battery_empty": "pack SOC at soc_min: from here on nothing is delivered",
    "limit_soc_max": "charging cut at soc_max (the refused part is in regen_refused_W)",
    "regen_limited": "braking beyond the generating envelope went to the friction brakes",
}



PROFILE_META_KEY = b"cyclerkit"


def profile_metadata(result: DriveResult, *, cell_source: str = "") -> dict[str, Any]:
    """What a later step (``cyclerkit procedure``) needs to know about the
    profile: pack layout, cell capacity and voltage limits, cycle, vehicle."""
    pack = result.config.pack
    return {
        "kind": "vehicle_profile", "format": 1,
        "sign_convention": "battery power and current > 0 CHARGE",
        "hold": "zero-order hold: each row holds from time_s for duration_s",
        "n_series": pack.n_series, "n_parallel": pack.n_parallel,
        "soc_window": [pack.soc_min, pack.soc_max],
        "power_columns": {"pack": "pack_power_W", "cell": "cell_power_W", "unit": "W", "sign": "+ = CHARGING"},
        "cell_capacity_Ah": result.cell_capacity_Ah,
        "cell_thermal": result.cell.get("thermal"),
        "cycle": result.cycle.name, "cycle_source": result.cycle.source,
        "repetitions": result.cycle.repetitions, "vehicle": result.config.name,
        "vehicle_source": result.config.source, "cell_source": cell_source,
        "columns": PROFILE_COLUMNS,
    }


def write_profile_parquet(profile: pd.DataFrame, path: str | Path, metadata: dict[str, Any]) -> Path:
    """Write a profile as Parquet (atomically) with *metadata* as JSON in the
    schema metadata under ``cyclerkit``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(profile, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[PROFILE_META_KEY] = json.dumps(metadata, default=float).encode()
    table = table.replace_schema_metadata(meta)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return Path(path)


def read_profile_parquet(path: str | Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Read a profile written by :func:`write_profile_parquet` (or any Parquet
    with at least ``time_s``, ``duration_s`` and a current column).

    Raises
    ------
    DataError
        File missing/unreadable or lacking ``time_s`` / ``duration_s``.
    """
    import pyarrow.parquet as pq

    path = Path(path)
    try:
        table = pq.read_table(path)
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: cannot read profile Parquet: {exc}") from exc
    raw = (table.schema.metadata or {}).get(PROFILE_META_KEY)
    try:
        meta = json.loads(raw) if raw else {}
    except ValueError:
        meta = None
    if not isinstance(meta, dict):
        raise DataError(f"{path}: the profile's cyclerkit metadata is damaged (not a JSON object); "
                        "write it again with cyclerkit simulate")
    df = table.to_pandas()
    for col in ("time_s", "duration_s"):
        if col not in df:
            raise DataError(f"{path}: profile lacks column {col!r} (write it with cyclerkit simulate)")
    return df, meta
