"""SOC grids and scattered per-SOC points mapped onto them.

:func:`points_to_grid` turns the scattered values measured at each rest or
edge (OCV, R0, RC parameters, bandwidth) into values on the table's SOC grid:
near-duplicates merged (inverse-variance weighted where standard errors
exist), linear interpolation between measured points, the nearest value
within ``max_extrapolation`` outside them (flagged) and NaN beyond.
:func:`table_grid` chooses the grid.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ..errors import DataError
from .analysis import TestAnalysis

#: Default SOC grid of the tables (fractions): 0.05 .. 0.95 step 0.05.
DEFAULT_SOC_GRID = np.round(np.arange(0.05, 0.951, 0.05), 4)


def _merge_points(soc: np.ndarray, val: np.ndarray, se: np.ndarray | None, tol: float):
    """Sort by SOC and merge points closer than *tol* (inverse-variance mean where se given)."""
    ok = np.isfinite(soc) & np.isfinite(val)
    s, v = soc[ok], val[ok]
    e = se[ok] if se is not None else np.full(s.size, np.nan)
    if s.size == 0:
        return s, v, e, np.zeros(0, int)
    o = np.argsort(s, kind="stable")
    s, v, e = s[o], v[o], e[o]
    grp = np.concatenate([[0], np.cumsum(np.diff(s) > tol)])
    ms, mv, me, mn = [], [], [], []
    for g in range(grp[-1] + 1):
        m = grp == g
        w = 1.0 / e[m] ** 2 if np.all(np.isfinite(e[m]) & (e[m] > 0)) else np.ones(m.sum())
        ms.append(float(np.average(s[m], weights=w)))
        mv.append(float(np.average(v[m], weights=w)))
        if np.all(np.isfinite(e[m]) & (e[m] > 0)):
            me.append(float(1.0 / np.sqrt(w.sum())))
        elif m.sum() > 1:
            me.append(float(np.std(v[m], ddof=1) / np.sqrt(m.sum())))
        else:
            me.append(np.nan)
        mn.append(int(m.sum()))
    return np.array(ms), np.array(mv), np.array(me), np.array(mn)


def points_to_grid(soc, values, grid, *, stderr=None, merge_tol: float = 0.02,
                   max_extrapolation: float = 0.05):
    """Map scattered per-SOC values onto *grid*.

    Returns ``(value, stderr, extrapolated (bool), n_near (int), left, right)``:
    linear interpolation between merged points; nearest value within
    *max_extrapolation* outside the measured range (flagged); NaN beyond.
    ``left``/``right`` are the indices of the merged points used (for flags).
    """
    grid = np.asarray(grid, float)
    s, v, e, n = _merge_points(np.asarray(soc, float), np.asarray(values, float),
                               None if stderr is None else np.asarray(stderr, float), merge_tol)
    out = np.full(grid.size, np.nan)
    oute = np.full(grid.size, np.nan)
    ext = np.zeros(grid.size, bool)
    near = np.zeros(grid.size, int)
    left = np.full(grid.size, -1)
    right = np.full(grid.size, -1)
    if s.size == 0:
        return out, oute, ext, near, left, right
    half = 0.5 * (float(np.median(np.diff(grid))) if grid.size > 1 else 0.05)
    for k, g in enumerate(grid):
        near[k] = int(n[np.abs(s - g) <= half + 1e-9].sum())
        if s.size == 1 or g <= s[0] or g >= s[-1]:
            j = 0 if g <= s[0] else s.size - 1
            if s.size > 1 and s[0] < g < s[-1]:
                j = int(np.argmin(np.abs(s - g)))
            d = abs(g - s[j])
            if d <= 1e-9 or d <= max_extrapolation:
                out[k], oute[k] = v[j], e[j]
                ext[k] = d > 1e-9
                left[k] = right[k] = j
            continue
        j = int(np.searchsorted(s, g) - 1)
        x = (g - s[j]) / (s[j + 1] - s[j])
        out[k] = (1 - x) * v[j] + x * v[j + 1]
        oute[k] = np.sqrt(((1 - x) * e[j]) ** 2 + (x * e[j + 1]) ** 2) if np.isfinite(e[j]) and \
            np.isfinite(e[j + 1]) else np.nan
        left[k], right[k] = j, j + 1
    return out, oute, ext, near, left, right


def refine_for_curves(grid: np.ndarray, curves: list[tuple[np.ndarray, np.ndarray]], *, tol_V: float = 5e-4,
                      min_step: float = 0.004, max_points: int = 120) -> np.ndarray:
    """Insert SOC points into *grid* until every dense curve ``(soc, value)`` is followed by
    linear interpolation on the grid within *tol_V* (greedy: the worst point first), keeping
    points at least *min_step* apart and the grid at most *max_points* long."""
    g = np.unique(np.asarray(grid, float))
    # each curve's ends are table points (its values hold only between them)
    ends = np.array([x for c, _ in curves for x in (float(c.min()), float(c.max()))])
    ends = np.round(ends[np.array([np.min(np.abs(g - x)) >= 1e-3 for x in ends], bool)], 4) if ends.size else ends
    g = np.unique(np.concatenate((g, ends)))
    for _ in range(max_points):
        if g.size >= max_points:
            break
        worst, at = 0.0, None
        for s, v in curves:
            inside = (s > g[0]) & (s < g[-1])
            if inside.sum() < 3:
                continue
            gi = g[(g >= s.min()) & (g <= s.max())]
            gi = np.unique(np.concatenate(([s.min(), s.max()], gi)))
            err = np.abs(np.interp(s, gi, np.interp(gi, s, v)) - v)
            err[~inside] = 0.0
            j = int(np.argmax(err))
            if err[j] > worst and np.min(np.abs(g - s[j])) >= min_step:
                worst, at = float(err[j]), float(s[j])
        if at is None or worst <= tol_V:
            break
        g = np.unique(np.append(g, round(at, 4)))
    return g


def table_grid(tests: list[TestAnalysis], soc_grid: Sequence[float] | str | None) -> np.ndarray:
    """SOC grid (fractions) of the tables from the user's *soc_grid* (see :func:`characterise`).

    The default is :data:`DEFAULT_SOC_GRID` plus the measured OCV points beyond it,
    SOC 0 / 1 where a rest or the voltage-limit anchoring reaches them, and the
    state at the lower cut-off (with the point half-way to the grid) so that the
    steep ends of the OCV are not clamped by every table user.
    """
    if soc_grid is None:
        # the default grid, plus the SOC of every measured OCV point (so that the table, and
        # every model built from it, passes through each relaxed rest exactly instead of
        # interpolating across it) and the OCV limits (SOC 0 / 1) where SOC was anchored there:
        # the steep ends of the OCV curve would otherwise be clamped by every table user
        extra, measured = [], []
        for t in tests:
            if t.ocv_points is not None and len(t.ocv_points):
                s = t.ocv_points["soc"].to_numpy(float)
                s = s[np.isfinite(s)]
                if s.size:
                    measured += [x for x in s if 0 <= x <= 1]
                    # a rest at (or just beyond) an end of the SOC scale: the table reaches that end
                    if s.min() <= 0.02:
                        extra.append(0.0)
                    if s.max() >= 0.98:
                        extra.append(1.0)
            if t.ocv_at_0_V is not None or (t.soc is not None and np.nanmin(t.soc) <= 0.02):
                extra.append(0.0)
            if t.soc is not None:
                # the state at the lower cut-off and half-way to the lowest rest: the knee
                # the loaded-curve pseudo-OCV resolves (see _open_end_pseudo_ocv)
                v = t.df["voltage_volt"].to_numpy(float)
                s_cut = float(t.soc[int(np.nanargmin(v))])
                if 0 < s_cut < DEFAULT_SOC_GRID[0] - 0.01:
                    extra += [s_cut, 0.5 * (s_cut + DEFAULT_SOC_GRID[0])]
            if t.ocv_at_1_V is not None:
                extra.append(1.0)
        meas = np.unique(np.round(np.asarray(measured, float), 4))
        meas = meas[np.concatenate([[True], np.diff(meas) > 1e-3])] if meas.size else meas
        ext = np.unique(np.round(np.asarray(extra, float) / 0.005) * 0.005)
        # a measured point wins over a nearby end point or extra (the table passes through it)
        ext = ext[[not np.any(np.abs(meas - x) < 2e-3) for x in ext]] if meas.size else ext
        fixed = np.unique(np.concatenate([meas, ext]))
        base = DEFAULT_SOC_GRID[[not np.any(np.abs(fixed - g) < 0.004) for g in DEFAULT_SOC_GRID]]
        g = np.unique(np.concatenate([base, fixed]))
        # the OCV between the rests as the pulse-set fits found it (the IR-corrected loaded
        # curve of each CC move): points where a linear table would miss it by > 0.5 mV
        curves = [(c["soc"], c["ocv_V"]) for t in tests for c in getattr(t, "set_ocv_curves", [])]
        return refine_for_curves(g, curves) if curves else g
    if isinstance(soc_grid, str):
        if soc_grid != "measured":
            raise DataError(f"soc_grid must be a list of SOC fractions or 'measured' (got {soc_grid!r})")
        pts = [t.ocv_points["soc"].to_numpy(float) for t in tests if t.ocv_points is not None and len(t.ocv_points)]
        if not pts:
            return DEFAULT_SOC_GRID.copy()
        s = np.unique(np.round(np.concatenate(pts), 2))
        s = s[(s >= 0) & (s <= 1)]
        return s
    g = np.unique(np.asarray(soc_grid, float))
    if g.size < 2 or g.min() < 0 or g.max() > 1:
        raise DataError("soc_grid needs at least two SOC fractions within 0..1")
    return g
