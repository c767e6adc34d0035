"""Drive simulation: the road load and drivetrain (:mod:`.road_load`) coupled
to the pack of identical cells of the ECM (:mod:`.battery`), and what the
trip delivered (:mod:`.trip`).

The battery power demand of every interval is met by solving P = I V(I)
with the ECM state carried forward (:func:`cyclerkit.cell.simulate_power`).
Every interval is one row of the profile (zero-order hold: the values hold
from ``time_s`` for ``duration_s``), so a 1370-sample UDDS gives 1369 rows
covering 1369 s (columns in :data:`cyclerkit.vehicle.profile.PROFILE_COLUMNS`).

Signs: ``battery_power_W`` and every current are **positive when CHARGING**
(cyclerkit / BDF sign): driving gives negative battery power and current,
regenerative braking positive.  Motor torque and ``motor_electrical_power_W``
are positive when motoring (drawn from the DC link).

The drivetrain is then made consistent with what the pack did, so that the
energy balance closes exactly on every interval driven:

* regeneration the pack refused (full at ``soc_max``, or at its voltage or
  current limit) is taken off the motor: its generating torque is cut to
  what the pack accepted and the rest of the braking goes to the friction
  brakes (``regen_refused_W``, ``friction_brake_force_N``);
* traction the pack could not deliver (voltage, current or power limit)
  cuts the motor torque to the power delivered (the auxiliaries are served
  first) and appears as a tractive-force shortfall;
* after the pack went empty nothing is driven (``driven`` False).

Where the vehicle cannot follow the cycle (motor torque or speed envelope,
controller current limit, battery limits) the delivered quantities are
clipped, the intervals are flagged, :class:`DriveResult.limits` says how
many seconds and by how much, and the distance actually driven is
estimated (:func:`cyclerkit.vehicle.trip.achieved_speed`).

References
----------
METHOD.md section 5.
"""
from __future__ import annotations

import logging
import numbers
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pandas as pd

from ..cell.model import CellModel
from .battery import solve_pack
from ..errors import ConfigError
from .config import PackConfig, VehicleConfig
from .drivecycles import DriveCycle
from .motor import RPM
from .pack import fitted_ranges, prepare_cell, range_warnings
from .road_load import (battery_power_demand, drivetrain, motor_torque_for_power, regen_torque_for_power,
                        road_load, wheel_force)
from .trip import achieved_speed, energy_balance, limit_summary, trip_summary

log = logging.getLogger("cyclerkit")

__all__ = ["DriveResult", "simulate_drive", "pack_response", "limit_summary", "energy_balance"]


