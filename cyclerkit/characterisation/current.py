"""Current dependence of the resistances, from tests that pulse at several C-rates per SOC.

An HPPC that pulses at several currents at each SOC level (the Panasonic
18650PF: 0.5, 1, 2, 4 and 6 C) shows resistances that fall with the current
(charge transfer follows Butler-Volmer, ``eta = (R T / alpha F) asinh(I / 2
i0)``: its slope, the resistance, falls as ``|I|`` grows) and, at high
current, a slow pair that the short rests after the largest pulses no longer
resolve.  A linear ECM fitted to all of them at once follows none.

:func:`current_dependence` groups the fits of one test by *level* (the pulses
between two SOC moves) and by C-rate class, takes the pulses of the lowest
class as the table's values and, per element (R0 from the current edges, R1
.. Rn from the RC fits that identify them), the median over the levels of the
ratio of each class's value to the lowest class's at the same level: the
factor ``f(|I| / C)`` that :class:`cyclerkit.cell.model.CellModel` applies
(``current_dependence`` in ``parameters.json``, linear in C-rate, 1 at the
lowest class, clamped beyond the measured classes).  :func:`reference_only`
keeps the lowest class's points for the tables.

From the pulse-set fits the resistances are those of each set refitted with its
level's reference time constants (:func:`.pulse_sets._at_reference_tau`): the
free fits of a 1C and a 6C pulse split the over-potential into pairs each its
own way, so their R1 ratio is as much the decomposition as the current.  Time-
constant factors (``tau1`` .. ``taun``) are measured only from free fits (sets
without those refits): the model applies a time-constant factor while the
current flows and the reference value in the rest, where the set fits share one
time constant.  Pulses cut short at a voltage limit give no factor.

Those ratios are the start: where every measured class has single-class pulse
sets at three or more levels, :mod:`.current_fit` then fits the factors of every
element on each pulse set by simulating the table model itself (the reference
class's sets too, as a factor from zero current), and ``by_soc`` holds those
per-set factors (``fitted``; each set's value over the SOC span nearest it).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .analysis import TestAnalysis

#: Two C-rates within this ratio are one class.
CLASS_RATIO = 1.25


@dataclass
class CurrentDependence:
    """Current dependence found in one test.

    Attributes
    ----------
    c_rate : ndarray
        C-rate classes (|I| / capacity, 1/h), ascending; the first is the tables' reference.
    factor : dict of str -> ndarray
        Per element (``r0``, ``r1``, ...), the factor at each class (1 at the first); NaN where
        no level identified the element at that class.
    n_levels : dict of str -> ndarray
        Levels (SOC points) each factor was measured at.
    spread : dict of str -> ndarray
        Median absolute deviation of the per-level ratios.
    by_soc : dict of str -> list of (ndarray, ndarray)
        Per element and class, the SOC of each level and its ratio (the factor along SOC:
        charge transfer is slower, and more non-linear, towards the ends of the SOC range).
    notes : list of str
    """

    c_rate: np.ndarray
    factor: dict[str, np.ndarray]
    n_levels: dict[str, np.ndarray]
    spread: dict[str, np.ndarray]
    by_soc: dict[str, list] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    #: the factors along SOC are per-set fits of the table model (:mod:`.current_fit`), not ratios
    #: of set fits: taken as they are, without the running median
    fitted: bool = False
    #: the fitted factors start at zero current (``by_soc`` of the reference class holds the
    #: reference sets' own factors on the tables' values): the C-rate axis gets a 0 in front
    zero_axis: bool = False


def level_of_step(steps: pd.DataFrame) -> np.ndarray:
    """Level number of every step: a new level starts after a SOC move (a CC or CV step) or a
    logging gap that moved charge."""
    kinds = steps["kind"].astype(str).to_numpy()
    move = np.char.startswith(kinds.astype(str), "cc_") | np.char.startswith(kinds.astype(str), "cv_")
    gap = steps["gap_before"].to_numpy(bool) if "gap_before" in steps.columns else np.zeros(len(kinds), bool)
    return np.cumsum(move | gap)


def c_rate_classes(c: np.ndarray) -> np.ndarray:
    """Class centres of the C-rates *c* (geometric means of runs within :data:`CLASS_RATIO`)."""
    c = np.sort(np.asarray(c, float)[np.isfinite(c) & (np.asarray(c, float) > 0)])
    if not c.size:
        return c
    out, run = [], [c[0]]
    for x in c[1:]:
        if x <= run[0] * CLASS_RATIO:
            run.append(x)
        else:
            out.append(float(np.exp(np.mean(np.log(run)))))
            run = [x]
    out.append(float(np.exp(np.mean(np.log(run)))))
    return np.asarray(out)


def _class_of(c: np.ndarray, classes: np.ndarray) -> np.ndarray:
    return np.argmin(np.abs(np.log(np.maximum(c, 1e-12))[:, None] - np.log(classes)[None, :]), axis=1)


def elements(n_rc: int) -> list[str]:
    """The elements a current factor can act on: ``r0``, ``r1`` .. ``rn``, ``tau1`` .. ``taun``."""
    return ["r0"] + [f"r{k}" for k in range(1, n_rc + 1)] + [f"tau{k}" for k in range(1, n_rc + 1)]


def _set_objects(test: TestAnalysis, sets: pd.DataFrame) -> list:
    """The :class:`PulseSetFit` of each row of *sets* (None where there is none)."""
    objs = getattr(test, "set_fit_objects", None) or {}
    return [objs.get(int(k)) if "set" in sets.columns else None for k in sets.get("set", range(len(sets)))]


#: A pulse shorter than this fraction of the record's median pulse was cut short (the cycler
#: reached a voltage limit: the Panasonic's 4C pulses at -20 degC last 0.4 s of 10 s).
MIN_PULSE_FRACTION = 0.5


def _full_length_pulses(steps: pd.DataFrame | None, sets: pd.DataFrame) -> np.ndarray:
    """Per set, whether its pulses ran their full length: a pulse cut short at a voltage limit
    lasts a few samples, from which its set fit makes resistances of no use for a factor."""
    if steps is None or "first_step" not in sets.columns or "last_step" not in sets.columns:
        return np.ones(len(sets), bool)
    kinds = steps["kind"].astype(str).to_numpy()
    dur = steps["duration_s"].to_numpy(float)
    num = steps["step"].astype(int).to_numpy()
    pulse = np.char.startswith(kinds.astype(str), "pulse")
    if not pulse.any():
        return np.ones(len(sets), bool)
    typical = float(np.median(dur[pulse]))
    out = np.ones(len(sets), bool)
    for j, (a, b) in enumerate(zip(sets["first_step"].astype(int), sets["last_step"].astype(int))):
        m = pulse & (num >= a) & (num <= b)
        out[j] = not m.any() or float(np.min(dur[m])) >= MIN_PULSE_FRACTION * typical
    return out


def _set_points(test: TestAnalysis, n_rc: int) -> dict[str, pd.DataFrame]:
    """Per element, (step, c_rate, value) from the pulse-set fits."""
    sets = test.set_fits
    out: dict[str, pd.DataFrame] = {}
    if sets is None or not len(sets) or "c_rate" not in sets.columns:
        return out
    sets = sets[sets["kind"].astype(str) != "open_start"] if "kind" in sets.columns else sets
    ab = [{x for x in str(a or "").split(",") if x} for a in sets.get("at_bound", pd.Series([""] * len(sets)))]
    fixed = [set(getattr(f, "fixed", []) or []) for f in _set_objects(test, sets)]
    full_length = _full_length_pulses(test.steps, sets)
    # the resistances refitted with the level's reference time constants, where the sets have
    # them (:func:`.pulse_sets._at_reference_tau`): one decomposition, so no time-constant factors
    at_ref = "r0_ref_tau_ohm" in sets.columns and np.isfinite(sets["r0_ref_tau_ohm"].to_numpy(float)).any()
    for e in elements(n_rc):
        col = f"{e}_s" if e.startswith("tau") else f"{e}_ohm"
        if at_ref:
            if e.startswith("tau"):
                continue
            col = f"{e}_ref_tau_ohm"
        if col not in sets.columns:
            continue
        # a resistance the set's data fix, also where its time constant was held at the
        # neighbours'; a time constant only where the set identified it (not held, not at a bound)
        ok = np.isfinite(sets[col].to_numpy(float)) & (sets[col].to_numpy(float) > 0)
        if e.startswith("tau"):
            idf = sets.get(f"{e}_identified", pd.Series(False, index=sets.index)).fillna(False).to_numpy(bool)
            ok &= idf & np.array([not ({e, f"r{e[3:]}"} & a) and e not in fx for a, fx in zip(ab, fixed)])
        elif e != "r0" and not at_ref:
            ok &= np.array([not ({e, f"tau{e[1:]}"} & a) for a in ab])
        ok &= full_length
        g = sets[ok]
        out[e] = pd.DataFrame({"step": g["first_step"].astype(int), "c": g["c_rate"].to_numpy(float),
                               "value": g[col].to_numpy(float), "soc": g["soc"].to_numpy(float),
                               "closed": (g["kind"].astype(str) == "closed").to_numpy()
                               if "kind" in g.columns else np.ones(len(g), bool)})
    return out


def _points(test: TestAnalysis, n_rc: int, capacity_Ah: float, source: str = "relaxation") -> dict[str, pd.DataFrame]:
    """Per element, (step, level, c_rate, value) of every measurement the test identified: R0 at
    the current edges and R1.. from the relaxation fits, or (*source* ``"sets"``) everything
    from the pulse-set fits."""
    lev = level_of_step(test.steps)
    pos = {int(s): k for k, s in enumerate(test.steps["step"].astype(int))}
    if source == "sets":
        out = _set_points(test, n_rc)
        for d in out.values():
            d["level"] = [int(lev[pos[s]]) if s in pos else -1 for s in d["step"]]
        return out
    out: dict[str, pd.DataFrame] = {}
    r0 = test.r0_points
    if r0 is not None and len(r0):
        p = r0[(r0["edge"] == "on") & np.isfinite(r0["r0_ohm"].to_numpy(float)) & (r0["r0_ohm"] > 0)]
        out["r0"] = pd.DataFrame({"step": p["step"].astype(int), "c": np.abs(p["current_A"].to_numpy(float)) / capacity_Ah,
                                  "value": p["r0_ohm"].to_numpy(float), "soc": p["soc"].to_numpy(float)})
    f = test.rc_fits
    if f is not None and len(f):
        ab = [{x for x in str(a or "").split(",") if x} for a in f["at_bound"].fillna("")]
        for k in range(1, n_rc + 1):
            ok = np.array([not ({f"r{k}", f"tau{k}"} & a) for a in ab]) & np.isfinite(f[f"r{k}_ohm"].to_numpy(float))
            se = f.get(f"r{k}_stderr_ohm", pd.Series(np.nan, index=f.index)).to_numpy(float)
            with np.errstate(divide="ignore", invalid="ignore"):
                ok &= se / f[f"r{k}_ohm"].to_numpy(float) <= 0.5
            g = f[ok]
            # the rest after the pulse: the level is that of the pulse (the step before the rest)
            out[f"r{k}"] = pd.DataFrame({"step": g["step"].astype(int) - 1,
                                         "c": np.abs(g["pulse_current_A"].to_numpy(float)) / capacity_Ah,
                                         "value": g[f"r{k}_ohm"].to_numpy(float), "soc": g["soc"].to_numpy(float)})
    for e, d in out.items():
        d["level"] = [int(lev[pos[s]]) if s in pos else -1 for s in d["step"]]
    return out


def current_dependence(test: TestAnalysis, n_rc: int, capacity_Ah: float, *, min_levels: int = 3
                       ) -> CurrentDependence | None:
    """Current dependence of *test* (module docstring), or None where the test does not pulse at
    two or more C-rate classes (a factor of two apart at least) at *min_levels* levels."""
    if test.steps is None or test.r0_points is None:
        return None
    pts = _points(test, n_rc, capacity_Ah)
    if "r0" not in pts or not len(pts["r0"]):
        return None
    classes = c_rate_classes(pts["r0"]["c"].to_numpy())
    if classes.size < 2 or classes[-1] < 2 * classes[0]:
        return None
    # the pulse-set fits where they fit the elements at enough levels: the decomposition the
    # tables will hold (R0 with its pairs).  The reference class is then the lowest whose sets
    # start from a long rest at enough levels (a pulse after a logging gap may start unrelaxed);
    # classes below it are simulated with its values.
    sp = _points(test, n_rc, capacity_Ah, "sets")
    source = "edges and relaxation fits"
    if "r0" in sp and len(sp["r0"]):
        cls_s = _class_of(sp["r0"]["c"].to_numpy(), classes)
        closed = sp["r0"]["closed"].to_numpy(bool)
        good = [c for c in range(classes.size) if sp["r0"][(cls_s == c) & closed]["level"].nunique() >= min_levels]
        if good and classes.size - good[0] >= 2:
            classes = classes[good[0]:]
            pts, source = sp, "pulse-set fits"
    factor, n_lev, spread, by_soc = {}, {}, {}, {}
    for e, d in pts.items():
        d = d[(d["level"] >= 0) & (d["c"].to_numpy(float) > classes[0] / CLASS_RATIO)].copy()
        d["cls"] = _class_of(d["c"].to_numpy(), classes)
        ratios: list[list[float]] = [[] for _ in classes]
        socs: list[list[float]] = [[] for _ in classes]
        for _, g in d.groupby("level"):
            ref = g[g["cls"] == 0]
            if not len(ref):
                continue
            base = float(np.median(ref["value"]))
            for cls, gg in g.groupby("cls"):
                ratios[int(cls)].append(float(np.median(gg["value"])) / base)
                socs[int(cls)].append(float(np.median(ref["soc"])))
        f = np.array([np.median(x) if len(x) else np.nan for x in ratios])
        n = np.array([len(x) for x in ratios])
        mad = np.array([np.median(np.abs(np.asarray(x) - np.median(x))) if len(x) else np.nan for x in ratios])
        f[0] = 1.0
        f[n < min_levels] = np.nan
        f[0] = 1.0
        if np.isfinite(f[1:]).any():
            factor[e], n_lev[e], spread[e] = f, n, mad
            by_soc[e] = [(np.asarray(sv), np.asarray(rv)) for sv, rv in zip(socs, ratios)]
    if "r0" not in factor and not factor:
        return None
    if not any(_significant(factor[e], n_lev[e], spread[e]).any() for e in factor):
        # a cell whose resistances do not move with the current: every pulse describes the
        # reference, and dropping all but the lowest class would only cost the tables points
        dev = max(float(np.nanmax(np.abs(factor[e][1:] - 1.0))) for e in factor)
        test.flags.append(f"{test.label}: pulses at {classes.size} C-rates "
                          f"({', '.join(f'{c:.2g}' for c in classes)} C), but no resistance changes with the "
                          f"current beyond the level-to-level scatter (largest factor off 1 by {100 * dev:.1f} %): "
                          "all pulses are used for the tables and no current dependence is written")
        return None
    notes = [f"{test.label}: pulses at {classes.size} C-rates ({', '.join(f'{c:.2g}' for c in classes)} C): "
             f"tables at the lowest, current factors ({source}) " +
             "; ".join(f"{e.upper()} " + " / ".join("n/a" if not np.isfinite(x) else f"{x:.2f}" for x in f)
                       for e, f in factor.items())]
    return CurrentDependence(classes, factor, n_lev, spread, by_soc, notes)


#: A current factor is taken as real only beyond this much and beyond 3 standard errors of its
#: levels' median (1.4826 MAD / sqrt(n)).
MIN_FACTOR_CHANGE = 0.03


def _significant(f: np.ndarray, n: np.ndarray, mad: np.ndarray) -> np.ndarray:
    """Which classes' factors differ from 1 by more than their scatter (the first never)."""
    se = 1.4826 * np.asarray(mad, float) / np.sqrt(np.maximum(np.asarray(n, float), 1.0))
    dev = np.abs(np.asarray(f, float) - 1.0)
    out = np.isfinite(dev) & (dev > np.maximum(MIN_FACTOR_CHANGE, 3.0 * np.nan_to_num(se, nan=np.inf)))
    out[0] = False
    return out


