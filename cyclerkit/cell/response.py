"""Small-signal impedance and analytic step response of the cell model at a
frozen operating point (SOC, temperature).
"""
from __future__ import annotations

import numpy as np

from .model import CellModel


# ---------------------------------------------------------------------------
# frequency domain and analytic step response
# ---------------------------------------------------------------------------

def impedance(model: CellModel, frequency_Hz, soc: float, temperature_C: float = 25.0) -> np.ndarray:
    """Small-signal impedance ``Z(f) = R0 + sum_k Rk / (1 + j 2 pi f tau_k)``, ohm
    (at rest: current-dependent resistances at their lowest-C-rate value).

    Parameters
    ----------
    frequency_Hz : array
        Frequencies, Hz.
    soc, temperature_C : float
        Operating point.

    Returns
    -------
    complex ndarray, same shape as *frequency_Hz*
    """
    p = model.lookup(soc, temperature_C)
    w = 2.0 * np.pi * np.asarray(frequency_Hz, dtype=float)
    z = np.full(w.shape, float(p["r0_ohm"]), dtype=complex)
    for k in range(1, model.n_rc + 1):
        z = z + float(p[f"r{k}_ohm"]) / (1.0 + 1j * w * float(p[f"tau{k}_s"]))
    return z


def step_response(model: CellModel, t_s, soc: float, temperature_C: float = 25.0,
                  current_A: float = -1.0, *, relative: bool = False, hysteresis: bool = True) -> np.ndarray:
    """Analytic terminal-voltage response to a current step applied at t = 0
    from rest, with parameters frozen at ``(soc, temperature_C)`` and the step's
    current (current-dependent resistances at ``|current_A|``; SOC drift
    during the step ignored)::

        V(t) = OCV + current_A * (R0 + sum_k Rk (1 - exp(-t/tau_k)))      t >= 0

    Parameters
    ----------
    t_s : array
        Time after the step, s (values < 0 give the rest voltage).
    current_A : float
        Step current, A, > 0 charges (default a 1 A discharge).
    relative : bool
        Return ``V(t) - OCV`` only.
    hysteresis : bool
        Use the OCV branch of the step's direction.

    Returns
    -------
    ndarray, V
    """
    p = model.lookup(soc, temperature_C, current_A=current_A)
    t = np.asarray(t_s, dtype=float)
    dv = np.full(t.shape, float(p["r0_ohm"]))
    for k in range(1, model.n_rc + 1):
        dv = dv + float(p[f"r{k}_ohm"]) * -np.expm1(-np.maximum(t, 0.0) / float(p[f"tau{k}_s"]))
    dv = np.where(t >= 0, current_A * dv, 0.0)
    if relative:
        return dv
    if hysteresis and model.has_hysteresis and current_A != 0:
        ocv = float(p["ocv_charge_V"] if current_A > 0 else p["ocv_discharge_V"])
    else:
        ocv = float(p["ocv_V"])
    return ocv + dv
