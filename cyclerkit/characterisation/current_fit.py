"""Current factors fitted by simulating the table model on each pulse set.

:func:`.current.current_dependence` measures a current factor as the ratio of
a C-rate class's fitted resistance to the lowest class's at the same level.
That ratio is taken between two *set fits*, each with its own time constants,
OCV path and decomposition, while the model that is validated (and written to
``parameters.json``) is the *table* model: the lowest class's values
interpolated along SOC and temperature, with the factors on top.  On the
Panasonic 18650PF the 4C / 6C sets then carried most of the validation error
(75 % at 0 and 10 degC).

:func:`fit_set_factors` closes that gap: with the tables fixed it fits, for
every validated pulse set (:func:`.validation.pulse_sets`) whose pulse is above
the reference class, the factors of R0, R1 .. Rn and tau1 .. taun (log-space,
bounded to ``[1 / FACTOR_BOUND, FACTOR_BOUND]``) by
:func:`scipy.optimize.least_squares` on the voltage of that set simulated by the
model exactly as the validation simulates it (same start, thermal model, step-
edge current rule).  What is fitted is what is validated.  The per-set factors
replace the ratio factors of :class:`.current.CurrentDependence` along SOC
(``by_soc``), without the running median of the ratio factors (``fitted``).

A record without multi-C-rate pulses never reaches this module, so it costs
nothing there.
"""
from __future__ import annotations

import dataclasses
import functools

import numpy as np

from ..errors import CyclerkitError
from .analysis import TestAnalysis
from .current import CLASS_RATIO, CurrentDependence, _class_of, elements, level_of_step

#: Bound of a fitted factor (and of its inverse).
FACTOR_BOUND = 5.0

#: Sets per class below which the ratio factors are kept.
MIN_SETS = 3

#: Weight (per unit of ln factor, in mV per sqrt(sample)) pulling a factor towards 1 where the
#: set does not determine it (a time-constant factor of a pair that the pulse barely excites).
PRIOR_MV = 0.1


@dataclasses.dataclass
class SetFactorFit:
    """Factors fitted on one pulse set: *soc* is the mean SOC of its pulse (fraction), *c_rate*
    the pulse's (1/h), *cls* its class in the test's C-rate classes, *factor* per element."""

    soc: float
    c_rate: float
    cls: int
    level: int
    factor: dict[str, float]
    rmse_before_mV: float
    rmse_after_mV: float
    n_samples: int


def _set_model(model, elements_: list[str], c_lo: float, c_from: float, x: np.ndarray):
    """*model* with the factors ``exp(x)`` on *elements_* from C-rate *c_lo* up (1 at *c_from*
    and below; the rest of the set, at zero current, keeps the tables' values)."""
    axis = np.array([c_from, c_lo])
    cd = {e: (axis, np.array([1.0, float(np.exp(v))])) for e, v in zip(elements_, x)}
    return dataclasses.replace(model, current_dependence=cd)


def _residual(x: np.ndarray, *, model, els: list[str], c_lo: float, c_from: float, samples: tuple,
              kw: dict, meas: np.ndarray, ok: np.ndarray, w_prior: float) -> np.ndarray:
    """Model minus measured voltage (mV) of one set with the factors ``exp(x)``, and the prior
    terms ``w_prior * x``."""
    from ..cell import ecm
    tt, ii, orig = samples
    m = _set_model(model, els, c_lo, c_from, x)
    e = (ecm.simulate(m, tt, ii, **kw).voltage_V[orig][ok] - meas) * 1e3
    return np.concatenate((np.nan_to_num(e, nan=1e3), w_prior * x))


