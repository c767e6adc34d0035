"""RC pairs from the voltage relaxation after a pulse (lmfit).

Relaxation model (METHOD.md section 3), written with cyclerkit's sign
(current > 0 charges; the paper's ``I`` is ``-current_A``)::

    V(t) = OCV + sum_k  I * R_k * (1 - exp(-t_p / tau_k)) * exp(-t / tau_k)

for ``t >= 0`` measured from the end of a constant-current pulse of current
``I`` and length ``t_p`` that started from rest: the RC branch k charges to
``I R_k (1 - exp(-t_p/tau_k))`` during the pulse and decays afterwards.  In the
paper's form ``V = OCV - sum a_k exp(-t/tau_k)`` with ``a_k = -I R_k (1 -
exp(-t_p/tau_k))``.  ``C_k = tau_k / R_k``.

Fitting strategy
----------------
* The rest is averaged into at most ``max_points`` bins log-spaced in time
  from the edge (:func:`.rc_result.log_bin`, each bin weighted by the square root
  of its sample count), so each fit stays cheap and no sample's information is
  dropped; the RMSE is reported on *all* samples of the rest.
* Bounds follow what the data can identify: ``3 x dt <= tau <= rest / 3``
  (``dt`` = sampling interval right after the edge); ``R_k >= 0``.
* Initial guesses come from a linear method: for every combination of time
  constants on a log grid between the bounds the amplitudes and the OCV are a
  linear least-squares problem; the best combination with physical (R > 0)
  amplitudes starts the non-linear fit.  A warm start (the neighbouring SOC's
  fit) is used instead when it fits the data better.
* Variable projection then refines the time constants alone (OCV and
  amplitudes solved linearly inside, scipy ``least_squares`` on log tau), and
  the full non-linear fit is lmfit's Levenberg-Marquardt (``leastsq``) with
  the bounds, started there; standard errors come from its covariance.  A fit
  is reported as ``success`` only when lmfit converged, the covariance exists
  and no parameter sits at a bound (those are listed in ``at_bound``; a pair
  carrying < 0.1 % of the resistance counts as at its bound).
* The RC branches must be relaxed when the pulse starts (a long rest before
  it); the first rest samples still carrying current, or logged within half a
  sampling interval of the edge, are skipped (:func:`.rc_windows.relaxation_window`).

Limits: the parameters are taken as constant over the window (a 10 % DOD step
at low SOC, where R1(SOC) moves fast, gives a window average); the relaxation
fit cannot see time constants longer than a third of the rest (Nissan's 40 s
rests) or shorter than three samples (its 60 s-logged 1 h rests).

:mod:`.rc_pulse_rest` fits the whole pulse + rest instead; :mod:`.rc_fit`
runs either over every analysable rest of a record.
"""
from __future__ import annotations

import itertools

import lmfit
import numpy as np

from ..errors import DataError
from .rc_result import (_LEASTSQ_OPTS, RelaxationFit, _correlations, _finish, _rename_bounds, _sorted_pairs,
                        _warm_values, log_bin, log_decimate)


def _gain(tau: np.ndarray, pulse_s: float) -> np.ndarray:
    return -np.expm1(-pulse_s / np.asarray(tau, dtype=float))


def _relax_model(t: np.ndarray, ocv: float, r: np.ndarray, tau: np.ndarray, current_A: float,
                 pulse_s: float) -> np.ndarray:
    g = current_A * np.asarray(r) * _gain(tau, pulse_s)
    return ocv + np.exp(-t[:, None] / np.asarray(tau)[None, :]) @ g


