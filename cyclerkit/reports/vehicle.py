"""Plots of a vehicle-cycle simulation and of a synthesised procedure
(matplotlib, Agg backend; files written atomically as PNG).

Signs as everywhere in cyclerkit: battery power and current > 0 CHARGE.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from .._io import atomic_path  # noqa: E402
from ..vehicle.motor import MotorMap  # noqa: E402


def _save(fig: Any, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _steps(profile: pd.DataFrame, col: str) -> tuple[np.ndarray, np.ndarray]:
    """x, y for a zero-order-hold step plot of a per-interval column."""
    t = profile["time_s"].to_numpy(float)
    t = np.append(t, t[-1] + profile["duration_s"].to_numpy(float)[-1])
    y = profile[col].to_numpy(float)
    return t, np.append(y, y[-1])


def plot_overview(profile: pd.DataFrame, path: str | Path, *, title: str = "") -> Path:
    """Speed, battery power, pack/cell current and SOC/temperature vs time,
    with the intervals where a limit stopped the vehicle following the cycle."""
    fig, ax = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    t = profile["time_s"].to_numpy(float)
    ax[0].plot(t, profile["speed_start_m_s"] * 3.6, lw=0.8, label="cycle speed")
    flags = [c for c in ("limit_torque", "limit_power", "limit_speed", "limit_controller", "limit_battery_current",
                         "limit_battery_voltage", "limit_battery_power", "limit_battery_empty") if c in profile]
    bad = profile[flags].to_numpy(bool).any(axis=1) if flags else np.zeros(len(profile), bool)
    if bad.any():
        ax[0].plot(t[bad], profile["speed_start_m_s"].to_numpy()[bad] * 3.6, "r.", ms=3,
                   label="cannot follow (limit)")
    ax[0].set_ylabel("speed / km/h")
    ax[0].legend(loc="upper right", fontsize=8)
    x, y = _steps(profile, "battery_power_W")
    ax[1].step(x, y / 1000, where="post", lw=0.7, label="battery (+ charging)")
    x, y = _steps(profile, "motor_mech_power_W")
    ax[1].step(x, y / 1000, where="post", lw=0.5, alpha=0.6, label="motor shaft (+ motoring)")
    ax[1].set_ylabel("power / kW")
    ax[1].axhline(0, color="k", lw=0.4)
    ax[1].legend(loc="upper right", fontsize=8)
    x, y = _steps(profile, "pack_current_A")
    ax[2].step(x, y, where="post", lw=0.7, label="pack")
    x, y = _steps(profile, "cell_current_A")
    ax[2].step(x, y, where="post", lw=0.5, alpha=0.7, label="cell")
    ax[2].axhline(0, color="k", lw=0.4)
    ax[2].set_ylabel("current / A (+ charge)")
    ax[2].legend(loc="upper right", fontsize=8)
    ax[3].plot(t + profile["duration_s"], profile["soc"] * 100, lw=0.9, color="C2")
    ax[3].set_ylabel("SOC / %", color="C2")
    tw = ax[3].twinx()
    tw.plot(t + profile["duration_s"], profile["temperature_C"], lw=0.8, color="C3")
    tw.set_ylabel("cell temperature / °C", color="C3")
    ax[3].set_xlabel("time / s")
    if title:
        ax[0].set_title(title)
    return _save(fig, Path(path))


def plot_motor_map(motor: MotorMap, path: str | Path, profile: pd.DataFrame | None = None) -> Path:
    """Motoring and generating efficiency maps (inside the torque envelopes),
    the envelopes, and the simulated operating points."""
    fig, ax = plt.subplots(figsize=(8, 7))
    # a fine grid so the envelope edge is smooth (the map itself is bilinear)
    s = np.linspace(motor.speed_rpm[0], motor.speed_rpm[-1], 240)
    tq = np.linspace(0.0, motor.torque_Nm[-1], 200)
    S, T = np.meshgrid(s, tq, indexing="ij")
    w = S * (2 * np.pi / 60)
    levels = [0.5, 0.6, 0.7, 0.75, 0.8, 0.85, 0.88, 0.9, 0.92, 0.94, 0.96]
    tmax = motor.max_torque(w[:, 0])[:, None]
    tgen = motor.max_generating_torque(w[:, 0])[:, None]
    em = np.where(T <= tmax + 1e-9, motor.efficiency(w, T), np.nan)
    eg = np.where(T <= tgen + 1e-9, motor.efficiency(w, -T), np.nan)
    cs = ax.contourf(S, T, em, levels=levels, cmap="viridis", extend="both")
    ax.contourf(S, -T, eg, levels=levels, cmap="viridis", extend="both")
    ax.contour(S, T, em, levels=levels, colors="k", linewidths=0.3)
    ax.contour(S, -T, eg, levels=levels, colors="k", linewidths=0.3)
    ax.plot(motor.speed_rpm, motor.max_torque_Nm, "k-", lw=1.5, label="max motoring torque")
    ax.plot(motor.speed_rpm, -motor.max_generating_torque_Nm, "k--", lw=1.5, label="max generating torque")
    if profile is not None:
        ax.plot(profile["motor_speed_rpm"], profile["motor_torque_Nm"], ".", ms=2, color="r",
                alpha=0.6, label="operating points")
    fig.colorbar(cs, ax=ax, label="efficiency")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("motor speed / rpm")
    ax.set_ylabel("motor torque / N m (> 0 motoring, < 0 generating)")
    ax.set_title(f"{motor.name}: efficiency maps")
    ax.legend(loc="upper right", fontsize=8)
    return _save(fig, Path(path))


def plot_histogram(stats: dict[str, Any], path: str | Path) -> Path:
    """Time-weighted current histograms (pack and cell) from ``stats.json``."""
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for a, key in zip(ax, ("pack", "cell")):
        h = stats[key]["histogram"]
        e = np.asarray(h["bin_edges_A"])
        a.bar(e[:-1], h["probability"], width=np.diff(e), align="edge", edgecolor="k", lw=0.4)
        a.set_xlabel(f"{key} current / A (+ charge)")
        a.set_ylabel("probability (time fraction)")
        a.set_title(f"{key}: RMS {stats[key]['rms_current_A']:.1f} A")
    return _save(fig, Path(path))


def plot_procedure(profile_time_s: np.ndarray, profile_duration_s: np.ndarray,
                   profile_current_A: np.ndarray, procedure_frame: pd.DataFrame,
                   path: str | Path, *, title: str = "") -> Path:
    """Full profile and the simplified pulse procedure on one time axis."""
    fig, ax = plt.subplots(figsize=(10, 4))
    t = np.append(profile_time_s, profile_time_s[-1] + profile_duration_s[-1])
    ax.step(t, np.append(profile_current_A, profile_current_A[-1]), where="post", lw=0.5, alpha=0.6,
            label="full profile")
    pt = procedure_frame["time_s"].to_numpy()
    pi = procedure_frame["current_A"].to_numpy()
    ax.step(np.append(pt, pt[-1] + procedure_frame["duration_s"].iloc[-1]), np.append(pi, pi[-1]),
            where="post", lw=1.4, color="C3", label="simplified procedure")
    ax.axhline(0, color="k", lw=0.4)
    ax.set_xlabel("time / s")
    ax.set_ylabel("current / A (+ charge)")
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    return _save(fig, Path(path))


def write_drive_plots(result: Any, stats: dict[str, Any], out_dir: str | Path) -> list[Path]:
    """All plots of a :class:`cyclerkit.vehicle.DriveResult` into *out_dir*."""
    out = Path(out_dir)
    title = f"{result.config.name} on {result.cycle.name}" + (
        f" x{result.cycle.repetitions}" if result.cycle.repetitions > 1 else "")
    return [plot_overview(result.profile, out / "overview.png", title=title),
            plot_motor_map(result.config.motor, out / "motor_map.png", result.profile),
            plot_histogram(stats, out / "current_histogram.png")]

