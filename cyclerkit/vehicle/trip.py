"""What a drive simulation delivered: distance actually driven, energy per
km over that distance, range to the lower SOC or voltage limit, unmet demand,
refused regeneration, and the energy balance.

**Distance actually driven.**  The model is backward-facing: it asks the
drive for the force the cycle needs at the trace speed.  Where the drive
delivers less (a motor, controller or battery limit), the vehicle falls
behind the trace; a dynamometer driver then floors it until the speed
trace is met again (the distance lost is not made up).  To first order
the speed deficit d = v_trace - v_achieved follows::

    d_k+1 = max(0, d_k + (F_short,k - F_spare,k) dt_k / (k_m m))

with F_short the tractive force not delivered and F_spare the force the
motor envelope still had (catching up; braking intervals have all of it),
both at the trace speed.  That is a Lindley recursion, solved for the
whole cycle at once as d = S - cummin(S) with S the cumulative sum of the
increments (no loop).  Intervals after the pack went empty (SOC at
``soc_min``) are not driven at all.  The distance driven is the integral
of the achieved speed; energy per km is the battery energy over it.

**Range** is the distance driven until the first of: the SOC reaching
``soc_min`` (the trip ends there), or the lower voltage limit cutting the
traction power (the trip goes on with less power; the range is where the
pack first failed the cycle).  When neither happens, ``range_km`` is None
and ``range_estimate_km`` extrapolates the cycle's energy per km over the
usable SOC window (linear in SOC).

Signs: battery power and current > 0 CHARGE (cyclerkit sign).
"""
from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

#: limit flags that are a failure to deliver the traction asked (not refused regeneration)
TRACTION_FLAGS = ("limit_torque", "limit_power", "limit_speed", "limit_controller", "limit_battery_current",
                  "limit_battery_voltage", "limit_battery_power", "limit_battery_empty")