def _linear_grid_start(t: np.ndarray, v: np.ndarray, n_rc: int, tau_min: float, tau_max: float,
                       current_A: float, pulse_s: float, n_grid: int = 14):
    """Best (ocv, R, tau) over a log grid of time constants by linear least squares.

    All combinations are solved at once from the Gram matrix of the basis
    ``[1, exp(-t / tau_j)]`` (normal equations, batched small solves)."""
    grid = np.geomspace(tau_min, tau_max, n_grid)
    A = np.hstack((np.ones((len(t), 1)), np.exp(-t[:, None] / grid[None, :])))
    G = A.T @ A
    g = A.T @ v
    combos = np.array(list(itertools.combinations(range(1, n_grid + 1), n_rc)))
    cols = np.hstack((np.zeros((len(combos), 1), dtype=int), combos))
    Gs = G[cols[:, :, None], cols[:, None, :]]
    gs = g[cols]
    try:
        coef = np.linalg.solve(Gs + 1e-14 * np.trace(G) * np.eye(n_rc + 1)[None], gs[..., None])[..., 0]
    except np.linalg.LinAlgError:
        coef = np.full(gs.shape, np.nan)
    sse = float(v @ v) - np.einsum("ij,ij->i", coef, gs)
    taus_all = grid[combos - 1]
    r_all = coef[:, 1:] / (current_A * _gain(taus_all, pulse_s))
    good = np.all(r_all > 0, axis=1) & np.all(np.isfinite(coef), axis=1)
    if not good.any():
        # no physical combination: spread the time constants and give each pair an equal share
        taus = np.geomspace(tau_min * 2, tau_max / 2, n_rc) if n_rc > 1 else np.array([np.sqrt(tau_min * tau_max)])
        span = abs(float(v[0] - v[-1])) or 1e-4
        r = np.full(n_rc, span / max(abs(current_A), 1e-12) / n_rc)
        return float(v[-1]), r, taus
    j = int(np.flatnonzero(good)[np.argmin(sse[good])])
    return float(coef[j, 0]), r_all[j], taus_all[j]


def _sse_for(t, v, r, tau, current_A, pulse_s) -> tuple[float, float]:
    """SSE and best OCV for fixed R, tau (OCV solved linearly)."""
    shape = _relax_model(t, 0.0, r, tau, current_A, pulse_s)
    ocv = float(np.mean(v - shape))
    return float(np.sum((v - shape - ocv) ** 2)), ocv