def fit_set_factors(result, test: TestAnalysis, cd: CurrentDependence, *, max_nfev: int = 20,
                    reference: bool = True) -> list[SetFactorFit]:
    """Per validated pulse set of *test* above the reference class (and, with *reference*, at
    it: a factor from zero current on the tables' values), the current factors that make
    *result*'s table model follow it (module docstring).  Empty where *result* has no model."""
    from scipy.optimize import least_squares

    from .validation import edge_samples, pulse_sets, record_arrays
    model = getattr(result, "model", None)
    if model is None or test.steps is None or test.soc is None:
        return []
    n_rc = model.n_rc
    els = elements(n_rc)
    time, cur, v, Tm = record_arrays(test)
    use_thermal = bool(result.thermal.identifiable) and Tm is not None
    ps = test.ocv_points["soc"].to_numpy(float) if test.ocv_points is not None and len(test.ocv_points) else None
    lo = np.nanmin(ps) if ps is not None else -np.inf
    hi = np.nanmax(ps) if ps is not None else np.inf
    lev = level_of_step(test.steps)
    starts = test.steps["start_row"].to_numpy(int)
    cap = float(model.capacity_Ah)
    c_ref = float(cd.c_rate[0])
    out: list[SetFactorFit] = []
    for a, b in pulse_sets(test.steps):
        if not (lo - 1e-6 <= test.soc[a] <= hi + 1e-6 and lo - 1e-6 <= test.soc[b - 1] <= hi + 1e-6):
            continue
        c = np.abs(cur[a:b]) / cap
        loaded = c > c_ref / CLASS_RATIO
        if not loaded.any():
            continue
        cls_s = _class_of(c[loaded], cd.c_rate)
        above = np.unique(cls_s[cls_s > 0])
        # one class above the reference per set (one pulse per set and level: the Panasonic HPPC);
        # a set that pulses at two classes (a discharge and a charge pulse) keeps the ratio factors
        if above.size > 1 or (not above.size and not reference):
            continue
        if above.size:
            sel, cls, c_from = c[loaded][cls_s > 0], int(above[0]), c_ref
        else:
            # a set at the reference class: its factor is on the tables' values, from zero current
            sel, cls, c_from = c[loaded], 0, 0.0
        c_pulse = float(np.median(sel))
        # every sample of the pulse at the fitted factor (the current wobbles by ~0.1 %), the
        # reference class's samples (a SOC move) at 1
        c_lo = max(float(np.percentile(sel, 2)) * 0.98, c_from * 1.01, 1e-6)
        ta = test.temperature_C
        t0 = float(Tm[a]) if Tm is not None and np.isfinite(Tm[a]) else ta
        kw = {"soc0": float(test.soc[a]), "temperature0_C": t0, "ambient_C": ta, "thermal": use_thermal}
        meas = v[a:b]
        ok = np.isfinite(meas)
        n = int(ok.sum())
        if n < 20:
            continue
        # the samples :func:`.validation.simulate_rows` simulates, once per set
        tt, ii, orig = edge_samples(time[a:b], cur[a:b], starts - a)
        resid = functools.partial(_residual, model=model, els=els, c_lo=c_lo, c_from=c_from,
                                  samples=(tt, ii, orig), kw=kw, meas=meas[ok], ok=ok,
                                  w_prior=PRIOR_MV * np.sqrt(n))

        x0 = np.zeros(len(els))
        # the ratio factors as the start where they exist (at this SOC: the model's own lookup)
        look0 = model.lookup(float(test.soc[a]), ta)
        look1 = model.lookup(float(test.soc[a]), ta, current_A=-c_pulse * cap)
        for j, e in enumerate(els):
            key = f"{e}_ohm" if e.startswith("r") else f"{e}_s"
            with np.errstate(divide="ignore", invalid="ignore"):
                r = float(look1[key] / look0[key])
            if np.isfinite(r) and r > 0:
                x0[j] = np.clip(np.log(r), -np.log(FACTOR_BOUND) * 0.99, np.log(FACTOR_BOUND) * 0.99)
        bound = np.log(FACTOR_BOUND)
        try:
            r_before = resid(x0)[:n]
            sol = least_squares(resid, x0, bounds=(-bound, bound), method="trf", x_scale=0.3,
                                diff_step=1e-3, max_nfev=max_nfev)
        except (CyclerkitError, ValueError, np.linalg.LinAlgError):
            # a set the model cannot simulate keeps the ratio factors' neighbours
            continue
        r_after = sol.fun[:n]
        rb, ra = float(np.sqrt(np.mean(r_before ** 2))), float(np.sqrt(np.mean(r_after ** 2)))
        k_step = int(np.searchsorted(starts, a, side="right") - 1)
        # the SOC the factor acts at: the pulse's (the rest after it is at zero current, factor 1)
        soc_pulse = float(np.nanmean(test.soc[a:b][loaded][cls_s == cls]))
        out.append(SetFactorFit(soc_pulse, c_pulse, cls, int(lev[max(k_step, 0)]),
                                {e: float(np.exp(x)) for e, x in zip(els, sol.x)}, rb, ra, n))
    return out


def apply_set_factors(cd: CurrentDependence, fits: list[SetFactorFit]) -> bool:
    """Put the per-set factors *fits* into *cd* (in place): per element and class the SOC of each
    set and its factor (``by_soc``), the class's median (``factor``); ``cd.fitted`` set.  False
    (and *cd* untouched) where no set was fitted."""
    if not fits:
        return False
    # every class with a ratio factor must be fitted at enough levels, else the ratios stay
    measured = {c for f in cd.factor.values() for c in np.flatnonzero(np.isfinite(f)) if c}
    counts = {c: sum(1 for x in fits if x.cls == c) for c in measured}
    if not measured or min(counts.values()) < MIN_SETS:
        return False
    els = sorted({e for f in fits for e in f.factor}, key=lambda e: (e.startswith("tau"), e))
    ncls = cd.c_rate.size
    for e in els:
        f = np.full(ncls, np.nan)
        f[0] = 1.0
        n = np.zeros(ncls, int)
        mad = np.full(ncls, np.nan)
        per = []
        for c in range(ncls):
            g = [x for x in fits if x.cls == c and e in x.factor]
            sv = np.array([x.soc for x in g], float)
            rv = np.array([x.factor[e] for x in g], float)
            per.append((sv, rv))
            if c and rv.size:
                f[c] = float(np.median(rv))
                n[c] = rv.size
                mad[c] = float(np.median(np.abs(rv - f[c])))
        if per[0][0].size < MIN_SETS:
            per[0] = (np.zeros(0), np.zeros(0))
        cd.factor[e], cd.n_levels[e], cd.spread[e], cd.by_soc[e] = f, n, mad, per
    cd.fitted = True
    cd.zero_axis = any(cd.by_soc[e][0][0].size for e in els)
    return True