def _arrays(profile: pd.DataFrame | dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    if isinstance(profile, pd.DataFrame):
        return {c: profile[c].to_numpy() for c in profile.columns}
    return {c: v if isinstance(v, np.ndarray) else np.asarray(v) for c, v in profile.items()}


def achieved_speed(speed_start_m_s: np.ndarray, speed_end_m_s: np.ndarray, duration_s: np.ndarray,
                   shortfall_N: np.ndarray, spare_N: np.ndarray, equivalent_mass_kg: float,
                   driven: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Achieved speed at the interval ends (N+1 samples, m/s) and distance
    driven per interval (m), from the speed-deficit recursion of the module
    docstring.  Not-driven intervals contribute no distance."""
    s = (np.asarray(shortfall_N, float) - np.asarray(spare_N, float)) * np.asarray(duration_s, float) \
        / equivalent_mass_kg
    S = np.concatenate(([0.0], np.cumsum(s)))
    deficit = S - np.minimum.accumulate(S)
    v_trace = np.append(np.asarray(speed_start_m_s, float), float(speed_end_m_s[-1]))
    v = np.maximum(v_trace - deficit, 0.0)
    dist = np.where(driven, 0.5 * (v[:-1] + v[1:]) * duration_s, 0.0)
    return v, dist


def limit_summary(profile: pd.DataFrame | dict[str, np.ndarray]) -> dict[str, Any]:
    """Seconds and magnitude of every limit hit, and the "cannot follow"
    total: the intervals where the traction asked was not delivered (a
    tractive-force shortfall, or not driven because the pack was empty).
    Refused regeneration (``regen_limited`` by the motor, ``regen_refused``
    by the pack) is reported but is not a failure to follow: its braking
    went to the friction brakes."""
    profile = _arrays(profile)
    d = profile["duration_s"]
    out: dict[str, Any] = {}
    short = profile["force_shortfall_N"]
    v = profile["speed_m_s"]
    unmet = profile["unmet_power_W"] if "unmet_power_W" in profile else np.zeros(d.size)
    refused = profile["regen_refused_W"] if "regen_refused_W" in profile else np.zeros(d.size)
    for flag, mag, unit in (("limit_torque", short, "N"), ("limit_power", short, "N"), ("limit_speed", short, "N"),
                            ("limit_controller", short, "N"),
                            ("limit_battery_current", unmet, "W"), ("limit_battery_voltage", unmet, "W"),
                            ("limit_battery_power", unmet, "W"), ("limit_battery_empty", unmet, "W"),
                            ("limit_soc_max", refused, "W"), ("regen_limited", None, None)):
        if flag not in profile:
            continue
        f = profile[flag].astype(bool)
        hit = bool(f.any())
        entry: dict[str, Any] = {"seconds": float(d[f].sum()) if hit else 0.0, "intervals": int(f.sum()) if hit else 0}
        if flag in TRACTION_FLAGS and flag != "limit_battery_empty":
            # of which the traction asked was not delivered (a battery limit also clips charging)
            entry["traction_s"] = float(d[f & (short > 1e-9)].sum()) if hit else 0.0
        if mag is not None and hit:
            entry[f"max_shortfall_{unit}"] = float(mag[f].max())
            if unit == "N":
                entry["shortfall_energy_Wh"] = float(np.sum(mag[f] * v[f] * d[f]) / 3600.0)
            elif flag == "limit_soc_max":
                entry["refused_energy_Wh"] = float(np.sum(mag[f] * d[f]) / 3600.0)
            else:
                entry["unmet_energy_Wh"] = float(np.sum(mag[f] * d[f]) / 3600.0)
            entry["first_time_s"] = float(profile["time_s"][f][0])
        out[flag.removeprefix("limit_")] = entry
    r = refused > 1e-9
    out["regen_refused"] = {"seconds": float(d[r].sum()), "intervals": int(r.sum()),
                            "energy_Wh": float(np.sum(refused * d) / 3600.0),
                            "note": "charging the pack refused (full, or at its voltage / current limit): "
                                    "sent to the friction brakes"}
    flags = [c for c in TRACTION_FLAGS if c in profile]
    anyflag = np.logical_or.reduce([profile[c].astype(bool) for c in flags]) if flags else np.zeros(d.size, bool)
    empty = profile["limit_battery_empty"].astype(bool) if "limit_battery_empty" in profile \
        else np.zeros(d.size, bool)
    cannot = (anyflag & (short > 1e-9)) | empty
    out["cannot_follow_s"] = float(d[cannot].sum())
    out["cannot_follow_intervals"] = int(cannot.sum())
    return out


def energy_balance(profile: pd.DataFrame | dict[str, np.ndarray]) -> dict[str, float]:
    """Energy flows over the intervals actually driven, Wh (traction > 0),
    with ``distance_km`` the distance driven and ``cycle_distance_km`` the
    trace's.  Battery energy = road + friction brakes + gear, motor and
    DC/DC losses + auxiliaries, exactly, over the driven intervals."""
    profile = _arrays(profile)
    d = profile["duration_s"]
    driven = profile["driven"].astype(bool) if "driven" in profile else np.ones(d.size, bool)
    dd = np.where(driven, d, 0.0)
    vav = profile["speed_m_s"]
    wh = lambda x: float(np.dot(x, dd) / 3600.0)  # noqa: E731
    f_del = profile["tractive_force_N"] - profile["force_shortfall_N"] + profile["friction_brake_force_N"]
    pw = f_del * vav   # wheel power exchanged with the drive
    pm = profile["motor_mech_power_W"]
    pe = profile["motor_electrical_power_W"]
    pb = profile["battery_power_W"]
    i = profile["pack_current_A"]
    dist = profile["distance_m"] if "distance_m" in profile else vav * dd
    return {
        "wheel_traction_Wh": wh(np.maximum(pw, 0)),
        "wheel_braking_Wh": wh(np.minimum(pw, 0)),
        "aero_Wh": wh(profile["force_aero_N"] * vav),
        "rolling_Wh": wh(profile["force_rolling_N"] * vav),
        "friction_brake_Wh": wh(profile["friction_brake_force_N"] * vav),
        "traction_unmet_Wh": float(np.sum(profile["force_shortfall_N"] * vav * dd) / 3600.0),
        "motor_shaft_motoring_Wh": wh(np.maximum(pm, 0)),
        "motor_shaft_generating_Wh": wh(np.minimum(pm, 0)),
        "motor_electrical_Wh": wh(pe),
        "motor_loss_Wh": wh(np.abs(pe - pm)),
        "accessory_Wh": wh(profile["accessory_power_W"]),
        "battery_discharge_Wh": wh(np.maximum(-pb, 0)),
        "battery_charge_Wh": wh(np.maximum(pb, 0)),
        "battery_net_discharge_Wh": wh(-pb),
        "regen_refused_Wh": float(np.sum(profile.get("regen_refused_W", np.zeros(d.size)) * d) / 3600.0),
        "pack_discharge_Ah": float(np.sum(np.maximum(-i, 0) * d) / 3600.0),
        "pack_charge_Ah": float(np.sum(np.maximum(i, 0) * d) / 3600.0),
        "distance_km": float(np.sum(dist) / 1000.0),
        "cycle_distance_km": float(np.sum(vav * d) / 1000.0),
    }


def trip_summary(profile: pd.DataFrame | dict[str, np.ndarray], energy: dict[str, float], *, soc0: float,
                 soc_min: float) -> dict[str, Any]:
    """Energy per km over the distance driven, range and its end condition,
    unmet demand and the time not driven (module docstring)."""
    p = _arrays(profile)
    d = p["duration_s"]
    dist = p["distance_m"]
    driven = p["driven"].astype(bool)
    km = energy["distance_km"]
    short = (p["force_shortfall_N"] > 1e-9) & driven
    out: dict[str, Any] = {
        "distance_driven_km": km,
        "cycle_distance_km": energy["cycle_distance_km"],
        "distance_not_driven_km": energy["cycle_distance_km"] - km,
        "consumption_Wh_per_km": energy["battery_net_discharge_Wh"] / km if km > 0 else None,
        "driven_s": float(d[driven].sum()),
        "not_driven_s": float(d[~driven].sum()),
        "unmet": {"seconds": float(d[short].sum()), "traction_energy_Wh": energy["traction_unmet_Wh"],
                  "battery_energy_Wh": float(np.sum(p["unmet_power_W"] * np.where(driven, d, 0.0)) / 3600.0),
                  "traction_fraction": (energy["traction_unmet_Wh"] / (energy["traction_unmet_Wh"]
                                        + energy["wheel_traction_Wh"])
                                        if energy["wheel_traction_Wh"] + energy["traction_unmet_Wh"] > 0 else 0.0),
                  "note": "traction asked by the cycle and not delivered, over the intervals driven (the time "
                          "after the pack went empty is not_driven_s)"},
        "regen_refused_Wh": energy["regen_refused_Wh"],
    }
    cum = np.cumsum(dist)
    ends = []
    empty = p["limit_battery_empty"].astype(bool)
    if empty.any():
        ends.append((int(np.flatnonzero(empty)[0]), "soc_min"))
    volt = p["limit_battery_voltage"].astype(bool) & (p["unmet_power_W"] > 1e-9) & driven
    if volt.any():
        ends.append((int(np.flatnonzero(volt)[0]), "lower voltage limit"))
    if ends:
        k, why = min(ends)
        out.update({"range_km": float(cum[k - 1] / 1000.0) if k > 0 else 0.0, "range_end": why,
                    "range_end_time_s": float(p["time_s"][k]), "range_end_soc": float(p["soc_start"][k])
                    if "soc_start" in p else None})
    else:
        out.update({"range_km": None, "range_end": None})
    soc_end = float(p["soc"][driven][-1]) if driven.any() else soc0
    used = soc0 - soc_end
    out["range_estimate_km"] = (km * (soc0 - soc_min) / used if used > 1e-6 and km > 0 else None)
    out["range_estimate_note"] = ("distance driven x (soc0 - soc_min) / SOC used on this cycle: linear in SOC, "
                                  "at this cycle's energy per km; range_km is the simulated one")
    return out