def _vp_refine(t: np.ndarray, v: np.ndarray, tau0: np.ndarray, tau_min: float, tau_max: float,
               current_A: float, pulse_s: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Variable projection: optimise log(tau) only, with OCV and the
    amplitudes solved by linear least squares inside (fast and robust; the
    lmfit fit that follows then starts at the optimum)."""
    from scipy.optimize import least_squares
    lo, hi = np.log(tau_min), np.log(tau_max)
    u0 = np.clip(np.log(tau0), lo + 1e-6, hi - 1e-6)
    ones = np.ones((len(t), 1))

    def lin(u):
        A = np.hstack((ones, np.exp(-t[:, None] / np.exp(u)[None, :])))
        try:
            coef = np.linalg.solve(A.T @ A, A.T @ v)
        except np.linalg.LinAlgError:
            coef = np.linalg.lstsq(A, v, rcond=None)[0]
        return A, coef

    def res(u):
        A, coef = lin(u)
        return A @ coef - v

    def jac(u):
        # Golub-Pereyra derivative of the projected residual r = A c(u) - v with respect to
        # log tau: column k of A is exp(-t / tau_k), so dA/du_k = exp(-t / tau_k) t / tau_k
        A, coef = lin(u)
        r = A @ coef - v
        try:
            Q = A @ np.linalg.inv(A.T @ A)
        except np.linalg.LinAlgError:
            Q = np.linalg.pinv(A).T
        out = np.empty((len(t), len(u)))
        for k in range(len(u)):
            a = A[:, k + 1] * (t / np.exp(u[k]))
            out[:, k] = coef[k + 1] * (a - Q @ (A.T @ a)) - (a @ r) * Q[:, k + 1]
        return out

    sol = least_squares(res, u0, jac=jac, bounds=(np.full(len(u0), lo), np.full(len(u0), hi)), method="trf",
                        x_scale=1.0, max_nfev=200)
    _, coef = lin(sol.x)
    tau = np.exp(sol.x)
    r = coef[1:] / (current_A * _gain(tau, pulse_s))
    return float(coef[0]), r, tau


def fit_relaxation(time_s: np.ndarray, voltage_V: np.ndarray, *, current_A: float, pulse_duration_s: float,
                   n_rc: int = 2, dt_s: float | None = None, warm_start: RelaxationFit | dict | None = None,
                   t_edge_s: float | None = None, max_points: int = 1000, tau_min_samples: float = 3.0,
                   tau_max_fraction: float = 1.0 / 3.0, max_nfev: int | None = None) -> RelaxationFit:
    """Fit ``n_rc`` RC pairs to the voltage relaxation after a pulse.

    Parameters
    ----------
    time_s, voltage_V : array
        Samples of the rest (s, V), in time order.
    current_A : float
        Current of the pulse before the rest (A, > 0 = charge).
    pulse_duration_s : float
        Length of that pulse (s), for the amplitude correction
        ``a_k = I R_k (1 - exp(-t_p / tau_k))``.
    n_rc : {1, 2, 3}
    dt_s : float, optional
        Sampling interval right after the edge (default: median of the first
        five intervals); sets the lower tau bound ``tau_min_samples * dt_s``.
    warm_start : RelaxationFit or dict, optional
        Previous fit (e.g. the neighbouring SOC) used as initial guess when it
        fits these data better than the linear-grid guess.
    t_edge_s : float, optional
        Time of the current edge (default ``time_s[0]``).
    max_points : int
        Largest number of (log-spaced) bins of samples the non-linear fit uses
        (:func:`.rc_result.log_bin`).
    tau_min_samples, tau_max_fraction : float
        Bounds ``tau_min_samples * dt <= tau <= tau_max_fraction * rest``.
    max_nfev : int, optional
        Cap on the Levenberg-Marquardt evaluations (default lmfit's, ``2000 (n + 1)``): a fit
        that only serves a model comparison need not wander along a flat (degenerate) valley;
        one stopped there is reported as not converged.

    Returns
    -------
    RelaxationFit

    Raises
    ------
    DataError
        If the rest is too short for the sampling (fewer than ``2 n_rc + 4``
        samples, or ``tau_max <= 1.5 tau_min``) or the pulse current is zero.
    """
    if n_rc not in (1, 2, 3):
        raise DataError(f"n_rc must be 1, 2 or 3, got {n_rc!r}")
    t_all = np.asarray(time_s, dtype=float)
    v_all = np.asarray(voltage_V, dtype=float)
    ok = np.isfinite(t_all) & np.isfinite(v_all)
    t_all, v_all = t_all[ok], v_all[ok]
    edge = float(t_all[0]) if t_edge_s is None else float(t_edge_s)
    keep = t_all >= edge
    t_all, v_all = t_all[keep] - edge, v_all[keep]
    if abs(current_A) < 1e-12:
        raise DataError("the pulse before the rest carries no current: an RC fit needs a current pulse")
    if not np.isfinite(pulse_duration_s) or pulse_duration_s <= 0:
        raise DataError(f"pulse_duration_s must be > 0, got {pulse_duration_s!r}")
    need = 2 * n_rc + 4
    if len(t_all) < need:
        raise DataError(f"the rest has {len(t_all)} samples: a {n_rc}-RC relaxation fit needs at least {need} "
                        "(a longer rest or faster logging is needed)")
    if dt_s is None:
        d = np.diff(t_all[: 6])
        d = d[d > 0]
        dt_s = float(np.median(d)) if len(d) else float("nan")
    rest_s = float(t_all[-1])
    tau_min = tau_min_samples * dt_s
    tau_max = tau_max_fraction * rest_s
    if not (np.isfinite(tau_min) and tau_max > 1.5 * tau_min):
        raise DataError(f"rest of {rest_s:.4g} s sampled every {dt_s:.3g} s cannot identify a time constant: "
                        f"tau must lie between {tau_min_samples:g} samples ({tau_min:.3g} s) and "
                        f"{tau_max_fraction:.2g} of the rest ({tau_max:.3g} s); a longer rest or faster "
                        "logging is needed")
    t, v, counts = log_bin(t_all, v_all, max_points)
    wts = np.sqrt(counts)
    g_idx = log_decimate(t, 300)
    ocv0, r0_, tau0 = _linear_grid_start(t[g_idx], v[g_idx], n_rc, tau_min, tau_max, current_A, pulse_duration_s)
    tau0 = np.clip(tau0, tau_min * 1.05, tau_max / 1.05)
    warm = _warm_values(warm_start, n_rc)
    start_note = "linear tau-grid start"
    if warm is not None:
        wr, wt = warm
        wt = np.clip(wt, tau_min * 1.05, tau_max / 1.05)
        sse_w, ocv_w = _sse_for(t, v, wr, wt, current_A, pulse_duration_s)
        sse_g, _ = _sse_for(t, v, r0_, tau0, current_A, pulse_duration_s)
        if sse_w < sse_g:
            r0_, tau0, ocv0 = wr, wt, ocv_w
            start_note = "warm start"
    try:
        ocv_p, r_p, tau_p = _vp_refine(t[g_idx], v[g_idx], tau0, tau_min, tau_max, current_A, pulse_duration_s)
        if np.all(r_p > 0) and np.all(np.isfinite(r_p)):
            ocv0, r0_, tau0 = ocv_p, r_p, np.clip(tau_p, tau_min * (1 + 1e-9), tau_max * (1 - 1e-9))
    except (ValueError, np.linalg.LinAlgError):
        pass
    v_span = float(np.ptp(v_all)) + 1e-3
    r_max = max(50.0 * v_span / abs(current_A), 10.0 * float(np.max(r0_)))
    params = lmfit.Parameters()
    params.add("ocv", value=ocv0, min=float(v_all.min()) - 5 * v_span, max=float(v_all.max()) + 5 * v_span)
    for k in range(n_rc):
        params.add(f"r{k + 1}", value=float(np.clip(r0_[k], r_max * 1e-6, r_max * 0.9)), min=0.0, max=r_max)
        params.add(f"tau{k + 1}", value=float(tau0[k]), min=tau_min, max=tau_max)

    def resid(p):
        pv = p.valuesdict()
        r = np.array([pv[f"r{k + 1}"] for k in range(n_rc)])
        tau = np.array([pv[f"tau{k + 1}"] for k in range(n_rc)])
        return (_relax_model(t, pv["ocv"], r, tau, current_A, pulse_duration_s) - v) * wts

    def jac(p):
        # analytic Jacobian (columns in the order the parameters were added: ocv, r1, tau1, r2, ...):
        # one model evaluation per Levenberg-Marquardt step instead of 2 n_rc + 2
        pv = p.valuesdict()
        out = np.empty((t.size, 1 + 2 * n_rc))
        out[:, 0] = 1.0
        for k in range(n_rc):
            rk, tk = pv[f"r{k + 1}"], pv[f"tau{k + 1}"]
            e = np.exp(-t / tk)
            eg = np.exp(-pulse_duration_s / tk)
            g = -np.expm1(-pulse_duration_s / tk)
            out[:, 1 + 2 * k] = current_A * g * e
            out[:, 2 + 2 * k] = current_A * rk * e * (g * t - eg * pulse_duration_s) / tk ** 2
        return out * wts[:, None]

    res = lmfit.minimize(resid, params, method="leastsq", nan_policy="omit", Dfun=jac, max_nfev=max_nfev,
                         **_LEASTSQ_OPTS)
    pv = res.params.valuesdict()
    r = np.array([pv[f"r{k + 1}"] for k in range(n_rc)])
    tau = np.array([pv[f"tau{k + 1}"] for k in range(n_rc)])
    names = [f"r{k + 1}" for k in range(n_rc)] + [f"tau{k + 1}" for k in range(n_rc)]
    se, at_b, success, msg = _finish(res, names)
    full = v_all - _relax_model(t_all, pv["ocv"], r, tau, current_A, pulse_duration_s)
    rs, ts, order, se = _sorted_pairs(r, tau, se)
    at_b = _rename_bounds(at_b, order)
    correl = _correlations(res, order)
    return RelaxationFit(
        n_rc=n_rc, ocv_V=float(pv["ocv"]), r_ohm=rs.tolist(), tau_s=ts.tolist(),
        c_F=(ts / np.where(rs > 0, rs, np.nan)).tolist(), stderr=se,
        rmse_mV=float(np.sqrt(np.mean(full ** 2)) * 1e3), residuals_V=full, at_bound=at_b,
        success=success, aic=float(res.aic), bic=float(res.bic), message=f"{msg} ({start_note})",
        n_points=len(t), dt_s=float(dt_s), tau_bounds_s=(float(tau_min), float(tau_max)), correl=correl)

