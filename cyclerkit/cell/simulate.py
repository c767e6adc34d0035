"""Current-driven simulation of the cell model (:func:`simulate`).

The model equations are in :mod:`cyclerkit.cell.model`; cyclerkit's sign,
``current_A > 0`` charges the cell.

Discretisation
--------------
Zero-order hold, *forward*: the current logged at sample ``n`` is taken as
flowing over ``[t_n, t_{n+1})`` (a cycler's first record of a step already
carries the new current).  Voltage at sample ``n`` uses the states at
``t_n``, so a current edge at sample ``n`` shows the ``R0`` jump at ``n``
and the RC response from ``n + 1`` on.  The RC update is exact for a held
current::

    Vk[n+1] = Vk[n] * exp(-dt/tau_k) + Rk * (1 - exp(-dt/tau_k)) * I_d[n]

with ``Rk``/``tau_k`` evaluated at ``(SOC[n], T[n], |I[n]|)``.  The other
states move the same way over the interval: SOC by the charge
``eta_i * I[n] * dt``, the hysteresis state exponentially toward the branch
of the current's sign, the temperature exactly for the heat ``Ps[n]`` held
(``T[n+1] = Tt + (T[n] - Tt) exp(-dt / (RT CT))``, ``Tt = Ta[n] + RT Ps[n]``).
Non-uniform time steps are handled exactly the same way.

The solve is one compiled pass over the samples (:mod:`cyclerkit.cell._kernel`),
the same loop as the power- and voltage-driven simulators.

References
----------
METHOD.md §2; the paper's eqs. 6-8.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import DataError
from .model import CellModel


@dataclass
class SimulationResult:
    """Output of :func:`simulate` (cyclerkit sign: current > 0 charges).

    Attributes
    ----------
    time_s, current_A, voltage_V, soc, temperature_C : ndarray (N,)
        Terminal voltage V, SOC (fraction, not clamped), cell temperature
        degC, at each sample.
    v_rc_V : ndarray (n_rc, N)
        RC pair voltages at each sample, discharge-positive (the paper's Vk:
        the terminal voltage is ``ocv - sum(v_rc) + current*R0``).
    hysteresis_state : ndarray (N,)
        Hysteresis state h (-1 discharge branch .. +1 charge branch).
    thermal_iterations : int
        Passes over the record (1: the per-sample solve needs no fixed point).
    model : CellModel or None
        The model simulated (with *hysteresis*: whether its OCV branches were
        used); what :attr:`ocv_V`, :attr:`r0_ohm` and :attr:`heat_W` are
        evaluated with.
    ocv_V, r0_ohm, heat_W : ndarray (N,) (properties)
        OCV used at each sample (hysteresis branch included), series
        resistance (current dependence included) and heat generation Ps, W.
        They are functions of the states above (:func:`derived`), computed on
        first access and kept: the solve does not store them (three more
        outputs cost ~15 % of its time, 24 MB per 1e6 samples, for values
        most callers never read).
    """

    time_s: np.ndarray
    current_A: np.ndarray
    voltage_V: np.ndarray
    soc: np.ndarray
    temperature_C: np.ndarray
    v_rc_V: np.ndarray
    hysteresis_state: np.ndarray
    thermal_iterations: int = 0
    model: CellModel | None = field(default=None, repr=False, compare=False)
    hysteresis: bool = True
    _derived: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def _get(self, name: str) -> np.ndarray:
        if not self._derived:
            if self.model is None:
                raise DataError(f"{name} needs the model the result was simulated with (SimulationResult.model)")
            self._derived.update(derived(self.model, self.soc, self.temperature_C, self.hysteresis_state,
                                         self.current_A, self.v_rc_V, hysteresis=self.hysteresis))
        return self._derived[name]

    @property
    def ocv_V(self) -> np.ndarray:
        """OCV used at each sample, V (hysteresis branch included)."""
        return self._get("ocv_V")

    @property
    def r0_ohm(self) -> np.ndarray:
        """Series resistance used at each sample, ohm (current dependence included)."""
        return self._get("r0_ohm")

    @property
    def heat_W(self) -> np.ndarray:
        """Heat generation Ps = I^2 R0 + sum Vk^2 / Rk at each sample, W."""
        return self._get("heat_W")

    def to_frame(self):
        """The run as a canonical cyclerkit DataFrame (``test_time_second``,
        ``voltage_volt``, ``current_ampere``, ``surface_temperature_celsius``)
        plus ``soc``, ``ocv_volt``, ``heat_watt`` and ``v_rc{k}_volt``."""
        import pandas as pd

        cols = {"test_time_second": self.time_s, "voltage_volt": self.voltage_V,
                "current_ampere": self.current_A, "surface_temperature_celsius": self.temperature_C,
                "soc": self.soc, "ocv_volt": self.ocv_V, "heat_watt": self.heat_W}
        for k in range(self.v_rc_V.shape[0]):
            cols[f"v_rc{k + 1}_volt"] = self.v_rc_V[k]
        return pd.DataFrame(cols)

    def final_state(self) -> dict[str, Any]:
        """State at the last sample, as keyword arguments for a following
        :func:`simulate` call that starts at that same instant."""
        return {"soc0": float(self.soc[-1]), "temperature0_C": float(self.temperature_C[-1]),
                "v_rc0_V": self.v_rc_V[:, -1].copy(), "hysteresis0": float(self.hysteresis_state[-1])}


def derived(model: CellModel, soc, temperature_C, h, current_A, v_rc_V, *, hysteresis: bool = True
            ) -> dict[str, np.ndarray]:
    """The OCV (V), R0 (ohm) and heat Ps (W) the simulators use at each
    sample, from the states there (vectorised :meth:`CellModel.lookup`, the
    same brackets and weights as the per-sample solve, equal to rounding).

    Parameters
    ----------
    soc, temperature_C, h, current_A : array (N,)
        SOC (fraction), cell temperature (degC), hysteresis state, current (A).
    v_rc_V : array (n_rc, N)
        RC voltages, V (discharge-positive).
    hysteresis : bool
        Whether the OCV branches are used (False: the mean OCV).

    Returns
    -------
    dict
        ``ocv_V``, ``r0_ohm``, ``heat_W``, each (N,).
    """
    i = np.asarray(current_A, dtype=float)
    p = model.lookup(soc, temperature_C, current_A=i if model.current_dependence else None)
    ocv = np.array(p["ocv_V"], dtype=float, copy=True).reshape(i.shape)
    if hysteresis and model.has_hysteresis:
        h = np.asarray(h, dtype=float)
        up, down = h > 0.0, h < 0.0
        ocv[up] += h[up] * (p["ocv_charge_V"][up] - ocv[up])
        ocv[down] += h[down] * (ocv[down] - p["ocv_discharge_V"][down])
    r0 = p["r0_ohm"]
    heat = i * i * r0
    for k in range(model.n_rc):
        heat = heat + v_rc_V[k] * v_rc_V[k] / p[f"r{k + 1}_ohm"]
    return {"ocv_V": ocv, "r0_ohm": r0, "heat_W": heat}


def _as_series(x, n: int, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        return np.full(n, float(a))
    if a.shape != (n,):
        raise DataError(f"{name} must be a scalar or have the same length as time_s ({n}), got shape {a.shape}")
    return a


def _ambient(ambient_C, n: int) -> np.ndarray:
    """The ambient as the kernel takes it: one value (a scalar: no array of
    n copies to write and read) or n values, degC."""
    a = np.asarray(ambient_C, dtype=float)
    return a.reshape(1) if a.ndim == 0 else _as_series(a, n, "ambient_C")


def _check_time(time_s, current, name="current_A") -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(time_s, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise DataError("time_s must be a non-empty 1-D array")
    i = _as_series(current, t.size, name)
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(i))):
        raise DataError(f"time_s and {name} must be finite (NaN/inf found)")
    back = t[1:] < t[:-1]
    if back.any():
        k = int(np.flatnonzero(back)[0])
        raise DataError(f"time_s must be non-decreasing (goes back at sample {k + 1}: {t[k]} -> {t[k + 1]} s)")
    return t, i


def _run(model: CellModel, mode: str, t: np.ndarray, x: np.ndarray, ta: np.ndarray, *, soc0: float, T0: float,
         v0: np.ndarray, hysteresis0: float, thermal: bool, hysteresis: bool, temperature0_C: float | None,
         **limits: float) -> dict[str, np.ndarray]:
    """The compiled per-sample solve in *mode* (``"CURRENT"``, ``"POWER"``,
    ``"VOLTAGE"``); numba is imported on the first call.  Without a thermal
    model the cell follows the ambient unless a start temperature is given.
    *ta*: the ambient per sample or one value (:func:`_ambient`)."""
    from . import _kernel

    thermal_on = bool(thermal) and not model.isothermal
    return _kernel.run(model, getattr(_kernel, mode), t, x, ta, soc0=soc0, T0=T0, h0=float(hysteresis0), v0=v0,
                       use_h=bool(hysteresis) and model.has_hysteresis, thermal_on=thermal_on,
                       follow_ambient=not thermal_on and temperature0_C is None, **limits)


def simulate(model: CellModel, time_s, current_A, *, soc0: float, temperature0_C: float | None = None,
             ambient_C=25.0, thermal: bool = True, hysteresis: bool = True, v_rc0_V=None,
             hysteresis0: float = 0.0, max_thermal_iterations: int = 12,
             thermal_tol_K: float = 1e-3, chunk_size: int = 0) -> SimulationResult:
    """Simulate the cell's terminal voltage for a current profile.

    One compiled pass over the samples: at every sample the parameters are
    looked up at the actual SOC, temperature (and current, for a model with
    current-dependent resistances), and the states are carried forward
    (module docstring).  The electro-thermal coupling (resistances depend
    on T, heat on the resistances) is therefore exact, not iterated.

    Parameters
    ----------
    model : CellModel
    time_s : array (N,)
        Sample times, s, non-decreasing, any spacing.
    current_A : array (N,) or scalar
        Cell current, A, > 0 charges (zero-order hold forward: sample n's
        current flows over [t_n, t_n+1)).
    soc0 : float
        SOC at sample 0 (fraction).
    temperature0_C : float, optional
        Cell temperature at sample 0 (default: ambient at sample 0).
    ambient_C : float or array (N,)
        Ambient temperature, degC.
    thermal : bool
        Evolve the cell temperature with the lumped model (needs the model's
        CT and RT).  Otherwise the cell stays at *temperature0_C* when given,
        else follows *ambient_C*.
    hysteresis : bool
        Use the charge/discharge OCV branches (:mod:`cyclerkit.cell.model`);
        False uses the mean OCV.
    v_rc0_V : array (n_rc,), optional
        Initial RC voltages (discharge-positive), default relaxed (0).
    hysteresis0 : float
        Initial hysteresis state (-1 discharge branch, 0 mean, +1 charge).
    max_thermal_iterations, thermal_tol_K
        Accepted for compatibility with the former whole-trajectory solver;
        the per-sample solve has no fixed point to control.
    chunk_size : int
        When > 0, records longer than this are simulated in consecutive
        chunks with the state carried over (exact, since the model is
        causal); 0 (default) simulates in one pass.

    Returns
    -------
    SimulationResult
    """
    t, cur = _check_time(time_s, current_A)
    n = t.size
    nrc = model.n_rc
    ta = _ambient(ambient_C, n)
    if chunk_size and n > max(int(chunk_size), 2):
        return _simulate_chunked(model, t, cur, ta, int(chunk_size), soc0=soc0, temperature0_C=temperature0_C,
                                 thermal=thermal, hysteresis=hysteresis, v_rc0_V=v_rc0_V,
                                 hysteresis0=hysteresis0)
    T0 = float(ta[0] if temperature0_C is None else temperature0_C)
    v0 = np.zeros(nrc) if v_rc0_V is None else np.asarray(v_rc0_V, dtype=float).reshape(-1)
    if v0.size != nrc:
        raise DataError(f"v_rc0_V must have {nrc} values (one per RC pair), got {v0.size}")
    out = _run(model, "CURRENT", t, cur, ta, soc0=soc0, T0=T0, v0=v0, hysteresis0=hysteresis0, thermal=thermal,
               hysteresis=hysteresis, temperature0_C=temperature0_C)
    return SimulationResult(time_s=t, current_A=cur, voltage_V=out["voltage"], soc=out["soc"],
                            temperature_C=out["temperature"], v_rc_V=out["v_rc"], hysteresis_state=out["h"],
                            thermal_iterations=1, model=model, hysteresis=bool(hysteresis))


def _simulate_chunked(model, t, cur, ta, chunk, *, soc0, temperature0_C, thermal, hysteresis, v_rc0_V,
                      hysteresis0) -> SimulationResult:
    """:func:`simulate` over consecutive chunks sharing one boundary sample."""
    n = t.size
    keep_t = (bool(thermal) and not model.isothermal) or temperature0_C is not None
    state = {"soc0": soc0, "temperature0_C": temperature0_C, "v_rc0_V": v_rc0_V, "hysteresis0": hysteresis0}
    parts = []
    a = 0
    while True:
        b = min(a + chunk, n)
        r = simulate(model, t[a:b], cur[a:b], ambient_C=ta[0] if ta.size == 1 else ta[a:b], thermal=thermal,
                     hysteresis=hysteresis, **state)
        parts.append((r, 0 if a == 0 else 1))
        if b == n:
            break
        state = r.final_state()
        if not keep_t:
            state["temperature0_C"] = None
        a = b - 1
    names = ("time_s", "current_A", "voltage_V", "soc", "temperature_C", "hysteresis_state")
    cat = {k: np.concatenate([getattr(r, k)[d:] for r, d in parts]) for k in names}
    cat["v_rc_V"] = np.concatenate([r.v_rc_V[:, d:] for r, d in parts], axis=1)
    return SimulationResult(**cat, thermal_iterations=1, model=model, hysteresis=bool(hysteresis))