@dataclass
class DriveResult:
    """Output of :func:`simulate_drive`.

    Attributes
    ----------
    columns
        The profile as arrays, one per column (one row per interval,
        documented in :data:`cyclerkit.vehicle.profile.PROFILE_COLUMNS`).
    profile
        The same as a DataFrame, built on first access (a sweep that only
        reads ``trip`` / ``energy`` never pays for it).
    limits
        Where the vehicle could not follow the cycle: per limit the number of
        seconds, the maximum and total shortfall; refused regeneration.
    config
        The :class:`VehicleConfig` used (with the overrides applied).
    cycle
        The :class:`~cyclerkit.vehicle.drivecycles.DriveCycle` used.
    energy
        Energy balance over the intervals driven, Wh
        (:func:`cyclerkit.vehicle.trip.energy_balance`).
    cell_capacity_Ah
        Capacity of the simulated cell, Ah.
    trip
        Distance driven, energy per km over it, range and its end, unmet
        demand (:func:`cyclerkit.vehicle.trip.trip_summary`).
    cell
        What the pack used of the cell: thermal parameters and their source,
        fitted ranges.
    warnings
        Data warnings (also logged): the drive left the fitted SOC or
        temperature range.
    """

    columns: dict[str, np.ndarray]
    limits: dict[str, Any]
    config: VehicleConfig
    cycle: DriveCycle
    energy: dict[str, float] = field(default_factory=dict)
    cell_capacity_Ah: float | None = None
    trip: dict[str, Any] = field(default_factory=dict)
    cell: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    _profile: pd.DataFrame | None = field(default=None, repr=False)

    @property
    def profile(self) -> pd.DataFrame:
        if self._profile is None:
            self._profile = pd.DataFrame(self.columns)
        return self._profile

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
    (W, + = charging) held over each interval: the arrays of
    :func:`cyclerkit.vehicle.battery.solve_pack` (SOC window enforced).
    *ecm_iterations* has no effect (kept for compatibility)."""
    sol = solve_pack(_cell_model(cell), time_s, duration_s, power_W, pack)
    return {k: v for k, v in vars(sol).items() if isinstance(v, np.ndarray)}


def simulate_drive(cycle: DriveCycle, vehicle: VehicleConfig, cell: Any, *,
                   soc0: float | None = None, ambient_C: float | None = None,
                   ecm_iterations: int | None = None) -> DriveResult:
    """Backward-facing simulation of *vehicle* on *cycle* with the pack built
    from *cell* (a :class:`cyclerkit.cell.model.CellModel`, a parameters.json
    path or its dict).

    Parameters
    ----------
    cycle
        Speed-time cycle.
    vehicle
        Vehicle configuration (:func:`load_vehicle`).
    cell
        Cell model or parameters file.  With a file the SOC range checked
        against is the measured one, with a model its table grid.
    soc0, ambient_C
        Override the pack's initial SOC (fraction; above the vehicle's
        ``soc_max`` it raises ``soc_max`` to it, with a warning) and ambient
        temperature (degC; also selects a temperature-dependent auxiliary load).
    ecm_iterations
        No effect, kept for compatibility: the power solve is one exact pass.

    Returns
    -------
    DriveResult
    """
    if not isinstance(cycle, DriveCycle):
        raise ConfigError(f"cycle: expected a DriveCycle (cyclerkit.load_cycle), got {type(cycle).__name__}")
    if not isinstance(vehicle, VehicleConfig):
        raise ConfigError(f"vehicle: expected a VehicleConfig (cyclerkit.load_vehicle), got {type(vehicle).__name__}")
    pack = vehicle.pack
    for nm, val in (("soc0", soc0), ("ambient_C", ambient_C)):
        if val is not None and (isinstance(val, bool) or not isinstance(val, numbers.Real)):
            raise ConfigError(f"{nm}: expected a number, got {val!r}")
    if soc0 is not None:
        # PackConfig checks the value itself: a fraction 0-1 inside the window (ConfigError)
        if soc0 > pack.soc_max:
            # a start above the window: its top follows the start (the pack is charged that far)
            log.warning(f"warning: soc0 {soc0:g} is above the vehicle's soc_max {pack.soc_max:g}: soc_max raised "
                        f"to {soc0:g}")
            pack = replace(pack, soc_max=float(soc0), soc0=float(soc0))
        else:
            pack = replace(pack, soc0=float(soc0))
    if ambient_C is not None:
        pack = replace(pack, ambient_C=float(ambient_C))
    aux_W = vehicle.accessory_W_at(pack.ambient_C)
    body = replace(vehicle.body, accessory_W=aux_W) if aux_W != vehicle.body.accessory_W else vehicle.body
    config = replace(vehicle, pack=pack, body=body)
    motor = vehicle.motor
    load = road_load(cycle, body)
    dt = drivetrain(load, body, motor)
    p_dem = battery_power_demand(dt.motor_electrical_power_W, vehicle.dcdc_efficiency, aux_W)
    ranges = fitted_ranges(cell)
    model, cell_info = prepare_cell(_cell_model(cell), pack)
    sol = solve_pack(model, load.time_s, load.duration_s, p_dem, pack)
    cols = _reconcile(load, dt, sol, config)
    # the summaries work on the arrays: DataFrame column access costs more than the sums
    limits = limit_summary(cols)
    energy = energy_balance(cols)
    trip = trip_summary(cols, energy, soc0=pack.soc0, soc_min=pack.soc_min)
    warnings = range_warnings(ranges, sol.soc, sol.temperature_C, load.duration_s)
    for w in warnings:
        log.warning(f"warning: {w}")
    cell_info["fitted_range"] = {k: list(v) for k, v in ranges.items()}
    return DriveResult(cols, limits, config, cycle, energy, getattr(model, "capacity_Ah", None), trip,
                       cell_info, warnings)


def _reconcile(load: Any, dt: Any, sol: Any, config: VehicleConfig) -> dict[str, np.ndarray]:
    """Profile columns with the drivetrain cut back to what the pack did
    (module docstring)."""
    body, motor, eta_dc = config.body, config.motor, config.dcdc_efficiency
    n = load.time_s.size
    ft = load.tractive_force_N
    w_m = dt.motor_speed_rad_s
    driven = ~sol.empty
    scale = 1e-9 * np.maximum(np.abs(sol.demand_W), 1.0)
    refused = (sol.refused_charge_W > scale) & driven
    short = (sol.unmet_discharge_W > scale) & driven
    all_driven = bool(driven.all())
    if not (refused.any() or short.any()) and all_driven:
        # the pack took and gave what was asked: the drivetrain stands as computed
        tq, pe, pm, eta = dt.motor_torque_Nm, dt.motor_electrical_power_W, dt.motor_mech_power_W, dt.motor_efficiency
        friction, shortfall = dt.friction_brake_force_N, dt.force_shortfall_N
        acc = np.full(n, body.accessory_W)
    else:
        tq = dt.motor_torque_Nm.copy()
        pe = dt.motor_electrical_power_W.copy()
        acc = np.full(n, body.accessory_W)
        if refused.any():
            # what the motor may return: the accepted charge plus the auxiliaries, before the DC/DC loss
            target = np.minimum(-(sol.delivered_W[refused] + acc[refused]) / eta_dc, 0.0)
            gen = tq[refused] < 0
            tq[refused] = np.where(gen, regen_torque_for_power(motor, w_m[refused], tq[refused], target),
                                   tq[refused])
            pe[refused] = np.where(gen, target, pe[refused])
        if short.any():
            drawn = -sol.delivered_W[short]
            acc[short] = np.minimum(acc[short], drawn)      # the auxiliaries are served first
            avail = np.maximum(drawn - acc[short], 0.0) * eta_dc
            mot = tq[short] > 0
            tq[short] = np.where(mot, motor_torque_for_power(motor, w_m[short], tq[short], avail), tq[short])
            pe[short] = np.where(mot, avail, pe[short])
        tq[~driven] = 0.0
        pe[~driven] = 0.0
        acc[~driven] = 0.0
        f_motor = wheel_force(tq, body)
        braking = ft < 0
        motoring = (ft > 0) & (load.speed_m_s > 0)
        friction = np.where(braking & driven, np.maximum(f_motor - ft, 0.0), 0.0)
        shortfall = np.where(driven, np.where(motoring, np.maximum(ft - f_motor, 0.0), 0.0), np.maximum(ft, 0.0))
        pm = w_m * tq
        with np.errstate(invalid="ignore", divide="ignore"):
            eta = np.where(tq > 0, pm / np.where(pe > 0, pe, 1.0),
                           np.where(tq < 0, pe / np.where(pm < 0, pm, 1.0), 0.0))
        eta = np.clip(np.nan_to_num(eta), 0.0, 1.0)
    if shortfall.any() or not all_driven:
        # the speed deficit the shortfall opens, closed again with the motor's spare force (trip module)
        t_max = dt.max_torque_Nm if dt.max_torque_Nm is not None else motor.max_torque(w_m)
        spare = np.maximum(wheel_force(t_max, body) - ft, 0.0)
        v_ach, dist = achieved_speed(load.speed_start_m_s, load.speed_end_m_s, load.duration_s, shortfall, spare,
                                     body.rotating_mass_factor * body.mass_kg, driven)
        v_avg = 0.5 * (v_ach[:-1] + v_ach[1:])
    else:
        v_avg, dist = load.speed_m_s, load.speed_m_s * load.duration_s
    ns, npar = config.pack.n_series, config.pack.n_parallel
    clear = (lambda f: f) if all_driven else (lambda f: np.asarray(f, bool) & driven)  # noqa: E731
    return {
        "time_s": load.time_s, "duration_s": load.duration_s,
        "speed_start_m_s": load.speed_start_m_s, "speed_end_m_s": load.speed_end_m_s,
        "speed_m_s": load.speed_m_s, "acceleration_m_s2": load.acceleration_m_s2, "grade": load.grade,
        "force_aero_N": load.force_aero_N, "force_rolling_N": load.force_rolling_N,
        "force_grade_N": load.force_grade_N, "force_inertia_N": load.force_inertia_N,
        "tractive_force_N": ft, "friction_brake_force_N": friction,
        "force_shortfall_N": shortfall, "wheel_torque_Nm": dt.wheel_torque_Nm,
        "wheel_speed_rad_s": dt.wheel_speed_rad_s, "motor_speed_rpm": w_m / RPM,
        "motor_torque_demand_Nm": dt.motor_torque_demand_Nm, "motor_torque_Nm": tq,
        "motor_efficiency": eta, "motor_mech_power_W": pm, "motor_electrical_power_W": pe,
        "accessory_power_W": acc,
        "battery_power_demand_W": sol.demand_W, "battery_power_W": sol.delivered_W,
        "pack_power_W": sol.delivered_W, "cell_power_W": sol.delivered_W / (ns * npar),
        "unmet_power_W": sol.unmet_discharge_W, "regen_refused_W": sol.refused_charge_W,
        "pack_current_A": sol.pack_current_A, "cell_current_A": sol.cell_current_A,
        "pack_voltage_V": sol.pack_voltage_V, "cell_voltage_V": sol.cell_voltage_V,
        "soc_start": sol.soc_start, "soc": sol.soc, "temperature_C": sol.temperature_C,
        "speed_achieved_m_s": v_avg, "distance_m": dist, "driven": driven,
        "limit_torque": clear(dt.limit_torque), "limit_power": clear(dt.limit_power),
        "limit_speed": clear(dt.limit_speed), "limit_controller": clear(dt.limit_controller),
        "limit_battery_current": sol.limit_battery_current,
        "limit_battery_voltage": sol.limit_battery_voltage,
        "limit_battery_power": sol.limit_battery_power,
        "limit_battery_empty": sol.empty, "limit_soc_max": sol.limit_soc_max,
        "regen_limited": clear(dt.regen_limited),
    }
