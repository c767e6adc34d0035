"""Drive simulation: the road load and drivetrain (:mod:`.road_load`) coupled
to the pack of identical cells of the ECM (:mod:`cyclerkit.cell`).

The battery power demand of every interval is met by solving P = I V(I)
with the ECM state carried forward (:func:`cyclerkit.cell.driven.simulate_power`).
Every interval is one row of the profile (zero-order hold: the values hold
from ``time_s`` for ``duration_s``), so a 1370-sample UDDS gives 1369 rows
covering 1369 s (columns in :data:`cyclerkit.vehicle.profile.PROFILE_COLUMNS`).

Signs: ``battery_power_W`` and every current are **positive when CHARGING**
(cyclerkit / BDF sign): driving gives negative battery power and current,
regenerative braking positive.  Motor torque and ``motor_electrical_power_W``
are positive when motoring (drawn from the DC link).

Where the vehicle cannot follow the cycle (motor torque or speed envelope,
controller current limit, battery current / voltage / power limits) the
delivered quantities are clipped, the intervals are flagged, and
:class:`DriveResult.limits` says how many seconds and by how much.  The
simulation stays backward-facing: the achieved speed is not recomputed.

References
----------
METHOD.md section 5.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pandas as pd

from ..cell.driven import simulate_power
from ..cell.model import CellModel
from .config import PackConfig, VehicleConfig
from .drivecycles import DriveCycle
from .motor import RPM
from .road_load import battery_power_demand, drivetrain, road_load


@dataclass
class DriveResult:
    """Output of :func:`simulate_drive`.

    Attributes
    ----------
    profile
        One row per interval (columns documented in
        :data:`cyclerkit.vehicle.profile.PROFILE_COLUMNS`).
    limits
        Where the vehicle could not follow the cycle: per limit the number of
        seconds, the maximum and total shortfall.
    config
        The :class:`VehicleConfig` used.
    cycle
        The :class:`~cyclerkit.vehicle.drivecycles.DriveCycle` used.
    energy
        Energy balance in Wh (road, motor, losses, battery).
    """

    profile: pd.DataFrame
    limits: dict[str, Any]
    config: VehicleConfig
    cycle: DriveCycle
    energy: dict[str, float] = field(default_factory=dict)
    cell_capacity_Ah: float | None = None

    @property
    def followed(self) -> bool:
        """True when no limit prevented following the cycle."""
        return not self.limits.get("cannot_follow_s", 0.0)



def _cell_model(cell: Any) -> CellModel:
    if isinstance(cell, CellModel):
        return cell
    return CellModel.from_parameters(cell)


def pack_response(cell: Any, time_s: np.ndarray, duration_s: np.ndarray, power_W: np.ndarray,
                  pack: PackConfig, *, ecm_iterations: int | None = None) -> dict[str, np.ndarray]:
    """Pack current / voltage / SOC / temperature for a per-interval pack power
    (W, + = charging) held over each interval, via
    :func:`cyclerkit.cell.driven.simulate_power`.

    The intervals' start times plus the final end time are passed as the
    sample times; the power of interval k is held from t_k to t_k+1.
    *ecm_iterations* has no effect (kept for compatibility).
    """
    model = _cell_model(cell)
    t = np.append(time_s, time_s[-1] + duration_s[-1])
    p = np.append(power_W, 0.0)
    # the ECM takes CELL voltage limits; the pack's are n_series times those
    v_min = None if pack.v_min_V is None else pack.v_min_V / pack.n_series
    v_max = None if pack.v_max_V is None else pack.v_max_V / pack.n_series
    res = simulate_power(model, t, p, n_series=pack.n_series, n_parallel=pack.n_parallel,
                         soc0=pack.soc0, ambient_C=pack.ambient_C,
                         current_limit_A=pack.current_limit_A, v_min_V=v_min, v_max_V=v_max)
    return _unpack_power_result(res, p.size)


def _unpack_power_result(res: Any, n: int) -> dict[str, np.ndarray]:
    """Map the ECM result onto per-interval arrays (drop the padding sample)."""
    def get(*names: str, default: Any = None) -> np.ndarray:
        for nm in names:
            if hasattr(res, nm):
                val = getattr(res, nm)
                if val is not None:
                    return np.asarray(val)
        if default is None:
            raise AttributeError(f"simulate_power result lacks {names[0]}")
        return np.broadcast_to(np.asarray(default), (n,))

    out = {
        "pack_current_A": get("pack_current_A"),
        "cell_current_A": get("cell_current_A"),
        "pack_voltage_V": get("pack_voltage_V"),
        "cell_voltage_V": get("cell_voltage_V"),
        "soc": get("soc"),
        "temperature_C": get("temperature_C"),
        "limit_battery_current": get("current_limited").astype(bool),
        "limit_battery_voltage": get("voltage_limited").astype(bool),
        "limit_battery_power": get("power_limited").astype(bool),
        "unmet_power_W": get("unmet_power_W").astype(float),
        "delivered_power_W": get("delivered_power_W").astype(float),
    }
    return {k: np.asarray(v)[: n - 1] if k not in ("soc", "temperature_C") else _end_state(np.asarray(v), n)
            for k, v in out.items()}


def _end_state(x: np.ndarray, n: int) -> np.ndarray:
    """State at the end of each interval: sample k+1 of an N-sample state."""
    return x[1:n] if x.size >= n else x[: n - 1]


def simulate_drive(cycle: DriveCycle, vehicle: VehicleConfig, cell: Any, *,
                   soc0: float | None = None, ambient_C: float | None = None,
                   ecm_iterations: int | None = None) -> DriveResult:
    """Backward-facing simulation of *vehicle* on *cycle* with the pack built
    from *cell* (a :class:`cyclerkit.cell.model.CellModel` or a parameters.json path).

    Parameters
    ----------
    cycle
        Speed-time cycle.
    vehicle
        Vehicle configuration (:func:`load_vehicle`).
    cell
        Cell model or parameters file.
    soc0, ambient_C
        Override the pack's initial SOC (fraction) and ambient temperature.
    ecm_iterations
        No effect, kept for compatibility: the power solve is one exact pass
        (:func:`cyclerkit.cell.driven.simulate_power`).

    Returns
    -------
    DriveResult
    """
    pack = vehicle.pack
    if soc0 is not None:
        pack = replace(pack, soc0=float(soc0))
    if ambient_C is not None:
        pack = replace(pack, ambient_C=float(ambient_C))
    body = vehicle.body
    load = road_load(cycle, body)
    dt = drivetrain(load, body, vehicle.motor)
    p_dem = battery_power_demand(dt.motor_electrical_power_W, vehicle.dcdc_efficiency, body.accessory_W)
    model = _cell_model(cell)
    bat = pack_response(model, load.time_s, load.duration_s, p_dem, pack)
    delivered = bat.pop("delivered_power_W")
    empty = _apply_empty_cutoff(bat, delivered, p_dem, pack)
    n_int = load.time_s.size
    cols = {
        "time_s": load.time_s, "duration_s": load.duration_s,
        "speed_start_m_s": load.speed_start_m_s, "speed_end_m_s": load.speed_end_m_s,
        "speed_m_s": load.speed_m_s, "acceleration_m_s2": load.acceleration_m_s2, "grade": load.grade,
        "force_aero_N": load.force_aero_N, "force_rolling_N": load.force_rolling_N,
        "force_grade_N": load.force_grade_N, "force_inertia_N": load.force_inertia_N,
        "tractive_force_N": load.tractive_force_N, "friction_brake_force_N": dt.friction_brake_force_N,
        "force_shortfall_N": dt.force_shortfall_N, "wheel_torque_Nm": dt.wheel_torque_Nm,
        "wheel_speed_rad_s": dt.wheel_speed_rad_s, "motor_speed_rpm": dt.motor_speed_rad_s / RPM,
        "motor_torque_demand_Nm": dt.motor_torque_demand_Nm, "motor_torque_Nm": dt.motor_torque_Nm,
        "motor_efficiency": dt.motor_efficiency, "motor_mech_power_W": dt.motor_mech_power_W,
        "motor_electrical_power_W": dt.motor_electrical_power_W,
        "accessory_power_W": np.full(n_int, body.accessory_W),
        "battery_power_demand_W": p_dem, "battery_power_W": delivered,
        "unmet_power_W": bat["unmet_power_W"],
        "pack_current_A": bat["pack_current_A"], "cell_current_A": bat["cell_current_A"],
        "pack_voltage_V": bat["pack_voltage_V"], "cell_voltage_V": bat["cell_voltage_V"],
        "soc": bat["soc"], "temperature_C": bat["temperature_C"],
        "limit_torque": dt.limit_torque, "limit_power": dt.limit_power, "limit_speed": dt.limit_speed,
        "limit_controller": dt.limit_controller,
        "limit_battery_current": bat["limit_battery_current"],
        "limit_battery_voltage": bat["limit_battery_voltage"],
        "limit_battery_power": bat["limit_battery_power"],
        "limit_battery_empty": empty,
        "regen_limited": dt.regen_limited,
    }
    prof = pd.DataFrame(cols)
    # the summaries work on the arrays: DataFrame column access costs more than the sums
    return DriveResult(prof, limit_summary(cols), replace(vehicle, pack=pack), cycle, energy_balance(cols),
                       getattr(model, "capacity_Ah", None))


def _apply_empty_cutoff(bat: dict[str, np.ndarray], delivered: np.ndarray, demand: np.ndarray,
                        pack: PackConfig) -> np.ndarray:
    """From the first interval that would take the SOC below ``soc_min`` on,
    the pack delivers nothing (in place on *bat* / *delivered*); returns the
    per-interval "empty" flag."""
    soc_end = bat["soc"]
    below = np.flatnonzero(soc_end < pack.soc_min - 1e-12)
    empty = np.zeros(soc_end.size, bool)
    if below.size == 0:
        return empty
    k = int(below[0])
    empty[k:] = True
    soc_hold = soc_end[k - 1] if k > 0 else pack.soc0
    temp_hold = bat["temperature_C"][k - 1] if k > 0 else pack.ambient_C
    for key in ("pack_current_A", "cell_current_A"):
        bat[key] = bat[key].copy()
        bat[key][k:] = 0.0
    for key in ("pack_voltage_V", "cell_voltage_V"):
        # terminal voltage at zero current is not modelled past the cut-off:
        # hold the last simulated value
        bat[key] = bat[key].copy()
        bat[key][k:] = bat[key][k - 1] if k > 0 else bat[key][0]
    bat["soc"] = soc_end.copy()
    bat["soc"][k:] = soc_hold
    bat["temperature_C"] = bat["temperature_C"].copy()
    bat["temperature_C"][k:] = temp_hold
    delivered[k:] = 0.0
    bat["unmet_power_W"] = bat["unmet_power_W"].copy()
    bat["unmet_power_W"][k:] = demand[k:]
    return empty


def _arrays(profile: pd.DataFrame | dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    if isinstance(profile, pd.DataFrame):
        return {c: profile[c].to_numpy() for c in profile.columns}
    return {c: np.asarray(v) for c, v in profile.items()}


def limit_summary(profile: pd.DataFrame | dict[str, np.ndarray]) -> dict[str, Any]:
    """Seconds and magnitude of every limit hit (the "cannot follow" report),
    from a profile DataFrame or a dict of its column arrays."""
    profile = _arrays(profile)
    d = profile["duration_s"]
    out: dict[str, Any] = {}
    short = profile["force_shortfall_N"]
    v = profile["speed_m_s"]
    unmet = np.abs(profile["unmet_power_W"])
    for flag, mag, unit in (("limit_torque", short, "N"), ("limit_power", short, "N"), ("limit_speed", short, "N"),
                            ("limit_controller", short, "N"),
                            ("limit_battery_current", unmet, "W"), ("limit_battery_voltage", unmet, "W"),
                            ("limit_battery_power", unmet, "W"), ("limit_battery_empty", unmet, "W"),
                            ("regen_limited", None, None)):
        if flag not in profile:
            continue
        f = profile[flag].astype(bool)
        entry: dict[str, Any] = {"seconds": float(d[f].sum()), "intervals": int(f.sum())}
        if mag is not None and f.any():
            entry[f"max_shortfall_{unit}"] = float(mag[f].max())
            if unit == "N":
                entry["shortfall_energy_Wh"] = float(np.sum(mag[f] * v[f] * d[f]) / 3600.0)
            else:
                entry["unmet_energy_Wh"] = float(np.sum(mag[f] * d[f]) / 3600.0)
            entry["first_time_s"] = float(profile["time_s"][f][0])
        out[flag.removeprefix("limit_")] = entry
    flags = [c for c in ("limit_torque", "limit_power", "limit_speed", "limit_controller", "limit_battery_current",
                         "limit_battery_voltage", "limit_battery_power", "limit_battery_empty") if c in profile]
    anyflag = np.logical_or.reduce([profile[c].astype(bool) for c in flags]) if flags else np.zeros(d.size, bool)
    cannot = anyflag & ((short > 0) | (unmet > 1e-6))
    out["cannot_follow_s"] = float(d[cannot].sum())
    out["cannot_follow_intervals"] = int(cannot.sum())
    return out


def energy_balance(profile: pd.DataFrame | dict[str, np.ndarray]) -> dict[str, float]:
    """Energy flows over the profile, Wh (traction > 0; see keys)."""
    profile = _arrays(profile)
    d = profile["duration_s"]
    vav = profile["speed_m_s"]
    wh = lambda x: float(np.sum(x * d) / 3600.0)  # noqa: E731
    pw = profile["tractive_force_N"] * vav
    pm = profile["motor_mech_power_W"]
    pe = profile["motor_electrical_power_W"]
    pb = profile["battery_power_W"]
    i = profile["pack_current_A"]
    return {
        "wheel_traction_Wh": wh(np.maximum(pw, 0)),
        "wheel_braking_Wh": wh(np.minimum(pw, 0)),
        "aero_Wh": wh(profile["force_aero_N"] * vav),
        "rolling_Wh": wh(profile["force_rolling_N"] * vav),
        "friction_brake_Wh": wh(profile["friction_brake_force_N"] * vav),
        "motor_shaft_motoring_Wh": wh(np.maximum(pm, 0)),
        "motor_shaft_generating_Wh": wh(np.minimum(pm, 0)),
        "motor_electrical_Wh": wh(pe),
        "motor_loss_Wh": wh(np.abs(pe - pm)),
        "accessory_Wh": wh(profile["accessory_power_W"]),
        "battery_discharge_Wh": wh(np.maximum(-pb, 0)),
        "battery_charge_Wh": wh(np.maximum(pb, 0)),
        "battery_net_discharge_Wh": wh(-pb),
        "pack_discharge_Ah": float(np.sum(np.maximum(-i, 0) * d) / 3600.0),
        "pack_charge_Ah": float(np.sum(np.maximum(i, 0) * d) / 3600.0),
        "distance_km": float(np.sum(vav * d) / 1000.0),
    }