def reference_only(test: TestAnalysis, cd: CurrentDependence, capacity_Ah: float) -> None:
    """Keep only the lowest C-rate class's points in *test*'s R0 points, RC fits and pulse-set
    fits (in place; the others stay in ``*_all``): the tables hold the reference current's
    values, the factors the rest."""
    lo, hi = cd.c_rate[0] / CLASS_RATIO, cd.c_rate[0] * CLASS_RATIO

    def ref(c):
        c = np.abs(np.asarray(c, float))
        return (c >= lo) & (c <= hi)
    if test.r0_points is not None and len(test.r0_points):
        p = test.r0_points
        test.r0_points_all = p
        test.r0_points = p[ref(p["current_A"].to_numpy(float) / capacity_Ah)].reset_index(drop=True)
    f = test.rc_fits
    if f is not None and len(f) and "pulse_current_A" in f.columns:
        test.rc_fits_all = f
        test.rc_fits = f[ref(f["pulse_current_A"].to_numpy(float) / capacity_Ah)].reset_index(drop=True)
    sets = test.set_fits
    if sets is not None and len(sets) and "c_rate" in sets.columns:
        test.set_fits_all = sets
        test.set_fits = sets[ref(sets["c_rate"].to_numpy(float))].reset_index(drop=True)


def combined_factors(tests: list[TestAnalysis], grid: np.ndarray, n_rc: int) -> dict[str, dict] | None:
    """The ``current_dependence`` block of parameters.json from each test's
    :class:`CurrentDependence` (``test.current``): one C-rate axis (the union of the classes),
    factors ``[n_tests][n_soc][n_c_rate]`` (constant along SOC; a test without a measured
    factor at a class holds its nearest measured one, a test without current dependence 1)."""
    have = [t.current for t in tests if getattr(t, "current", None) is not None]
    if not have:
        return None
    axis = c_rate_classes(np.concatenate([c.c_rate for c in have]))
    if axis.size < 2:
        return None
    if any(c.zero_axis for c in have):
        axis = np.concatenate(([0.0], axis))
    out = {}
    for e in elements(n_rc):
        rows = []
        any_e = False
        for t in tests:
            cd = getattr(t, "current", None)
            f = np.ones((grid.size, axis.size))
            if cd is not None and e in cd.factor:
                f = _factor_on_grid(cd, e, axis, grid)
                any_e = any_e or f is not None
                f = np.ones((grid.size, axis.size)) if f is None else f
            rows.append(f)
        if any_e:
            out[e] = {"c_rate": [float(x) for x in axis],
                      "factor": [[[float(x) for x in row] for row in per_t] for per_t in rows]}
    return out or None


