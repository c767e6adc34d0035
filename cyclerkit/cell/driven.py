"""Power- and voltage-driven simulation of the cell model: the pack power
solve of the backward-facing vehicle model (:func:`simulate_power`) and a
cycler's constant-voltage step (:func:`simulate_voltage`).

Same model (:mod:`cyclerkit.cell.model`) and discretisation
(:mod:`cyclerkit.cell.simulate`) as the current-driven simulator, so feeding
the returned current to :func:`~cyclerkit.cell.simulate.simulate` reproduces
the voltage.  Power and current > 0 charge.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigError, DataError
from .model import CellModel
from .simulate import _ambient, _check_time, _run


@dataclass
class PowerSimulationResult:
    """Output of :func:`simulate_power`.  Power and current > 0 = charging.

    Attributes
    ----------
    time_s : ndarray (N,)
    power_W, delivered_power_W, unmet_power_W : ndarray (N,)
        Requested pack power, pack power actually exchanged, and
        requested - delivered (W; same sign as the request when short).
    pack_current_A, cell_current_A, pack_voltage_V, cell_voltage_V : ndarray (N,)
    soc, temperature_C : ndarray (N,)
        Cell SOC and temperature at each sample (state at the step start).
    v_rc_V : ndarray (n_rc, N)
        Cell RC voltages (discharge-positive).
    hysteresis_state : ndarray (N,)
    current_limited, voltage_limited, power_limited : ndarray of bool (N,)
        The current limit / a voltage limit clipped the current; the power
        asked for exceeded the maximum deliverable (no real solution).
    limited : ndarray of bool (N,)
        Any of the above (property).
    """

    time_s: np.ndarray
    power_W: np.ndarray
    delivered_power_W: np.ndarray
    unmet_power_W: np.ndarray
    pack_current_A: np.ndarray
    cell_current_A: np.ndarray
    pack_voltage_V: np.ndarray
    cell_voltage_V: np.ndarray
    soc: np.ndarray
    temperature_C: np.ndarray
    v_rc_V: np.ndarray
    hysteresis_state: np.ndarray
    current_limited: np.ndarray
    voltage_limited: np.ndarray
    power_limited: np.ndarray
    n_series: int = 1
    n_parallel: int = 1
    iterations: int = 0

    @property
    def limited(self) -> np.ndarray:
        return self.current_limited | self.voltage_limited | self.power_limited


@dataclass
class VoltageSimulationResult:
    """Output of :func:`simulate_voltage` (cell level, current > 0 charges).

    ``current_limited`` marks samples where the current limit, not the
    voltage target, set the current (the CC part of a CC-CV step).
    """

    time_s: np.ndarray
    voltage_target_V: np.ndarray
    current_A: np.ndarray
    voltage_V: np.ndarray
    soc: np.ndarray
    temperature_C: np.ndarray
    v_rc_V: np.ndarray
    hysteresis_state: np.ndarray
    current_limited: np.ndarray
    iterations: int = 0

    def final_state(self) -> dict[str, Any]:
        """State at the last sample as keyword arguments for :func:`simulate`."""
        return {"soc0": float(self.soc[-1]), "temperature0_C": float(self.temperature_C[-1]),
                "v_rc0_V": self.v_rc_V[:, -1].copy(), "hysteresis0": float(self.hysteresis_state[-1])}


def _initial(model: CellModel, n: int, ambient_C, temperature0_C, v_rc0_V) -> tuple[np.ndarray, float, np.ndarray]:
    ta = _ambient(ambient_C, n)
    T0 = float(ta[0] if temperature0_C is None else temperature0_C)
    v0 = np.zeros(model.n_rc) if v_rc0_V is None else np.asarray(v_rc0_V, dtype=float).reshape(-1)
    if v0.size != model.n_rc:
        raise DataError(f"v_rc0_V must have {model.n_rc} values (one per RC pair), got {v0.size}")
    return ta, T0, v0


def simulate_power(model: CellModel, time_s, power_W, *, n_series: int = 1, n_parallel: int = 1,
                   soc0: float, ambient_C=25.0, temperature0_C: float | None = None,
                   current_limit_A: float | None = None, v_min_V: float | None = None,
                   v_max_V: float | None = None, thermal: bool = True, hysteresis: bool = True,
                   v_rc0_V=None, hysteresis0: float = 0.0, max_iterations: int = 6,
                   soc_tol: float = 1e-5, temperature_tol_K: float = 1e-2) -> PowerSimulationResult:
    """Simulate a pack of ``n_series x n_parallel`` identical cells driven by
    a pack power profile (backward-facing vehicle model, METHOD.md §5).

    Each step solves, for the cell current ``I`` (> 0 charging)::

        P_cell = I * V(I),   V(I) = Em_h + I*R0 - sum_k Vk

    (``Vk`` the discharge-positive RC states at the step start, ``Em_h`` the
    OCV with hysteresis), taking the root ``I = 2P / (E + sqrt(E^2 + 4 R0 P))``
    (``E = Em_h - sum Vk``) that tends to ``P/E`` as ``R0 -> 0``.  When
    ``E^2 + 4 R0 P < 0`` (more discharge power than the maximum
    ``E^2/(4 R0)``) the current at maximum power ``-E/(2 R0)`` is used and
    ``power_limited`` is set.  The current is then clipped to
    ``+-current_limit_A / n_parallel`` (``current_limited``) and to the cell
    voltage window ``[v_min_V, v_max_V]`` (``voltage_limited``).  States
    carry forward with the same discretisation as :func:`simulate`, so
    feeding the returned cell current to :func:`simulate` reproduces the
    voltage.

    The solve is one compiled pass over the samples
    (:mod:`cyclerkit.cell._kernel`) with the parameters looked up at the
    actual SOC and temperature of each sample, so ``P = I V`` holds to
    rounding and no fixed point over the trajectory is needed.  With a
    current-dependent R0 (:attr:`CellModel.current_dependence`) the root is
    found by a fixed point on R0(|I|) within the sample (to 1e-13 relative,
    at most 60 passes).

    Parameters
    ----------
    time_s : array (N,)
        Sample times, s (non-decreasing).
    power_W : array (N,) or scalar
        PACK power, W, > 0 CHARGES the pack; sample n's power is held over
        [t_n, t_n+1).
    n_series, n_parallel : int
        Pack configuration (pack V = n_series x cell V, pack I = n_parallel x cell I).
    soc0 : float
        Initial SOC (fraction).
    ambient_C, temperature0_C
        Ambient (scalar or per sample) and initial cell temperature, degC.
    current_limit_A : float, optional
        PACK current magnitude limit, A.
    v_min_V, v_max_V : float, optional
        CELL voltage limits, V (default: the model's).
    thermal, hysteresis, v_rc0_V, hysteresis0
        As :func:`~cyclerkit.cell.simulate.simulate`.
    max_iterations, soc_tol, temperature_tol_K
        Accepted for compatibility with the former trajectory-iterating
        solver; the per-sample solve has no fixed point to control.

    Returns
    -------
    PowerSimulationResult
    """
    t, p_pack = _check_time(time_s, power_W, "power_W")
    if int(n_series) < 1 or int(n_parallel) < 1:
        raise ConfigError(f"n_series and n_parallel must be >= 1, got {n_series} x {n_parallel}")
    ns, npar = int(n_series), int(n_parallel)
    ta, T0, v0 = _initial(model, t.size, ambient_C, temperature0_C, v_rc0_V)
    vmin = model.v_min_V if v_min_V is None else v_min_V
    vmax = model.v_max_V if v_max_V is None else v_max_V
    ilim = math.inf if current_limit_A is None else abs(float(current_limit_A)) / npar
    out = _run(model, "POWER", t, p_pack / (ns * npar), ta, soc0=soc0, T0=T0, v0=v0,
               hysteresis0=hysteresis0, thermal=thermal, hysteresis=hysteresis, temperature0_C=temperature0_C,
               i_lo=-ilim, i_hi=ilim, vmin=-math.inf if vmin is None else float(vmin),
               vmax=math.inf if vmax is None else float(vmax))
    i_cell, v_cell = out["current"], out["voltage"]
    delivered = i_cell * v_cell * (ns * npar)
    return PowerSimulationResult(
        time_s=t, power_W=p_pack, delivered_power_W=delivered, unmet_power_W=p_pack - delivered,
        pack_current_A=i_cell * npar, cell_current_A=i_cell, pack_voltage_V=v_cell * ns,
        cell_voltage_V=v_cell, soc=out["soc"], temperature_C=out["temperature"], v_rc_V=out["v_rc"],
        hysteresis_state=out["h"], current_limited=out["current_limited"],
        voltage_limited=out["voltage_limited"], power_limited=out["power_limited"],
        n_series=ns, n_parallel=npar, iterations=1)


def simulate_voltage(model: CellModel, time_s, voltage_V, *, soc0: float, ambient_C=25.0,
                     temperature0_C: float | None = None, current_limit_A: float | None = None,
                     min_current_A: float | None = None, thermal: bool = True, hysteresis: bool = True,
                     v_rc0_V=None, hysteresis0: float = 0.0, max_iterations: int = 6,
                     soc_tol: float = 1e-5, temperature_tol_K: float = 1e-2) -> VoltageSimulationResult:
    """Constant/imposed-voltage operation (a cycler's CV step): each step the
    current is ``I = (V_target - Em_h + sum Vk) / R0`` (> 0 charges), clipped
    to ``[min_current_A, current_limit_A]`` (defaults: unlimited).  Same
    discretisation and solver scheme as :func:`simulate_power`.

    Parameters
    ----------
    voltage_V : array (N,) or scalar
        Terminal-voltage target, V.
    current_limit_A, min_current_A : float, optional
        Upper / lower bound of the (signed) current, A; e.g. for a CV charge
        ``current_limit_A = I_cc, min_current_A = 0``.
    max_iterations, soc_tol, temperature_tol_K
        Accepted for compatibility; no effect (see :func:`simulate_power`).

    Returns
    -------
    VoltageSimulationResult
    """
    t, target = _check_time(time_s, voltage_V, "voltage_V")
    ta, T0, v0 = _initial(model, t.size, ambient_C, temperature0_C, v_rc0_V)
    out = _run(model, "VOLTAGE", t, target, ta, soc0=soc0, T0=T0, v0=v0, hysteresis0=hysteresis0,
               thermal=thermal, hysteresis=hysteresis, temperature0_C=temperature0_C,
               i_lo=-math.inf if min_current_A is None else float(min_current_A),
               i_hi=math.inf if current_limit_A is None else float(current_limit_A))
    return VoltageSimulationResult(time_s=t, voltage_target_V=target, current_A=out["current"],
                                   voltage_V=out["voltage"], soc=out["soc"], temperature_C=out["temperature"],
                                   v_rc_V=out["v_rc"], hysteresis_state=out["h"],
                                   current_limited=out["current_limited"], iterations=1)

