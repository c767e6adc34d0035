"""Known-truth reference cells: realistic SOC- and temperature-dependent
tables (OCV with hysteresis, R0, 1-3 RC pairs, Arrhenius resistances, lumped
thermal) to generate test records from (:mod:`.synthetic`) and to compare
characterisation results with (:func:`truth_table`).

The ground truth is the model itself, i.e. the piecewise-linear
interpolation of its tables, evaluated by :meth:`CellModel.lookup`.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from ..errors import ConfigError
from .model import CellModel
from .temperature import arrhenius_factor

__all__ = ["reference_cell", "truth_table"]


# ---------------------------------------------------------------------------
# reference cells
# ---------------------------------------------------------------------------

def _soc_grid() -> np.ndarray:
    # dense near the ends, where OCV and R change fast
    ends = [0.005, 0.01, 0.015, 0.02, 0.03, 0.04, 0.06, 0.08, 0.92, 0.94, 0.96, 0.97, 0.98, 0.985,
            0.99, 0.995]
    return np.unique(np.round(np.concatenate([np.linspace(0.0, 1.0, 21), ends]), 6))


def _ocv_nmc(s: np.ndarray) -> np.ndarray:
    # 3.0 V at 0, 4.2 V at 1, monotonic (slope >= 0.7 - 0.19 V per unit SOC)
    knee = (1.0 - np.exp(-s / 0.08)) / (1.0 - math.exp(-1.0 / 0.08))
    return 3.0 + 0.5 * knee + 0.7 * s + 0.03 * np.sin(2 * np.pi * s) * (1.0 - s)


def _ocv_lfp(s: np.ndarray) -> np.ndarray:
    # flat 3.2-3.35 V plateau with a two-phase step near 60 %, steep ends:
    # 2.50 V at 0, 3.60 V at 1
    plateau = 3.20 + 0.045 * s + 0.055 * 0.5 * (1.0 + np.tanh((s - 0.6) / 0.04))
    low = -0.7 * np.exp(-s / 0.025)
    high = 0.3 * np.exp((s - 1.0) / 0.025)
    v = plateau + low + high
    # pin the ends exactly
    v0 = 3.20 + 0.055 * 0.5 * (1.0 + np.tanh(-0.6 / 0.04)) - 0.7 + 0.3 * math.exp(-1 / 0.025)
    v1 = 3.245 + 0.055 * 0.5 * (1.0 + np.tanh(0.4 / 0.04)) - 0.7 * math.exp(-1 / 0.025) + 0.3
    return 2.50 + (v - v0) * (3.60 - 2.50) / (v1 - v0)


@dataclass(frozen=True)
class _Chem:
    ocv: Any
    v_min: float
    v_max: float
    dudt: float          # V/K at SOC 0 (linear to -dudt at SOC 1)
    hyst: float          # full hysteresis width at SOC 1, V (grows 30-100 % toward SOC 0)
    hyst_low: float      # relative growth toward SOC 0
    r0: float            # ohm at 25 C for 3 Ah, mid SOC
    r1: float
    r2: float
    r3: float
    tau1: float
    tau2: float
    tau3: float
    ea: tuple            # r0, r1, r2, r3 J/mol


_CHEMS = {
    "nmc": _Chem(_ocv_nmc, 3.0, 4.2, 1.0e-4, 0.004, 1.0, 0.020, 0.010, 0.015, 0.008, 20.0, 400.0, 3000.0,
                 (25e3, 30e3, 35e3, 35e3)),
    "lfp": _Chem(_ocv_lfp, 2.5, 3.6, 5.0e-5, 0.015, 0.3, 0.020, 0.010, 0.015, 0.008, 25.0, 500.0, 3000.0,
                 (27e3, 32e3, 38e3, 38e3)),
}


def reference_cell(chemistry: str = "nmc", *, capacity_Ah: float = 3.0, n_rc: int = 2,
                   temperatures_C: Sequence[float] = (-20.0, 0.0, 25.0, 45.0, 60.0),
                   thermal: bool = True, coulombic_efficiency: float = 0.998,
                   r_scale: float = 1.0) -> CellModel:
    """A realistic known-parameter cell.

    At 25 degC and mid SOC for a 3 Ah cell: R0 20 mOhm (rising ~60 % toward
    SOC 0), R1 10 mOhm / tau1 ~20 s (LFP 25 s), R2 15 mOhm / tau2 ~400 s
    (LFP 500 s), optional R3 8 mOhm / tau3 3000 s; Arrhenius Ea 25/30/35 kJ/mol
    (NMC) or 27/32/38 kJ/mol (LFP) for R0/R1/R2; tau grows 1 %/K (tau1) and
    0.5 %/K (tau2) below 25 degC; hysteresis width 4-8 mV (NMC) or 15-20 mV
    (LFP); OCV 3.0-4.2 V (NMC) or 2.5-3.6 V with a flat 3.2-3.35 V plateau
    (LFP); small entropic dOCV/dT.  Thermal CT = 15 J/K per Ah (45 J/K for
    3 Ah), RT = 10 K/W x (3 Ah / Q)^(2/3).  Resistances scale as 3 Ah / Q
    (R x Q constant), so ``capacity_Ah=50`` gives a 50 Ah cell like the
    paper's (R0 ~1.2 mOhm).

    Parameters
    ----------
    chemistry : {"nmc", "lfp"}
    capacity_Ah : float
    n_rc : {1, 2, 3}
    temperatures_C : sequence of float
        Table temperatures.  Between them the tables reproduce the
        closed-form truth exactly (ln R linear in 1/T; OCV and tau linear in
        T); outside, R follows Arrhenius and tau/OCV are clamped.
    thermal : bool
        Include CT/RT (False: isothermal model).
    r_scale : float
        Extra factor on all resistances.

    Returns
    -------
    CellModel
    """
    key = chemistry.lower()
    if key not in _CHEMS:
        raise ConfigError(f"chemistry must be one of {sorted(_CHEMS)}, got {chemistry!r}")
    if n_rc not in (1, 2, 3):
        raise ConfigError(f"n_rc must be 1, 2 or 3, got {n_rc}")
    c = _CHEMS[key]
    s = _soc_grid()
    T = np.asarray(sorted(float(x) for x in temperatures_C))
    scale = r_scale * 3.0 / float(capacity_Ah)
    ocv0 = c.ocv(s)
    ocv = np.vstack([ocv0 + (t - 25.0) * c.dudt * (1.0 - 2.0 * s) for t in T])
    width = c.hyst * (1.0 + c.hyst_low * (1.0 - s))

    def arr(base, shape_s, ea):
        f = arrhenius_factor(T, ea, 25.0)
        return scale * base * f[:, None] * shape_s[None, :]

    r0 = arr(c.r0, 1.0 + 0.6 * np.exp(-s / 0.1) + 0.08 * np.exp((s - 1.0) / 0.05), c.ea[0])
    rs = [arr(c.r1, 1.0 + 1.0 * np.exp(-s / 0.12), c.ea[1]),
          arr(c.r2, 1.0 + 0.8 * np.exp(-s / 0.15), c.ea[2]),
          arr(c.r3, 1.0 + 0.5 * np.exp(-s / 0.2), c.ea[3])][:n_rc]
    taus = [np.outer(1.0 + 0.01 * (25.0 - T), c.tau1 * (1.0 + 0.3 * (s - 0.5))),
            np.outer(1.0 + 0.005 * (25.0 - T), c.tau2 * (1.0 + 0.4 * (0.5 - s))),
            np.outer(1.0 + 0.005 * (25.0 - T), c.tau3 * np.ones_like(s))][:n_rc]
    taus = [np.maximum(t, 0.05 * t.max()) for t in taus]
    q = float(capacity_Ah)
    ea = {"r0": c.ea[0]}
    ea.update({f"r{k + 1}": c.ea[k + 1] for k in range(n_rc)})
    return CellModel(
        capacity_Ah=q, soc=s, temperatures_C=T, ocv_V=ocv,
        ocv_charge_V=ocv + width / 2.0, ocv_discharge_V=ocv - width / 2.0,
        r0_ohm=r0, r_ohm=rs, tau_s=taus, coulombic_efficiency=coulombic_efficiency,
        ea_J_per_mol=ea, t_ref_C=25.0,
        heat_capacity_J_per_K=15.0 * q if thermal else None,
        thermal_resistance_K_per_W=10.0 * (3.0 / q) ** (2.0 / 3.0) if thermal else None,
        v_min_V=c.v_min, v_max_V=c.v_max, name=f"reference {key.upper()} {q:g} Ah")


def truth_table(cell: CellModel, temperature_C: float = 25.0, soc_grid: Sequence[float] | None = None
                ) -> pd.DataFrame:
    """True parameters of *cell* per SOC at one temperature.

    Columns: ``soc``, ``temperature_C``, ``ocv_V``, ``ocv_charge_V``,
    ``ocv_discharge_V``, ``hysteresis_V``, ``r0_ohm``, then ``rk_ohm``,
    ``tauk_s``, ``ck_F`` per RC pair.  Default grid: 0 to 1 in 0.1 steps.
    """
    s = np.round(np.arange(0.0, 1.0 + 1e-9, 0.1), 10) if soc_grid is None else np.asarray(soc_grid, float)
    p = cell.lookup(s, temperature_C)
    cols: dict[str, Any] = {"soc": s, "temperature_C": np.full(s.size, float(temperature_C))}
    for k in ("ocv_V", "ocv_charge_V", "ocv_discharge_V", "hysteresis_V", "r0_ohm"):
        cols[k] = p[k]
    for k in range(1, cell.n_rc + 1):
        for name in (f"r{k}_ohm", f"tau{k}_s", f"c{k}_F"):
            cols[name] = p[name]
    return pd.DataFrame(cols)