#: Levels in the running median of the per-level current factors along SOC.
SMOOTH_LEVELS = 5


def _through_points(grid: np.ndarray, sv: np.ndarray, rv: np.ndarray, weight: float = 1e-3) -> np.ndarray:
    """Values on *grid* whose linear interpolation passes through the points (*sv*, *rv*) where
    it can (least squares, each grid point pulled weakly towards its nearest point's value), held
    within 1.5x of the points' range.

    The per-set factors of :mod:`.current_fit` hold for each pulse at its SOC: a running median or
    a line between levels (0.05-0.1 SOC apart, with a grid point between them that the model
    interpolates through) would change a set's factor along its own pulse."""
    g = np.asarray(grid, float)
    if g.size < 2:
        return np.full(g.size, float(np.median(rv)))
    j = np.clip(np.searchsorted(g, sv) - 1, 0, g.size - 2)
    w = np.clip((sv - g[j]) / (g[j + 1] - g[j]), 0.0, 1.0)
    a = np.zeros((sv.size, g.size))
    a[np.arange(sv.size), j] = 1.0 - w
    a[np.arange(sv.size), j + 1] = w
    near = rv[np.argmin(np.abs(g[:, None] - sv[None, :]), axis=1)]
    sol = np.linalg.lstsq(np.vstack([a, weight * np.eye(g.size)]), np.concatenate([rv, weight * near]),
                          rcond=None)[0]
    return np.clip(sol, float(np.min(rv)) / 1.5, float(np.max(rv)) * 1.5)


