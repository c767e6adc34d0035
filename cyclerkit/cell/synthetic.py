"""Known-truth synthetic test data: reference cells and cycler test procedures.

:func:`reference_cell` (from :mod:`.reference`, re-exported here) builds a
:class:`~cyclerkit.cell.model.CellModel` with realistic SOC- and
temperature-dependent tables (OCV with hysteresis, R0, 2-RC, Arrhenius
resistances, lumped thermal).  The procedure generators
(:func:`paper_pulse_rest_test`, :func:`hppc_test`, :func:`gitt_test`,
:func:`capacity_test`) run a cycler-like step program on that model with
:func:`cyclerkit.cell.simulate.simulate` (CC and rest steps) and
:func:`cyclerkit.cell.driven.simulate_voltage` (CV steps), and return a canonical
cyclerkit DataFrame (BDF columns, ``current_ampere > 0`` charges) logged like
a real cycler:

* fast sampling after every current edge (``fast_dt_s`` for
  ``fast_window_s``), then ``active_dt_s`` under current and ``rest_dt_s`` in
  rests;
* the last sample of every step is logged (the step-end record, e.g. at the
  voltage limit); the first record of the next step comes ``fast_dt_s`` after
  the edge, as on real cyclers (so R0 from the first loaded sample includes
  ``fast_dt_s`` of RC response, like real data);
* Gaussian noise and ADC quantisation on voltage, current and temperature
  (seeded :class:`numpy.random.Generator`).

Voltage limits end CC steps at the exact crossing time (the cycler checks
limits much faster than it logs).  ``charging_capacity_ah`` and
``discharging_capacity_ah`` are cumulative over the whole test, from the true
(noise-free) current.  :func:`truth_table` returns the true parameters to
compare characterisation results with.

The ground truth is the model itself, i.e. the piecewise-linear
interpolation of its tables, evaluated by :meth:`CellModel.lookup`.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pandas as pd

from ..errors import ConfigError
from ..schema import canonical_order
from .driven import simulate_voltage
from .model import CellModel
from .reference import reference_cell, truth_table
from .simulate import simulate

__all__ = [
    "CyclerRun",
    "LoggingConfig",
    "at_temperatures",
    "capacity_test",
    "gitt_test",
    "hppc_test",
    "paper_pulse_rest_test",
    "reference_cell",
    "truth_table",
]


# ---------------------------------------------------------------------------
# cycler emulation
# ---------------------------------------------------------------------------

@dataclass
class LoggingConfig:
    """How the emulated cycler logs (and how noisy its channels are).

    Attributes
    ----------
    fast_dt_s, fast_window_s : float
        Sampling interval right after each current edge, and for how long.
    active_dt_s, rest_dt_s : float
        Sampling interval under current / at rest afterwards.
    voltage_noise_V, current_noise_A, temperature_noise_C : float
        Gaussian noise standard deviations.
    voltage_resolution_V, current_resolution_A, temperature_resolution_C : float
        ADC quantisation steps (0 disables).
    seed : int or None
        Seed of the noise generator (None: fresh entropy).
    """

    fast_dt_s: float = 0.1
    fast_window_s: float = 10.0
    active_dt_s: float = 1.0
    rest_dt_s: float = 10.0
    voltage_noise_V: float = 0.3e-3
    current_noise_A: float = 1e-3
    temperature_noise_C: float = 0.05
    voltage_resolution_V: float = 1e-4
    current_resolution_A: float = 1e-3
    temperature_resolution_C: float = 0.01
    seed: int | None = 0

    @classmethod
    def noiseless(cls, **kw) -> LoggingConfig:
        """Same sampling, no noise and no quantisation."""
        base = dict(voltage_noise_V=0.0, current_noise_A=0.0, temperature_noise_C=0.0,
                    voltage_resolution_V=0.0, current_resolution_A=0.0, temperature_resolution_C=0.0)
        base.update(kw)
        return cls(**base)


def _step_grid(duration_s: float, slow_dt_s: float, log: LoggingConfig) -> np.ndarray:
    """Sample times 0..duration (both included) relative to the step start."""
    d = float(duration_s)
    fw = min(log.fast_window_s, d)
    parts = [np.arange(0.0, fw, log.fast_dt_s)] if log.fast_dt_s > 0 and fw > 0 else [np.zeros(1)]
    if d > fw:
        parts.append(np.arange(fw, d, slow_dt_s))
    parts.append([d])
    g = np.concatenate(parts)
    g = np.unique(np.round(g, 9))
    return g


class CyclerRun:
    """Step-by-step emulation of a cycler program on a :class:`CellModel`.

    Steps append to an internal record; :meth:`frame` returns the logged
    (noisy) canonical DataFrame.  State (SOC, RC voltages, hysteresis,
    temperature) carries over exactly between steps.

    Parameters
    ----------
    cell : CellModel
    temperature_C : float
        Chamber (ambient) temperature; the cell starts at it.
    soc0 : float
        Initial SOC (fraction); the cell starts relaxed.
    logging : LoggingConfig, optional
    hysteresis0 : float
        Initial hysteresis state (-1 discharge .. +1 charge branch).
    """

    def __init__(self, cell: CellModel, temperature_C: float = 25.0, *, soc0: float = 0.5,
                 logging: LoggingConfig | None = None, hysteresis0: float = -1.0) -> None:
        self.cell = cell
        self.ambient_C = float(temperature_C)
        self.log = logging or LoggingConfig()
        self.t = 0.0
        self.state: dict[str, Any] = {"soc0": float(soc0), "temperature0_C": self.ambient_C,
                                      "v_rc0_V": np.zeros(cell.n_rc), "hysteresis0": float(hysteresis0)}
        self.step_count = 0
        self.cycle = 1
        self._chunks: list[dict[str, np.ndarray]] = []

    # ------------------------------------------------------------ internals
    @property
    def soc(self) -> float:
        """Current true SOC."""
        return self.state["soc0"]

    def _append(self, t_rel, res_t, cur, volt, soc, temp, step_id, step_type) -> None:
        first = not self._chunks
        sl = slice(0, None) if first else slice(1, None)   # first record fast_dt after the edge
        n = len(t_rel[sl])
        if n == 0:
            return
        self._chunks.append({
            "t": res_t[sl], "i": cur[sl], "v": volt[sl], "soc": soc[sl], "T": temp[sl],
            "step_id": np.full(n, step_id, dtype=np.int64),
            "step_count": np.full(n, self.step_count, dtype=np.int64),
            "cycle": np.full(n, self.cycle, dtype=np.int64),
            "type": np.full(n, step_type, dtype=object),
        })

    def _sim(self, rel, current_A):
        return simulate(self.cell, self.t + rel, np.full(rel.size, float(current_A)),
                        ambient_C=self.ambient_C, **self.state)

    def _finish(self, rel, res, current_A, step_id, step_type, cur=None):
        n = rel.size
        cur = np.full(n, float(current_A)) if cur is None else cur
        self._append(rel, res.time_s, cur, res.voltage_V, res.soc, res.temperature_C, step_id, step_type)
        self.state = res.final_state()
        self.t = float(res.time_s[-1])

    # --------------------------------------------------------------- steps
    def rest(self, duration_s: float, *, step_id: int) -> str:
        """Open-circuit rest; returns the end reason ``"time"``."""
        self.step_count += 1
        rel = _step_grid(duration_s, self.log.rest_dt_s, self.log)
        res = self._sim(rel, 0.0)
        self._finish(rel, res, 0.0, step_id, "REST")
        return "time"

    def cc(self, current_A: float, *, step_id: int, duration_s: float | None = None,
           capacity_Ah: float | None = None, v_limit_V: float | None = None) -> str:
        """Constant-current step (> 0 charges) ending on time, charge
        throughput or a voltage limit (at the interpolated crossing time).

        Returns
        -------
        str
            ``"time"``, ``"capacity"`` or ``"voltage"``.
        """
        if current_A == 0:
            raise ConfigError("cc step needs a non-zero current (use rest)")
        self.step_count += 1
        step_type = "CC_CHG" if current_A > 0 else "CC_DCH"
        reason = "time"
        d = math.inf if duration_s is None else float(duration_s)
        if capacity_Ah is not None:
            dc = float(capacity_Ah) / abs(current_A) * 3600.0
            if dc < d:
                d, reason = dc, "capacity"
        if not math.isfinite(d):
            # voltage-terminated only: bound by a full capacity's worth plus margin
            d = 1.5 * self.cell.capacity_Ah / abs(current_A) * 3600.0
        rel = _step_grid(d, self.log.active_dt_s, self.log)
        res = self._sim(rel, current_A)
        if v_limit_V is not None:
            v = res.voltage_V
            hit = v <= v_limit_V if current_A < 0 else v >= v_limit_V
            if hit.any():
                k = int(np.argmax(hit))
                if k == 0:
                    t_cut = rel[1] if rel.size > 1 else rel[0]
                else:
                    f = (v_limit_V - v[k - 1]) / (v[k] - v[k - 1])
                    t_cut = rel[k - 1] + min(max(f, 0.0), 1.0) * (rel[k] - rel[k - 1])
                rel = np.append(rel[rel < t_cut - 1e-9], t_cut)
                if rel.size == 1:
                    rel = np.array([0.0, t_cut])
                res = self._sim(rel, current_A)
                reason = "voltage"
        self._finish(rel, res, current_A, step_id, step_type)
        return reason

    def cv(self, voltage_V: float, *, step_id: int, current_limit_A: float, cutoff_A: float,
           max_duration_s: float = 4 * 3600.0, chunk_s: float = 900.0) -> str:
        """Constant-voltage step (charge if the limit current is > 0) ending
        when |I| falls to *cutoff_A* or after *max_duration_s*.

        Returns ``"current"`` or ``"time"``.
        """
        self.step_count += 1
        charge = current_limit_A > 0
        step_type = "CV_CHG" if charge else "CV_DCH"
        lo, hi = (0.0, current_limit_A) if charge else (current_limit_A, 0.0)
        elapsed = 0.0
        first = True
        reason = "time"
        while elapsed < max_duration_s - 1e-9:
            span = min(chunk_s, max_duration_s - elapsed)
            if first:
                rel = _step_grid(span, self.log.active_dt_s, self.log)
            else:
                rel = np.arange(0.0, span, self.log.active_dt_s)
                rel = np.append(rel, span) if rel[-1] < span - 1e-9 else rel
            res = simulate_voltage(self.cell, self.t + rel, voltage_V, ambient_C=self.ambient_C,
                                   current_limit_A=hi, min_current_A=lo, **self.state)
            cur = res.current_A
            done = np.abs(cur) <= cutoff_A
            if done.any():
                k = max(int(np.argmax(done)), 1)
                sl = slice(0, k + 1)
                res = _slice_result(res, sl)
                rel = rel[sl]
                reason = "current"
            # sample 0 is the edge (first chunk) or duplicates the previous
            # chunk's last record (continuation): _append drops it either way
            self._append(rel, res.time_s, res.current_A, res.voltage_V, res.soc, res.temperature_C,
                         step_id, step_type)
            self.state = res.final_state()
            self.t = float(res.time_s[-1])
            elapsed += float(rel[-1])
            first = False
            if reason == "current":
                break
        return reason

    def cccv_charge(self, current_A: float, *, step_id: int, cutoff_A: float,
                    v_max_V: float | None = None) -> None:
        """CC charge to ``v_max_V`` then CV until the current falls to *cutoff_A*
        (two steps, ids ``step_id`` and ``step_id + 1``)."""
        vmax = self.cell.v_max_V if v_max_V is None else v_max_V
        if vmax is None:
            raise ConfigError("a CC-CV charge needs v_max_V (the cell model has no voltage limits)")
        self.cc(abs(current_A), step_id=step_id, v_limit_V=vmax)
        self.cv(vmax, step_id=step_id + 1, current_limit_A=abs(current_A), cutoff_A=cutoff_A)

    # --------------------------------------------------------------- output
    def frame(self) -> pd.DataFrame:
        """The logged record as a canonical cyclerkit DataFrame (noise and
        quantisation applied; capacities from the true current)."""
        if not self._chunks:
            raise ConfigError("no steps were run")
        cat = {k: np.concatenate([c[k] for c in self._chunks]) for k in self._chunks[0]}
        t, i = cat["t"], cat["i"]
        sc = cat["step_count"]
        # step time from the step's edge (the previous step's end record)
        first = np.flatnonzero(np.concatenate(([True], sc[1:] != sc[:-1])))
        edge = np.where(first > 0, t[np.maximum(first - 1, 0)], t[0])
        step_time = t - np.repeat(edge, np.diff(np.append(first, t.size)))
        dt = np.diff(t)
        dq = i[:-1] * dt / 3600.0
        chg = np.concatenate([[0.0], np.cumsum(np.where(dq > 0, dq, 0.0))])
        dch = np.concatenate([[0.0], np.cumsum(np.where(dq < 0, -dq, 0.0))])
        log = self.log
        rng = np.random.default_rng(log.seed)

        def meas(x, sigma, res):
            y = x + rng.normal(0.0, sigma, x.size) if sigma > 0 else x.copy()
            return np.round(y / res) * res if res > 0 else y

        df = pd.DataFrame({
            "test_time_second": t,
            "voltage_volt": meas(cat["v"], log.voltage_noise_V, log.voltage_resolution_V),
            "current_ampere": meas(i, log.current_noise_A, log.current_resolution_A),
            "step_count": cat["step_count"],
            "step_id": cat["step_id"],
            "cycle_count": cat["cycle"],
            "step_type": pd.Categorical(cat["type"].astype(str)),
            "step_time_second": step_time,
            "ambient_temperature_celsius": np.full(t.size, self.ambient_C),
            "surface_temperature_celsius": meas(cat["T"], log.temperature_noise_C,
                                                log.temperature_resolution_C),
            "charging_capacity_ah": chg,
            "discharging_capacity_ah": dch,
        })
        df = canonical_order(df)
        df.attrs["synthetic"] = {"cell": self.cell.name, "capacity_Ah": self.cell.capacity_Ah,
                                 "ambient_C": self.ambient_C, "true_soc_start": float(cat["soc"][0]),
                                 "true_soc_end": float(cat["soc"][-1])}
        return df

    def true_record(self) -> pd.DataFrame:
        """Noise-free record with the true SOC (for tests)."""
        cat = {k: np.concatenate([c[k] for c in self._chunks]) for k in self._chunks[0]}
        return pd.DataFrame({"test_time_second": cat["t"], "voltage_volt": cat["v"],
                             "current_ampere": cat["i"], "soc": cat["soc"],
                             "temperature_celsius": cat["T"], "step_count": cat["step_count"],
                             "step_id": cat["step_id"]})


def _slice_result(res, sl):
    kw = {}
    for f in ("time_s", "voltage_target_V", "current_A", "voltage_V", "soc", "temperature_C",
              "hysteresis_state", "current_limited"):
        kw[f] = getattr(res, f)[sl]
    kw["v_rc_V"] = res.v_rc_V[:, sl]
    return replace(res, **kw)


# ---------------------------------------------------------------------------
# procedures
# ---------------------------------------------------------------------------

def _nominal(cell: CellModel, nominal_capacity_Ah: float | None) -> float:
    return cell.capacity_Ah if nominal_capacity_Ah is None else float(nominal_capacity_Ah)


def _limits(cell: CellModel) -> tuple[float, float]:
    if cell.v_min_V is None or cell.v_max_V is None:
        raise ConfigError("the cell model needs v_min_V and v_max_V to run a cycler procedure")
    return cell.v_min_V, cell.v_max_V


def _stair_test(cell, temperature_C, *, c_rate, soc_step, rest_s, both_directions, soc0, charge_c_rate,
                cv_cutoff_c, initial_rest_s, logging, nominal_capacity_Ah, max_steps, return_run,
                final_cv=True):
    q = _nominal(cell, nominal_capacity_Ah)
    vmin, vmax = _limits(cell)
    run = CyclerRun(cell, temperature_C, soc0=soc0, logging=logging)
    run.cccv_charge(charge_c_rate * q, step_id=1, cutoff_A=cv_cutoff_c * q)
    run.rest(initial_rest_s, step_id=3)
    limit = max_steps or int(math.ceil(1.0 / soc_step)) + 3
    for _ in range(limit):
        reason = run.cc(-c_rate * q, step_id=4, capacity_Ah=soc_step * q, v_limit_V=vmin)
        run.rest(rest_s, step_id=5)
        if reason == "voltage":
            break
    if both_directions:
        for _ in range(limit):
            reason = run.cc(c_rate * q, step_id=6, capacity_Ah=soc_step * q, v_limit_V=vmax)
            if reason == "voltage" and final_cv:
                run.cv(vmax, step_id=8, current_limit_A=c_rate * q, cutoff_A=cv_cutoff_c * q)
            run.rest(rest_s, step_id=7)
            if reason == "voltage":
                break
    return run if return_run else run.frame()


def paper_pulse_rest_test(cell: CellModel, temperature_C: float = 25.0, *, c_rate: float = 0.5,
                          dod_step: float = 0.1, rest_s: float = 3600.0, both_directions: bool = True,
                          soc0: float = 0.5, charge_c_rate: float = 0.5, cv_cutoff_c: float = 0.02,
                          initial_rest_s: float | None = None, logging: LoggingConfig | None = None,
                          nominal_capacity_Ah: float | None = None, max_steps: int | None = None,
                          return_run: bool = False) -> pd.DataFrame:
    """The paper's characterisation test (METHOD.md §1).

    Program (step ids): 1 CC charge at ``charge_c_rate`` to v_max, 2 CV at
    v_max to ``cv_cutoff_c`` x C, 3 rest ``initial_rest_s`` (default
    *rest_s*); then repeat {4 CC discharge of ``dod_step`` x Q at *c_rate*
    (ends early at v_min), 5 rest *rest_s*} until a discharge ends on v_min;
    then, if *both_directions*, repeat {6 CC charge ``dod_step`` x Q, 7 rest}
    until a charge ends on v_max; that last charge is topped up by 8 CV at
    v_max to ``cv_cutoff_c`` x C before its rest, so the test ends full.
    Q is the nominal capacity (default the model's).

    Returns
    -------
    DataFrame
        Canonical cyclerkit record (or the :class:`CyclerRun` with
        ``return_run=True``).
    """
    return _stair_test(cell, temperature_C, c_rate=c_rate, soc_step=dod_step, rest_s=rest_s,
                       both_directions=both_directions, soc0=soc0, charge_c_rate=charge_c_rate,
                       cv_cutoff_c=cv_cutoff_c, initial_rest_s=rest_s if initial_rest_s is None else initial_rest_s,
                       logging=logging, nominal_capacity_Ah=nominal_capacity_Ah, max_steps=max_steps,
                       return_run=return_run)


def gitt_test(cell: CellModel, temperature_C: float = 25.0, *, c_rate: float = 0.1, soc_step: float = 0.05,
              rest_s: float = 3600.0, both_directions: bool = False, soc0: float = 0.5,
              charge_c_rate: float = 0.5, cv_cutoff_c: float = 0.02, logging: LoggingConfig | None = None,
              nominal_capacity_Ah: float | None = None, return_run: bool = False) -> pd.DataFrame:
    """GITT: CC-CV charge, rest, then small low-rate titration pulses
    (``soc_step`` of capacity at *c_rate*) each followed by a long rest,
    until v_min (and back up to v_max with *both_directions*).  Same step
    ids as :func:`paper_pulse_rest_test`."""
    return _stair_test(cell, temperature_C, c_rate=c_rate, soc_step=soc_step, rest_s=rest_s,
                       both_directions=both_directions, soc0=soc0, charge_c_rate=charge_c_rate,
                       cv_cutoff_c=cv_cutoff_c, initial_rest_s=rest_s, logging=logging,
                       nominal_capacity_Ah=nominal_capacity_Ah, max_steps=None, return_run=return_run)


def hppc_test(cell: CellModel, temperature_C: float = 25.0, *, pulse_s: float = 10.0, pulse_c: float = 1.0,
              charge_pulse_c: float = 0.75, rest_between_s: float = 40.0, soc_step: float = 0.1,
              rest_s: float = 3600.0, move_c: float = 0.5, pulse_at_full: bool = False, soc0: float = 0.5,
              charge_c_rate: float = 0.5, cv_cutoff_c: float = 0.02, logging: LoggingConfig | None = None,
              nominal_capacity_Ah: float | None = None, return_run: bool = False) -> pd.DataFrame:
    """Hybrid pulse power characterisation.

    Program (step ids): 1-2 CC-CV charge, 3 rest *rest_s*; then per SOC level
    {4 discharge pulse ``pulse_c`` x C for *pulse_s*, 5 rest
    *rest_between_s*, 6 charge pulse ``charge_pulse_c`` x C for *pulse_s*,
    7 rest *rest_between_s*, 8 discharge ``soc_step`` x Q at ``move_c``, 9
    rest *rest_s*}; pulses end early at the voltage limits.  The first pulse
    set is at full charge only with *pulse_at_full* (a charge pulse at 100 %
    would hit v_max at once); the test ends when a SOC move reaches v_min.
    """
    q = _nominal(cell, nominal_capacity_Ah)
    vmin, vmax = _limits(cell)
    run = CyclerRun(cell, temperature_C, soc0=soc0, logging=logging)
    run.cccv_charge(charge_c_rate * q, step_id=1, cutoff_A=cv_cutoff_c * q)
    run.rest(rest_s, step_id=3)
    first = True
    for _ in range(int(math.ceil(1.0 / soc_step)) + 3):
        if pulse_at_full or not first:
            run.cc(-pulse_c * q, step_id=4, duration_s=pulse_s, v_limit_V=vmin)
            run.rest(rest_between_s, step_id=5)
            run.cc(charge_pulse_c * q, step_id=6, duration_s=pulse_s, v_limit_V=vmax)
            run.rest(rest_between_s, step_id=7)
        first = False
        reason = run.cc(-move_c * q, step_id=8, capacity_Ah=soc_step * q, v_limit_V=vmin)
        run.rest(rest_s, step_id=9)
        if reason == "voltage":
            break
    return run if return_run else run.frame()


def capacity_test(cell: CellModel, temperature_C: float = 25.0, *, c_rate: float = 0.5,
                  charge_c_rate: float = 0.5, cv_cutoff_c: float = 0.02, rest_s: float = 1800.0,
                  recharge: bool = True, soc0: float = 0.5, logging: LoggingConfig | None = None,
                  nominal_capacity_Ah: float | None = None, return_run: bool = False) -> pd.DataFrame:
    """Capacity check: 1-2 CC-CV charge, 3 rest, 4 CC discharge at *c_rate*
    to v_min, 5 rest, and (with *recharge*) 6-7 CC-CV charge, 8 rest."""
    q = _nominal(cell, nominal_capacity_Ah)
    vmin, _ = _limits(cell)
    run = CyclerRun(cell, temperature_C, soc0=soc0, logging=logging)
    run.cccv_charge(charge_c_rate * q, step_id=1, cutoff_A=cv_cutoff_c * q)
    run.rest(rest_s, step_id=3)
    run.cc(-c_rate * q, step_id=4, v_limit_V=vmin)
    run.rest(rest_s, step_id=5)
    if recharge:
        run.cccv_charge(charge_c_rate * q, step_id=6, cutoff_A=cv_cutoff_c * q)
        run.rest(rest_s, step_id=8)
    return run if return_run else run.frame()


def at_temperatures(generator, cell: CellModel, temperatures_C: Sequence[float] = (0.0, 25.0, 45.0), *,
                    seed: int | None = 0, **kwargs) -> dict[float, pd.DataFrame]:
    """Run one procedure generator at several chamber temperatures.

    Each temperature gets its own noise seed (``seed + index``) so the files
    are independent but reproducible.

    Examples
    --------
    >>> cell = reference_cell("lfp", capacity_Ah=50.0)          # doctest: +SKIP
    >>> tests = at_temperatures(paper_pulse_rest_test, cell, (10, 25, 40))
    """
    out = {}
    base = kwargs.pop("logging", None) or LoggingConfig()
    for k, t in enumerate(temperatures_C):
        log = replace(base, seed=None if seed is None else seed + k)
        out[float(t)] = generator(cell, float(t), logging=log, **kwargs)
    return out
