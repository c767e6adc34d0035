"""RC pairs from a whole pulse set, by simulating the ECM on the measured current.

A *pulse set* is everything between two long rests: the pulses of an HPPC
level (discharge pulse, short rest, regen pulse), the SOC-change step and the
long rest that follows, or simply a CC move and its rest (pulse/rest, GITT).
It starts relaxed (the end of a long rest), so the model needs no initial
state.  :func:`fit_pulse_set` fits R0 and ``n`` RC pairs *shared across the
whole set* by simulating the ECM on the measured current exactly as the
validation does (:mod:`.validation`): the fast-logged short rests and pulses
identify the fast pair, the long rest the slow one.

Model (cyclerkit sign, current > 0 charges)::

    V(t) = OCV(t) + R0 I(t) + sum_k u_k(t),   u_k = R_k I * (1 - exp(-t / tau_k)) per current step,

superposed over the current changes (exact for piecewise-constant current).
The current in the interval between the last sample of one step and the
first of the next is the *new* step's (cyclers log the step end; a rest
logged every 60 s starts right after the last loaded sample, not 60 s later).
The OCV runs from the OCV of the rest before the set to that of the rest
after it along the branch's PCHIP shape, plus a fitted bulge ``b x (1 - x)``
(``x`` the fraction of the set's charge moved) for what 10 % apart rests
cannot show; the bulge is the IR-corrected loaded curve the table uses
between the rests.

Estimation: variable projection.  Given the time constants everything else
(R0, R_k, bulge) is linear: non-negative least squares inside, scipy
``least_squares`` over ``log tau`` outside, started from the best of a grid of
time constants and from warm starts (the neighbouring set, the relaxation
fits).  Standard errors and correlations come from the Jacobian of the full
problem at the optimum.  Each time constant is then judged *identified* only
if a segment of the set (a rest or a pulse after a current edge) lasts at
least ``2 tau`` and was logged at least three times per tau right after its
edge, and its fit is not at a bound and has a relative standard error of at
most 30 % (its resistance 50 %).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from ..errors import DataError
from .rc_superpose import _lags, _rc_basis_dtau, change_lag, rc_basis  # noqa: F401 (re-exported)

#: Relative standard error above which a fitted time constant / resistance is not identified.
MAX_REL_SE_TAU = 0.3
MAX_REL_SE_R = 0.5
#: A time constant needs a segment of at least this many tau, logged at least 3 x per tau after its edge.
MIN_SEGMENT_TAUS = 2.0
MIN_SAMPLES_PER_TAU = 2.0
_CONST_KINDS = ("rest", "cc_charge", "cc_discharge", "pulse_charge", "pulse_discharge")


# ------------------------------------------------------------------------------ current input

def interval_current(time_s: np.ndarray, current_A: np.ndarray, boundary_rows: np.ndarray,
                     const_spans: list[tuple[int, int]] | None = None) -> np.ndarray:
    """Current flowing in each sampling interval ``[t_n, t_n+1)`` (A), length n - 1.

    Zero-order hold forward (the logged current flows until the next sample),
    except across a step boundary (*boundary_rows*: first row of each new step),
    where the interval carries the new step's current; within each span of
    *const_spans* (rows of a constant-current or rest step) the step's median
    current replaces the logged noise."""
    i = np.asarray(current_A, float).copy()
    if const_spans:
        for a, b in const_spans:
            if b > a:
                i[a:b] = np.median(i[a:b])
    c = i[:-1].copy()
    br = np.asarray(boundary_rows, int)
    br = br[(br >= 1) & (br < i.size)]
    c[br - 1] = i[br]
    return c


def _changes(time_s: np.ndarray, c: np.ndarray, tol_A: float):
    """Change times and increments of the interval current *c* (relaxed start: level 0 before).

    A varying current (a CV decay, a dynamic profile) is held in steps of 1 % of its span
    (at most ~100 changes per swing), so the superposition stays cheap."""
    span = float(np.ptp(np.concatenate(([0.0], c)))) or 1.0
    q = max(tol_A, 0.01 * span)
    cq = np.asarray(c, float).copy()
    d_all = np.abs(np.diff(cq))
    if (d_all > tol_A).sum() > 50:
        # a varying current (CV decay, noise on it): smoothed, then held in steps of q, so
        # that noise does not make a change at every sample
        from scipy.ndimage import median_filter
        sm = median_filter(cq, size=9, mode="nearest")
        jump = np.concatenate(([False], d_all > 0.1 * span))
        cq = np.where(jump | np.roll(jump, -1), cq, np.round(sm / q) * q)
    lv = np.concatenate(([0.0], cq))
    d = np.diff(lv)
    idx = np.flatnonzero(np.abs(d) > 1e-12 * span)
    if not idx.size:
        return np.zeros(0), np.zeros(0)
    return time_s[idx].astype(float), d[idx]


@dataclass
class PulseSetFit:
    """Result of :func:`fit_pulse_set` (pairs ordered by increasing tau).

    Attributes
    ----------
    n_rc : int
    r0_ohm : float
    r_ohm, tau_s, c_F : list of float
    ocv_knots_x, ocv_knots_V : ndarray
        The OCV correction found between the rests: at each fraction ``x`` of the set's charge,
        the fitted OCV minus the rests' PCHIP path (V) (free at ``x = 1`` for an open set).
    stderr : dict
        ``r0``, ``r1``, ``tau1``, ... standard errors.
    correl : dict
        Correlations ``{("r1", "tau1"): ...}``.
    identified : dict of str -> bool
        Per parameter (``r0``, ``r1``, ``tau1``, ...): identified by these data.
    why : dict of str -> str
        Why a parameter is not identified.
    at_bound : list of str
    rmse_mV : float
        Over every sample of the set.
    rmse_pulses_mV : float
        Over the samples before the SOC-change step (the pulses and short rests).
    aic, bic : float
        On the decimated points.
    n_points : int
    tau_bounds_s : (float, float)
    message : str
    """

    n_rc: int
    r0_ohm: float
    r_ohm: list[float]
    tau_s: list[float]
    c_F: list[float]
    ocv_knots_x: np.ndarray
    ocv_knots_V: np.ndarray
    stderr: dict[str, float]
    correl: dict[tuple[str, str], float]
    identified: dict[str, bool]
    why: dict[str, str]
    at_bound: list[str]
    rmse_mV: float
    rmse_pulses_mV: float
    aic: float
    bic: float
    n_points: int
    tau_bounds_s: tuple[float, float]
    success: bool
    message: str
    #: data - model (V) at the rows ``residual_rows`` of the set (every pulse row, up to 4000 others)
    residuals_V: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    residual_rows: np.ndarray = field(default_factory=lambda: np.empty(0, int), repr=False)
    #: parameters held at given values (their neighbours'), not fitted
    fixed: list[str] = field(default_factory=list)


def _decimate(t: np.ndarray, t_change: np.ndarray, per_segment: int, uniform: int) -> np.ndarray:
    """Indices of samples log-spaced after each current change (at most *per_segment* each),
    plus *uniform* evenly spaced ones in long segments (for the OCV shape of a CC move)."""
    edges = np.concatenate(([t[0] - 1.0], t_change[t_change > t[0]], [np.inf]))
    parts = [np.array([0])]
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = np.flatnonzero((t > lo) & (t <= hi))
        if not m.size:
            continue
        if m.size <= per_segment + uniform:
            parts.append(m)
            continue
        rel = t[m] - t[m[0]]
        targets = np.geomspace(max(float(rel[1]) if rel.size > 1 else 1e-3, 1e-6), float(rel[-1]), per_segment)
        j = np.searchsorted(rel, targets)
        u = np.linspace(0, m.size - 1, uniform).round().astype(int)
        parts.append(m[np.unique(np.clip(np.concatenate(([0, m.size - 1], j, u)), 0, m.size - 1))])
    return np.unique(np.concatenate(parts))


def hat_basis(x: np.ndarray, n_knots: int, free_end: bool = False) -> np.ndarray:
    """Piecewise-linear hat functions on *n_knots* interior knots of [0, 1] (zero at 0 and 1);
    with *free_end* also a half hat at 1 (zero at 0 only)."""
    xk = np.linspace(0.0, 1.0, n_knots + 2)[1:] if free_end else np.linspace(0.0, 1.0, n_knots + 2)[1:-1]
    h = 1.0 / (n_knots + 1)
    return np.clip(1.0 - np.abs(np.asarray(x, float)[:, None] - xk[None, :]) / h, 0.0, None)


def _prepare(time_s, current_A, voltage_V, ocv_V, boundary_rows, const_spans, segments, exclude_spans,
             charge_fraction, ocv_knots, ocv_free_end, pulse_rows, per_segment, uniform) -> dict[str, Any]:
    """The parts of :func:`fit_pulse_set` that depend on the set only (not on the pair count or
    held values): current levels and changes, decimated rows, OCV-correction basis."""
    t = np.asarray(time_s, float) - float(time_s[0])
    v = np.asarray(voltage_V, float)
    ocv = np.asarray(ocv_V, float)
    i = np.asarray(current_A, float).copy()
    if const_spans:
        for a, b in const_spans:
            if b > a:
                i[a:b] = np.median(i[a:b])
    br = np.asarray([] if boundary_rows is None else boundary_rows, int)
    c = interval_current(t, i, br)
    span = float(np.ptp(np.concatenate(([0.0], c)))) or 1.0
    t_ch, d_i = _changes(t, c, 1e-3 * span)
    if t_ch.size == 0:
        raise DataError("the pulse set carries no current step")
    segs = segments or []
    dts = [sg["dt_edge_s"] for sg in segs if np.isfinite(sg.get("dt_edge_s", np.nan)) and sg["dt_edge_s"] > 0]
    dt_min = min(dts) if dts else float(np.median(np.diff(t)))
    edges_t = t[br.clip(1, t.size - 1) - 1] if br.size else t_ch
    idx = _decimate(t, np.unique(np.concatenate((edges_t, t_ch[np.abs(d_i) > 0.1 * span]))), per_segment, uniform)
    if exclude_spans:
        keep = np.ones(t.size, bool)
        for a, b in exclude_spans:
            keep[max(a, 1):b] = False
        idx = idx[keep[idx]]
    m_k = int(ocv_knots) if charge_fraction is not None and ocv_knots else 0
    x = np.clip(np.asarray(charge_fraction, float), 0.0, 1.0) if m_k else None
    pr = int(pulse_rows) if pulse_rows else 0
    ev = np.unique(np.concatenate((np.arange(min(pr, t.size)),
                                   np.linspace(0, t.size - 1, min(t.size, 4000)).round().astype(int))))
    te = t[idx]
    return {"m_k": m_k, "t": t, "v": v, "ocv": ocv, "i": i, "t_ch": t_ch, "d_i": d_i, "span": span, "segs": segs,
            "dt_min": dt_min, "idx": idx, "ev": ev, "x": x, "te": te, "ve": v[idx], "oe": ocv[idx], "ie": i[idx],
            "lag": _lags(te, t_ch, d_i), "lag_ev": _lags(t[ev], t_ch, d_i),
            "H": hat_basis(x[idx], m_k, ocv_free_end) if m_k else np.zeros((idx.size, 0)),
            "H_ev": hat_basis(x[ev], m_k, ocv_free_end) if m_k else np.zeros((ev.size, 0))}


def fit_pulse_set(time_s: np.ndarray, current_A: np.ndarray, voltage_V: np.ndarray, ocv_V: np.ndarray, *,
                  n_rc: int = 2, boundary_rows: np.ndarray | None = None,
                  const_spans: list[tuple[int, int]] | None = None, segments: list[dict] | None = None,
                  charge_fraction: np.ndarray | None = None, ocv_knots: int = 9, ocv_free_end: bool = False,
                  ocv_curvature_V: float = 0.004, noise_V: float = 1e-3,
                  warm_tau_s: list[np.ndarray] | None = None, tau_min_s: float | None = None,
                  tau_max_s: float | None = None, pulse_rows: int | None = None,
                  per_segment: int = 60, uniform: int = 40, n_grid: int = 8,
                  tau_prior_s: np.ndarray | None = None, tau_prior_sigma: float = float(np.log(3.0)),
                  prior_noise_V: float | None = None, tau_fixed_s: list[float | None] | None = None,
                  r_fixed_ohm: list[float | None] | None = None, r0_fixed_ohm: float | None = None,
                  exclude_spans: list[tuple[int, int]] | None = None, cache: dict | None = None,
                  analytic_jac: bool = True) -> PulseSetFit:
    """Fit R0 and *n_rc* RC pairs to a whole pulse set (see the module docstring).

    Parameters
    ----------
    time_s, current_A, voltage_V : array
        The set's samples (s, A with > 0 = charge, V), starting relaxed.
    ocv_V : array
        OCV at every sample (V): the rests' OCV joined along the branch shape.
    n_rc : {1, 2, 3}
    boundary_rows, const_spans :
        Step boundaries and constant-current spans in window rows (:func:`interval_current`).
    segments : list of dict
        ``duration_s`` and ``dt_edge_s`` of each step after an edge, for the identifiability rule.
    charge_fraction : array, optional
        Fraction ``x`` of the set's charge moved at each sample (0 .. 1); with it the OCV
        between the rests is corrected by piecewise-linear hats on *ocv_knots* interior knots
        in ``x`` (zero at both rests), smoothed by a prior on their second difference
        (Gaussian, sigma *ocv_curvature_V*) against the measurement noise *noise_V* (V).
    ocv_free_end : bool
        The set has no rest at its end (the record ends in a discharge to the cut-off): the
        correction is zero at the start only (``x`` then runs to the extreme SOC reached).
    warm_tau_s : list of arrays
        Time-constant starts (s) tried beside the grid.
    tau_min_s, tau_max_s : float
        Bounds of the time constants (default 3 x the finest edge sampling, the set's length).
    pulse_rows : int, optional
        Rows of the pulses (before the SOC-change step), for ``rmse_pulses_mV``.
    per_segment, uniform : int
        Decimation: samples log-spaced after each current change and evenly spaced in long steps.
    tau_prior_s, tau_prior_sigma, prior_noise_V :
        A soft pull of ``log tau`` towards *tau_prior_s* (Gaussian, sigma *tau_prior_sigma* in
        log), weighted against residuals of *prior_noise_V* (V): keeps the sets of one test in
        the same local optimum (:func:`fit_pulse_sets`).  Not part of the standard errors.
    tau_fixed_s, r_fixed_ohm : list, optional
        Per pair, a time constant (s) / resistance (ohm) held at a given value (None: fitted):
        a pair these data cannot identify takes its neighbours' values, the rest is fitted.
    r0_fixed_ohm : float, optional
        R0 held at this value (ohm).
    exclude_spans : list of (int, int), optional
        Rows simulated but left out of the residual: steps where the cycler held the voltage
        (CV, a pulse clamped at a voltage limit), whose voltage says nothing about the cell.
    cache : dict, optional
        Keeps the set's prepared samples between calls on the same set (different pair
        counts, held values): pass the same dict each time.
    analytic_jac : bool
        The exact variable-projection Jacobian in ``log tau`` (default); False: scipy's
        finite differences (slower; kept to check the analytic one against).
    """
    if n_rc not in (1, 2, 3):
        raise DataError(f"n_rc must be 1, 2 or 3, got {n_rc!r}")
    pre = cache.get("pre") if cache is not None else None
    if pre is None:
        pre = _prepare(time_s, current_A, voltage_V, ocv_V, boundary_rows, const_spans, segments, exclude_spans,
                       charge_fraction, ocv_knots, ocv_free_end, pulse_rows, per_segment, uniform)
        if cache is not None:
            cache["pre"] = pre
    t, v, ocv, i, t_ch, d_i, span, segs, dt_min, idx, ev, x = (pre[k] for k in (
        "t", "v", "ocv", "i", "t_ch", "d_i", "span", "segs", "dt_min", "idx", "ev", "x"))
    lo = tau_min_s if tau_min_s is not None else MIN_SAMPLES_PER_TAU * dt_min
    hi = tau_max_s if tau_max_s is not None else float(t[-1])
    if not hi > 1.5 * lo:
        raise DataError(f"pulse set of {t[-1]:.4g} s sampled every {dt_min:.3g} s cannot identify a time constant")
    tfix = list(tau_fixed_s) if tau_fixed_s is not None else [None] * n_rc
    rfix = list(r_fixed_ohm) if r_fixed_ohm is not None else [None] * n_rc
    free_t = [k for k in range(n_rc) if tfix[k] is None]
    free_r = [k for k in range(n_rc) if rfix[k] is None]
    te, ve, oe, ie, lag, H = (pre[k] for k in ("te", "ve", "oe", "ie", "lag", "H"))
    y0 = ve - oe
    if r0_fixed_ohm is not None:
        # the R0 column then fits a deviation from the given value, pinned by a stiff prior row
        y0 = y0 - float(r0_fixed_ohm) * ie
    m_k = pre["m_k"]
    n_h = H.shape[1]
    nf = 1 + n_h
    nl = nf + len(free_r)
    # smoothness prior on the OCV correction (second differences, zero at both rests) and a
    # weak ridge, as rows appended to the linear problem (MAP)
    P = np.zeros((0, nl))
    if m_k:
        D = np.zeros((m_k, n_h + 2))
        for j in range(m_k):
            D[j, j:j + 3] = (1.0, -2.0, 1.0)
        D = D[:, 1:n_h + 1]
        P = np.zeros((m_k + n_h, nl))
        P[:m_k, 1:1 + n_h] = D * noise_V / ocv_curvature_V
        P[m_k:, 1:1 + n_h] = np.eye(n_h) * noise_V / (10 * ocv_curvature_V)
    lb = np.concatenate(([0.0], np.full(n_h, -np.inf), np.zeros(len(free_r))))
    if r0_fixed_ohm is not None:
        row = np.zeros((1, nl))
        row[0, 0] = 1e6 * max(float(np.sqrt(np.sum(ie ** 2))), 1e-9)
        P = np.vstack((P, row))
        lb[0] = -np.inf
    F = np.column_stack([ie, H])
    Gff = F.T @ F + P[:, :nf].T @ P[:, :nf]

    def full_tau(u):
        tau = np.array([np.nan if tk is None else float(tk) for tk in tfix])
        tau[free_t] = np.exp(u)
        return tau

    nfix = F.shape[1]
    G = np.zeros((nl, nl))
    G[:nfix, :nfix] = Gff

    # the same every evaluation: the ridge, and F'y without held resistances
    ridge = 1e-12 * np.eye(nl)
    held_r = any(rk is not None for rk in rfix)
    Fy0 = F.T @ y0

    # the RC columns by time constant: the start grid combines the same few taus many times
    phi_memo: dict[float, np.ndarray] = {}

    def basis(tk: float) -> np.ndarray:
        tk = float(tk)
        if tk not in phi_memo:
            if len(phi_memo) > 64:
                phi_memo.clear()
            phi_memo[tk] = rc_basis(te, t_ch, d_i, tk, lag)
        return phi_memo[tk]

    def solve(tau, with_a: bool = True):
        phi = [basis(tk) for tk in tau]
        y = y0 - sum((rfix[k] * phi[k] for k in range(n_rc) if rfix[k] is not None), np.zeros(y0.size))
        Phi = np.column_stack([phi[k] for k in free_r]) if free_r else np.zeros((y.size, 0))
        # normal equations, the fixed columns' Gram matrix precomputed (prior rows touch them only)
        FP = F.T @ Phi
        G[:nfix, nfix:] = FP
        G[nfix:, :nfix] = FP.T
        G[nfix:, nfix:] = Phi.T @ Phi
        g = np.concatenate((F.T @ y if held_r else Fy0, Phi.T @ y))
        sc = np.maximum(np.sqrt(np.diag(G)), 1e-300)
        try:
            coef = np.linalg.solve(G / np.outer(sc, sc) + ridge, g / sc) / sc
        except np.linalg.LinAlgError:
            coef = np.full(sc.size, -1.0)
        # the design matrix only where the residual vector is wanted (not for the start grid)
        A = np.column_stack((F, Phi)) if with_a else None
        # non-negative resistances: a few active-set passes on the normal equations (clamp the
        # negative ones at zero, solve for the rest)
        act = np.ones(sc.size, bool)
        for _ in range(sc.size):
            neg = act & (lb == 0) & (coef < 0)
            if not neg.any():
                break
            act &= ~neg
            coef = np.zeros(sc.size)
            Ga = G[np.ix_(act, act)] / np.outer(sc[act], sc[act])
            try:
                coef[act] = np.linalg.solve(Ga + 1e-12 * np.eye(act.sum()), g[act] / sc[act]) / sc[act]
            except np.linalg.LinAlgError:
                break
        # (columns still negative when the passes ran out are clamped too, and leave the active set)
        act &= ~((lb == 0) & (coef < 0))
        coef = np.where(act, coef, 0.0)
        rss = float(y @ y) - 2 * float(coef @ g) + float(coef @ G @ coef)
        return coef, rss, A, y, act

    u_ref = np.log(np.sort(np.asarray(tau_prior_s, float))) if tau_prior_s is not None else None
    w_prior = (prior_noise_V or noise_V) / tau_prior_sigma

    def prior_cost(tau):
        return 0.0 if u_ref is None or u_ref.size != n_rc else \
            float(np.sum((w_prior * (np.log(np.sort(tau)) - u_ref)) ** 2))

    cache: dict[bytes, tuple] = {}

    def evaluate(u):
        key = np.asarray(u, float).tobytes()
        if key not in cache:
            cache.clear()
            tau = full_tau(u)
            cache[key] = (tau,) + solve(tau)
        return cache[key]

    def resid(u):
        tau, coef, _, A, y, _ = evaluate(u)
        out = np.concatenate((A @ coef - y, P @ coef))
        if u_ref is not None and u_ref.size == n_rc:
            out = np.concatenate((out, w_prior * (np.log(np.sort(tau)) - u_ref)))
        return out

    col_r = {k: nf + j for j, k in enumerate(free_r)}

    def jac(u):
        # the exact variable-projection Jacobian (Golub & Pereyra 1973): with c(u) the
        # solution of the normal equations G_a c_a = A_a' y on the active (non-clamped)
        # columns, dr/du_k = v_k + A_a dc_a, with v_k = r_k d phi_k / d u_k the model's
        # derivative at fixed c and G_a dc_a = -(A_a' v_k + e_k (d phi_k / d u_k)' r);
        # one tau derivative per free pair instead of a finite-difference solve
        tau, coef, _, A, y, act = evaluate(u)
        r_dat = A @ coef - y
        aa = np.flatnonzero(act)
        Aa, Pa = A[:, aa], P[:, aa]
        Ga = Aa.T @ Aa + Pa.T @ Pa
        sc = np.maximum(np.sqrt(np.diag(Ga)), 1e-300)
        pos = {int(j): n for n, j in enumerate(aa)}
        n_pr = n_rc if u_ref is not None and u_ref.size == n_rc else 0
        out = np.zeros((r_dat.size + P.shape[0] + n_pr, len(free_t)))
        V = np.zeros((r_dat.size, len(free_t)))
        rhs = np.zeros((aa.size, len(free_t)))
        for p_, k in enumerate(free_t):
            dphi = tau[k] * _rc_basis_dtau(lag, d_i, tau[k])
            j = col_r.get(k)
            rk = float(coef[j]) if j is not None else float(rfix[k])
            V[:, p_] = rk * dphi
            if j is not None and j in pos:
                rhs[pos[j], p_] = float(dphi @ r_dat)
        rhs += Aa.T @ V
        try:
            dca = -np.linalg.solve(Ga / np.outer(sc, sc) + 1e-12 * np.eye(aa.size), rhs / sc[:, None]) / sc[:, None]
        except np.linalg.LinAlgError:
            dca = -np.linalg.lstsq(Ga, rhs, rcond=None)[0]
        out[:r_dat.size] = V + Aa @ dca
        out[r_dat.size:r_dat.size + P.shape[0]] = Pa @ dca
        if n_pr:
            fpos = {k: p_ for p_, k in enumerate(free_t)}
            for row, k in enumerate(np.argsort(tau)):
                if int(k) in fpos:
                    out[r_dat.size + P.shape[0] + row, fpos[int(k)]] = w_prior
        return out

    ulo, uhi = np.log(lo), np.log(hi)
    success = True
    if free_t:
        grid = np.geomspace(lo * 1.2, hi / 1.2, n_grid) if n_grid else np.zeros(0)
        cands = [np.array(cmb) for cmb in itertools.combinations(grid, len(free_t))]
        for w in warm_tau_s or []:
            w = np.sort(np.asarray(w, float))
            if w.size == n_rc and np.all(np.isfinite(w)):
                cands.append(np.clip(w[free_t], lo * 1.05, hi / 1.05))
        if not cands:
            cands = [np.geomspace(lo * 3, hi / 3, len(free_t))]
        best = min(cands, key=lambda tt: (lambda tau: solve(tau, False)[1] + prior_cost(tau))(full_tau(np.log(tt))))
        u0 = np.clip(np.log(best), ulo + 1e-6, uhi - 1e-6)
        if not np.all(np.isfinite(resid(u0))):
            # a degenerate design (e.g. a SOC move whose charge column is all zero): nothing to fit
            raise DataError(f"pulse set of {t[-1]:.4g} s: the model's terms are not finite at the start values "
                            "(a degenerate set: no current change or no charge moved where one is expected)")
        sol = least_squares(resid, u0,
                            bounds=(np.full(len(free_t), ulo), np.full(len(free_t), uhi)), method="trf",
                            x_scale=1.0, max_nfev=100 * len(free_t), jac=jac if analytic_jac else "2-point")
        u_opt, success = sol.x, bool(sol.success)
    else:
        u_opt = np.zeros(0)
    tau_u = full_tau(u_opt)
    coef, _, _, y, _ = solve(tau_u)
    r_u = np.array([np.nan if rk is None else float(rk) for rk in rfix])
    r_u[free_r] = coef[nf:]
    r0 = float(coef[0]) + (float(r0_fixed_ohm) if r0_fixed_ohm is not None else 0.0)
    beta = coef[1:nf]
    # ---- full-problem Jacobian at the optimum (prior rows included): standard errors, correlations
    phi = [rc_basis(te, t_ch, d_i, tk, lag) for tk in tau_u]
    names = ["r0"] + [f"ocv{j + 1}" for j in range(n_h)] + [f"r#{k}" for k in free_r] + \
        [f"tau#{k}" for k in free_t]
    J = np.column_stack([ie, H] + [phi[k] for k in free_r] +
                        [r_u[k] * _rc_basis_dtau(lag, d_i, tau_u[k]) for k in free_t])
    Jp = np.hstack((P, np.zeros((P.shape[0], len(free_t)))))
    res = J[:, :nl] @ coef - y
    npts, npar = len(y), 1 + len(free_r) + len(free_t)
    s2 = float(res @ res) / max(npts - npar - n_h, 1)
    se_u: dict[str, float] = {nm: np.nan for nm in names}
    cor_u: dict[tuple[str, str], float] = {}
    try:
        JJ = np.vstack((J, Jp * np.sqrt(s2) / noise_V))
        js = np.maximum(np.sqrt(np.sum(JJ ** 2, axis=0)), 1e-300)
        cov = np.linalg.inv((JJ / js).T @ (JJ / js)) / np.outer(js, js) * s2
        d = np.sqrt(np.maximum(np.diag(cov), 0.0))
        se_u = {nm: float(d[k]) for k, nm in enumerate(names)}
        keep = [k for k, nm in enumerate(names) if not nm.startswith("ocv")]
        for p_, q_ in itertools.combinations(keep, 2):
            if d[p_] > 0 and d[q_] > 0:
                cor_u[(names[p_], names[q_])] = float(cov[p_, q_] / (d[p_] * d[q_]))
    except np.linalg.LinAlgError:
        pass
    # ---- pairs ordered by tau, names r1/tau1 ... in that order
    order = np.argsort(tau_u)
    rank = {int(old): new for new, old in enumerate(order, start=1)}

    def rename(nm: str) -> str:
        return f"{nm.split('#')[0]}{rank[int(nm.split('#')[1])]}" if "#" in nm else nm
    tau, r = tau_u[order], r_u[order]
    se = {rename(k): val for k, val in se_u.items() if not k.startswith("ocv")}
    correl = {(rename(a_), rename(b_)): val for (a_, b_), val in cor_u.items()}
    fixed = {f"tau{rank[k]}" for k in range(n_rc) if tfix[k] is not None} | \
        {f"r{rank[k]}" for k in range(n_rc) if rfix[k] is not None}
    # ---- identifiability
    at_b = []
    for k in range(n_rc):
        if f"tau{k + 1}" not in fixed and (abs(np.log(tau[k] / lo)) < 0.02 or abs(np.log(hi / tau[k])) < 0.02):
            at_b.append(f"tau{k + 1}")
        if f"r{k + 1}" not in fixed and r[k] <= 1e-3 * max(float(np.sum(r)), 1e-12):
            at_b.append(f"r{k + 1}")
    identified, why = {}, {}
    for k in range(n_rc):
        nm_t, nm_r = f"tau{k + 1}", f"r{k + 1}"
        reasons = []
        ok_seg = [sg for sg in segs if sg["duration_s"] >= MIN_SEGMENT_TAUS * tau[k]
                  and sg["dt_edge_s"] <= tau[k] / MIN_SAMPLES_PER_TAU]
        if not ok_seg:
            longest = max((sg["duration_s"] for sg in segs), default=np.nan)
            reasons.append(f"no rest or pulse of >= {MIN_SEGMENT_TAUS:g} x {tau[k]:.3g} s logged at <= "
                           f"{tau[k] / MIN_SAMPLES_PER_TAU:.3g} s after its edge (longest {longest:.4g} s, "
                           f"finest logging {dt_min:.3g} s)")
        if nm_t in at_b or nm_r in at_b:
            reasons.append("at a bound")
        rel_t = se.get(nm_t, np.nan) / tau[k]
        rel_r = se.get(nm_r, np.nan) / r[k] if r[k] > 0 else np.inf
        if nm_t not in fixed and not (np.isfinite(rel_t) and rel_t <= MAX_REL_SE_TAU):
            reasons.append(f"tau standard error {100 * rel_t:.0f} % (> {100 * MAX_REL_SE_TAU:.0f} %)")
        if nm_r not in fixed and not (np.isfinite(rel_r) and rel_r <= MAX_REL_SE_R):
            reasons.append(f"R standard error {100 * rel_r:.0f} % (> {100 * MAX_REL_SE_R:.0f} %)")
        for nm in (nm_t, nm_r):
            if nm in fixed:
                identified[nm], why[nm] = False, "held at the neighbouring SOC points' value"
            else:
                identified[nm] = not reasons
                if reasons:
                    why[nm] = "; ".join(reasons)
    rel0 = se.get("r0", np.nan) / r0 if r0 > 0 else np.inf
    identified["r0"] = bool(np.isfinite(rel0) and rel0 <= 0.1) and r0_fixed_ohm is None
    if r0_fixed_ohm is not None:
        fixed.add("r0")
        why["r0"] = "held at the value of the current edges"
    elif not identified["r0"]:
        why["r0"] = "no clean current edge in the set"
    # ---- the residual over the set: every pulse row and up to 4000 others, evenly spaced
    pr = int(pulse_rows) if pulse_rows else 0
    full = i[ev] * r0 + ocv[ev]
    lag_f = pre["lag_ev"]
    for k in range(n_rc):
        full += r[k] * rc_basis(t[ev], t_ch, d_i, tau[k], lag_f)
    if m_k:
        full = full + pre["H_ev"] @ beta
    err = v[ev] - full
    rmse = float(np.sqrt(np.mean(err ** 2)) * 1e3)
    in_p = ev < pr
    rmse_p = float(np.sqrt(np.mean(err[in_p] ** 2)) * 1e3) if in_p.sum() > 1 else np.nan
    rss = max(float(res @ res), 1e-30)
    k_eff = npar + n_h
    aic = npts * np.log(rss / npts) + 2 * k_eff
    bic = npts * np.log(rss / npts) + np.log(npts) * k_eff
    ok = all(identified.get(f"tau{k + 1}", False) for k in range(n_rc)) and success
    msg = "all time constants identified" if ok else "; ".join(
        f"{nm}: {w}" for nm, w in why.items() if nm.startswith("tau"))
    return PulseSetFit(n_rc=n_rc, r0_ohm=r0, r_ohm=r.tolist(), tau_s=tau.tolist(),
                       c_F=(tau / np.where(r > 0, r, np.nan)).tolist(),
                       ocv_knots_x=np.linspace(0.0, 1.0, m_k + 2),
                       ocv_knots_V=np.concatenate(([0.0], beta, [] if ocv_free_end else [0.0])),
                       stderr=se, correl=correl, identified=identified, why=why, at_bound=at_b, rmse_mV=rmse,
                       rmse_pulses_mV=rmse_p, aic=float(aic), bic=float(bic), n_points=npts,
                       tau_bounds_s=(float(lo), float(hi)), success=ok, message=msg, residuals_V=err, residual_rows=ev,
                       fixed=sorted(fixed))