def _factor_on_grid(cd: CurrentDependence, e: str, axis: np.ndarray, grid: np.ndarray) -> np.ndarray | None:
    """(n_soc, n_axis) factor of element *e*: per class, the levels' ratios along SOC (a running
    median over :data:`SMOOTH_LEVELS` levels, linear between them, held beyond) where the class
    was measured at three or more levels, else the class's median; between the test's classes
    linear in log C-rate, held beyond; 1 at the first axis point."""
    ok = np.isfinite(cd.factor[e])
    if ok.sum() < 2:
        return None
    cols = []
    for j in np.flatnonzero(ok):
        sv, rv = cd.by_soc[e][j] if e in cd.by_soc else (np.zeros(0), np.zeros(0))
        if (j == 0 and not cd.zero_axis) or sv.size < 3:
            cols.append(np.full(grid.size, cd.factor[e][j] if j else 1.0))
            continue
        o = np.argsort(sv)
        sv, rv = sv[o], rv[o]
        if cd.fitted:
            cols.append(_through_points(grid, sv, rv))
            continue
        # a running median over five levels: one level's ratio is one set's fit, and at the steep
        # ends of the SOC range a single set can read 2-3x (Panasonic 25 degC, 6C at SOC 0.2-0.25)
        h = 0 if cd.fitted else SMOOTH_LEVELS // 2
        sm = np.array([np.median(rv[max(0, i - h):i + h + 1]) for i in range(rv.size)])
        cols.append(np.interp(grid, sv, sm))
    cols = np.column_stack(cols)                          # (n_soc, n_measured classes)
    lc = np.log(cd.c_rate[ok])
    f = np.column_stack([np.array([np.interp(np.log(a), lc, cols[i]) for i in range(grid.size)]) if a > 0
                         else np.ones(grid.size) for a in axis])
    return f / f[:, :1]
