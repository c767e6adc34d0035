"""The pack's answer to a battery power demand: the ECM power solve of
:func:`cyclerkit.cell.simulate_power` over the whole cycle, with the SOC
window of :class:`~cyclerkit.vehicle.config.PackConfig` enforced.

* **Charging above soc_max is refused.**  The first interval of a charging
  run that would take the SOC above ``soc_max`` is cut back to the charge
  that reaches it (linear in the interval), the rest of that run is refused
  (0 W net: the motor then generates only the auxiliary load), and the solve
  restarts there from the carried state (SOC, temperature, RC voltages,
  hysteresis).  There is one restart per charging run that starts full, so
  a cycle started at ``soc_max`` costs a few extra passes of the compiled
  kernel, nothing per sample in Python.
* **The ECM's own limits** (pack current, the cell voltage window x
  ``n_series``, the maximum deliverable power) clip the current; the
  kernel never reverses the current to respect a limit, so a clipped
  charge stays >= 0 and a clipped discharge <= 0.
* **Empty at soc_min.**  From the first interval that would take the SOC
  below ``soc_min`` on, the pack delivers nothing: the trip has ended.

What the pack did not take is split by direction: ``refused_charge_W``
(regeneration, >= 0, the caller sends it to the friction brakes) and
``unmet_discharge_W`` (traction and auxiliary power not delivered, >= 0).
Signs: power and current > 0 CHARGE (cyclerkit sign).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..cell.driven import simulate_power
from ..cell.model import CellModel
from .config import PackConfig

_TOL_SOC = 1e-9


@dataclass
class PackSolution:
    """Per-interval pack quantities (each row holds over its interval).

    ``soc`` / ``temperature_C`` are the states at the interval END,
    ``soc_start`` at its start; currents and voltages hold over the interval.
    ``limit_soc_max`` marks intervals whose charge was cut at ``soc_max``,
    ``empty`` the intervals from the ``soc_min`` cut-off on.  ``restarts``
    counts the extra kernel passes of the ``soc_max`` refusal.
    """

    demand_W: np.ndarray
    delivered_W: np.ndarray
    refused_charge_W: np.ndarray
    unmet_discharge_W: np.ndarray
    pack_current_A: np.ndarray
    cell_current_A: np.ndarray
    pack_voltage_V: np.ndarray
    cell_voltage_V: np.ndarray
    soc_start: np.ndarray
    soc: np.ndarray
    temperature_C: np.ndarray
    limit_battery_current: np.ndarray
    limit_battery_voltage: np.ndarray
    limit_battery_power: np.ndarray
    limit_soc_max: np.ndarray
    empty: np.ndarray
    restarts: int = 0


_FIELDS = ("pack_current_A", "cell_current_A", "pack_voltage_V", "cell_voltage_V", "soc", "temperature_C",
           "hysteresis_state", "current_limited", "voltage_limited", "power_limited", "delivered_power_W")


def _run(model: CellModel, t: np.ndarray, p: np.ndarray, pack: PackConfig,
         state: dict[str, Any] | None) -> dict[str, np.ndarray]:
    v_min = None if pack.v_min_V is None else pack.v_min_V / pack.n_series
    v_max = None if pack.v_max_V is None else pack.v_max_V / pack.n_series
    kw: dict[str, Any] = {"soc0": pack.soc0}
    if state is not None:
        kw = {"soc0": state["soc"], "v_rc0_V": state["v_rc"], "hysteresis0": state["h"]}
        if not model.isothermal:
            kw["temperature0_C"] = state["T"]
    res = simulate_power(model, t, p, n_series=pack.n_series, n_parallel=pack.n_parallel,
                         ambient_C=pack.ambient_C, current_limit_A=pack.current_limit_A,
                         v_min_V=v_min, v_max_V=v_max, **kw)
    out = {k: np.asarray(getattr(res, k)) for k in _FIELDS}
    out["v_rc_V"] = np.asarray(res.v_rc_V)
    return out


def _state_at(arrs: dict[str, np.ndarray], k: int) -> dict[str, Any]:
    return {"soc": float(arrs["soc"][k]), "T": float(arrs["temperature_C"][k]),
            "v_rc": arrs["v_rc_V"][:, k].copy(), "h": float(arrs["hysteresis_state"][k])}


def solve_pack(model: CellModel, time_s: np.ndarray, duration_s: np.ndarray, demand_W: np.ndarray,
               pack: PackConfig) -> PackSolution:
    """Pack response to a per-interval pack power demand (W, + = charging)
    held over each interval (module docstring for the rules).

    The intervals' start times plus the final end time are the sample times
    of the ECM; the padding sample's power is 0.
    """
    demand = np.asarray(demand_W, float)
    n = demand.size
    t = np.append(np.asarray(time_s, float), float(time_s[-1] + duration_s[-1]))
    p = np.append(demand, 0.0)
    arrs = _run(model, t, p, pack, None)
    cut = np.zeros(n, bool)
    restarts = 0
    start = 0
    while True:
        soc = arrs["soc"]
        over = np.flatnonzero((p[start:n] > 0) & (soc[start + 1:n + 1] > pack.soc_max + _TOL_SOC))
        if over.size == 0:
            break
        k = start + int(over[0])
        # the charging run this interval belongs to ends at the next non-charging interval
        rest = np.flatnonzero(p[k + 1:n] <= 0)
        end = k + 1 + int(rest[0]) if rest.size else n
        s0, s1 = soc[k], soc[k + 1]
        if s0 < pack.soc_max - _TOL_SOC and s1 > s0:
            p[k] *= (pack.soc_max - s0) / (s1 - s0)
            p[k + 1:end] = 0.0
        else:
            p[k:end] = 0.0
        cut[k:end] = True
        sub = _run(model, t[k:], p[k:], pack, _state_at(arrs, k))
        for key, val in sub.items():
            if key == "v_rc_V":
                arrs[key][:, k:] = val
            else:
                arrs[key][k:] = val
        restarts += 1
        start = k + 1
    # views of the solve's arrays (they are not used elsewhere); the cut-off below writes into them
    soc = arrs["soc"]
    sol = PackSolution(
        demand_W=demand, delivered_W=arrs["delivered_power_W"][:n], refused_charge_W=np.zeros(n),
        unmet_discharge_W=np.zeros(n),
        pack_current_A=arrs["pack_current_A"][:n], cell_current_A=arrs["cell_current_A"][:n],
        pack_voltage_V=arrs["pack_voltage_V"][:n], cell_voltage_V=arrs["cell_voltage_V"][:n],
        soc_start=soc[:n].copy(), soc=soc[1:n + 1].copy(),
        temperature_C=arrs["temperature_C"][1:n + 1],
        limit_battery_current=arrs["current_limited"][:n].astype(bool),
        limit_battery_voltage=arrs["voltage_limited"][:n].astype(bool),
        limit_battery_power=arrs["power_limited"][:n].astype(bool),
        limit_soc_max=cut, empty=np.zeros(n, bool), restarts=restarts)
    _empty_cutoff(sol, pack)
    charging = demand > 0
    gap = sol.delivered_W - demand
    # rounding of P = I V(I) leaves ~1e-13 relative: not a refusal
    gap = np.where(np.abs(gap) > 1e-9 * np.maximum(np.abs(demand), 1.0), gap, 0.0)
    sol.refused_charge_W = np.where(charging & ~sol.empty, np.maximum(-gap, 0.0), 0.0)
    sol.unmet_discharge_W = np.where(~charging, np.maximum(gap, 0.0), 0.0)
    return sol


def _empty_cutoff(sol: PackSolution, pack: PackConfig) -> None:
    """From the first interval that would take the SOC below ``soc_min`` on,
    the pack delivers nothing (in place): zero current, SOC and temperature
    held, the terminal voltage held at its last simulated value (the
    zero-current voltage is not modelled past the cut-off)."""
    below = np.flatnonzero(sol.soc < pack.soc_min - 1e-12)
    if below.size == 0:
        return
    k = int(below[0])
    sol.empty[k:] = True
    sol.pack_current_A[k:] = 0.0
    sol.cell_current_A[k:] = 0.0
    for arr in (sol.pack_voltage_V, sol.cell_voltage_V):
        arr[k:] = arr[k - 1] if k > 0 else arr[0]
    sol.soc[k:] = sol.soc[k - 1] if k > 0 else pack.soc0
    sol.soc_start[k:] = sol.soc[k]
    sol.temperature_C[k:] = sol.temperature_C[k - 1] if k > 0 else pack.ambient_C
    sol.delivered_W[k:] = 0.0
    for arr in (sol.limit_battery_current, sol.limit_battery_voltage, sol.limit_battery_power, sol.limit_soc_max):
        arr[k:] = False
