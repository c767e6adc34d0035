"""What an RC-pair fit returns, and the bookkeeping both fits share.

:class:`RelaxationFit` (alias :data:`RCFit`) holds one fit's parameters,
standard errors, quality figures and bound flags, and prints an lmfit-style
:meth:`~RelaxationFit.report`.  The helpers here turn an lmfit result into
those fields: which parameters sit at a bound (:func:`_at_bound`), the pairs
ordered by increasing time constant (:func:`_sorted_pairs`,
:func:`_rename_bounds`), and the time-log decimation of a relaxation
(:func:`log_decimate`) both fits use, or its binning (:func:`log_bin`, the relaxation fit).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import lmfit
import numpy as np

#: MINPACK tolerances: the start is already near the optimum (variable projection), so a
#: relative change of 1e-6 in the sum of squares / parameters is converged for 4 significant digits.
_LEASTSQ_OPTS = {"ftol": 1e-6, "xtol": 1e-6}

#: Closeness to a bound (x10 in log for tau) that counts as "at a bound" (see :func:`_at_bound`).
BOUND_TOL = 2e-3


@dataclass
class RelaxationFit:
    """Result of :func:`fit_relaxation` / :func:`fit_pulse_rest`.

    Attributes
    ----------
    n_rc : int
    ocv_V : float
        OCV after the pulse (infinite-rest voltage), V.
    r_ohm, tau_s, c_F : list of float
        RC pairs ordered by increasing tau.
    stderr : dict or None
        Standard error of each parameter (``ocv``, ``r1``, ``tau1``, ...,
        ``r0``, ``ocv_slope``), None when the covariance is unavailable.
    rmse_mV : float
        RMS residual over all samples given (mV).
    residuals_V : ndarray
        Data - model at every sample given (V).
    at_bound : list of str
        Parameters at (or within 0.2 % of) a bound.
    success : bool
        Converged, covariance available, no parameter at a bound.
    aic, bic : float
        lmfit's information criteria on the decimated points (relaxation fit: the log bins).
    message : str
    r0_ohm : float or None
        Series resistance (pulse + rest fit only).
    n_points : int
        Decimated samples used in the fit.
    dt_s : float
        Sampling interval after the edge.
    tau_bounds_s : tuple of float
    correl : dict or None
        Correlation of each pair of varied parameters, ``{("r1", "tau1"): 0.95, ...}``
        (tau-sorted numbering), None when the covariance is unavailable.
    """

    n_rc: int
    ocv_V: float
    r_ohm: list[float]
    tau_s: list[float]
    c_F: list[float]
    stderr: dict[str, float] | None
    rmse_mV: float
    residuals_V: np.ndarray
    at_bound: list[str]
    success: bool
    aic: float
    bic: float
    message: str
    r0_ohm: float | None = None
    n_points: int = 0
    dt_s: float = float("nan")
    tau_bounds_s: tuple[float, float] = (float("nan"), float("nan"))
    method: str = "relaxation"
    extra: dict[str, Any] = field(default_factory=dict)
    correl: dict[tuple[str, str], float] | None = None

    def report(self, min_correl: float = 0.1) -> str:
        """Readable summary (values, standard errors, quality, correlations of at
        least *min_correl*), like lmfit's ``fit_report``."""
        se = self.stderr or {}

        def fmt(name: str, val: float, unit: str, scale: float = 1.0) -> str:
            e = se.get(name)
            es = f" +/- {e * scale:.4g}" if e is not None and np.isfinite(e) else " +/- (n/a)"
            rel = f" ({100 * e / abs(val):.1f} %)" if e is not None and np.isfinite(e) and val else ""
            flag = "  [AT BOUND]" if name in self.at_bound else ""
            return f"    {name:<10s} = {val * scale:.6g}{es} {unit}{rel}{flag}"

        lines = [f"[[{self.method} fit, {self.n_rc} RC pair(s)]]",
                 f"    status     : {'OK' if self.success else 'NOT RELIABLE'} - {self.message}",
                 f"    points     : {self.n_points} fitted (decimated / log bins), sampling {self.dt_s:.3g} s after the edge",
                 f"    tau bounds : {self.tau_bounds_s[0]:.4g} .. {self.tau_bounds_s[1]:.4g} s",
                 f"    RMSE       : {self.rmse_mV:.4f} mV;  AIC {self.aic:.2f}  BIC {self.bic:.2f}",
                 "[[Variables]]",
                 fmt("ocv", self.ocv_V, "V")]
        if self.r0_ohm is not None:
            lines.append(fmt("r0", self.r0_ohm, "mOhm", 1e3))
        for k, (r, tau, c) in enumerate(zip(self.r_ohm, self.tau_s, self.c_F), start=1):
            lines.append(fmt(f"r{k}", r, "mOhm", 1e3))
            lines.append(fmt(f"tau{k}", tau, "s"))
            lines.append(f"    c{k:<9d} = {c:.6g} F")
        if self.correl:
            big = sorted(((abs(c), a, b, c) for (a, b), c in self.correl.items() if abs(c) >= min_correl),
                         reverse=True)
            if big:
                lines.append(f"[[Correlations]] (unreported correlations are < {min_correl:.3f})")
                lines += [f"    {f'C({a}, {b})':<14s} = {c:+.4f}" for _, a, b, c in big]
        return "\n".join(lines)


#: The name the issue tracker and the result objects use for a fit (:meth:`CharacterisationResult.fit_report`).
RCFit = RelaxationFit


def log_decimate(t: np.ndarray, max_points: int) -> np.ndarray:
    """Indices of at most ``max_points`` samples of increasing *t* (>= 0),
    log-spaced in time (all samples kept when there are few)."""
    n = len(t)
    if n <= max_points:
        return np.arange(n)
    t0 = max(float(t[t > 0].min()) if (t > 0).any() else 1.0, 1e-9)
    targets = np.geomspace(t0, float(t[-1]), max_points)
    idx = np.searchsorted(t, targets)
    idx = np.unique(np.concatenate(([0], np.clip(idx, 0, n - 1), [n - 1])))
    return idx


def log_bin(t: np.ndarray, v: np.ndarray, max_points: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Samples of increasing *t* (>= 0) averaged in at most ``max_points`` bins log-spaced in
    time: bin mean time, mean value and sample count (every sample kept when there are few).

    Unlike :func:`log_decimate`, which keeps one sample per bin, the mean keeps the
    information of all of them (its noise falls as 1 / sqrt(count), so a fit weights each
    bin by sqrt(count)): a rest logged at 0.1 s for 60 s holds 600 fast samples, of which
    decimation to 600 points over 4.5 decades keeps ~250 (tau1 uncertain by 2.6 % instead
    of 1.9 % at 40 degC on the known-truth cell).  A bin spans ~1.7 % of its time, so the
    mean of an exponential over it is its value at the mean time within ~1e-4 relative."""
    n = len(t)
    if n <= max_points:
        return np.asarray(t, float), np.asarray(v, float), np.ones(n)
    starts = log_decimate(t, max_points)
    counts = np.diff(np.append(starts, n)).astype(float)
    return np.add.reduceat(t, starts) / counts, np.add.reduceat(v, starts) / counts, counts


def _warm_values(warm_start, n_rc: int):
    if warm_start is None:
        return None
    if isinstance(warm_start, RelaxationFit):
        r, tau = warm_start.r_ohm, warm_start.tau_s
    elif isinstance(warm_start, dict):
        r, tau = warm_start.get("r_ohm"), warm_start.get("tau_s")
    else:
        return None
    if r is None or tau is None or len(r) != n_rc or not np.all(np.isfinite(r)) or not np.all(np.isfinite(tau)):
        return None
    return np.asarray(r, dtype=float), np.asarray(tau, dtype=float)


def _at_bound(params: lmfit.Parameters, names: list[str]) -> list[str]:
    """Names of parameters at a bound: tau within 2 % (in log) of a bound; a
    resistance at its numerical bound or carrying less than 0.1 % of the
    total resistance of the fitted pairs (a pair without amplitude is not
    identified)."""
    out = []
    r_total = sum(abs(params[nm].value) for nm in names if nm.startswith("r")) or 1.0
    for nm in names:
        p = params[nm]
        lo, hi, x = p.min, p.max, p.value
        if nm.startswith("tau"):
            if np.isfinite(lo) and lo > 0 and abs(np.log(x / lo)) < 10 * BOUND_TOL or np.isfinite(hi) and abs(np.log(hi / x)) < 10 * BOUND_TOL:
                out.append(nm)
        else:
            span = (hi - lo) if np.isfinite(hi) and np.isfinite(lo) else max(abs(x), 1e-12)
            near_lo = np.isfinite(lo) and x - lo <= 1e-6 * span
            near_hi = np.isfinite(hi) and hi - x <= 1e-6 * span
            tiny = nm.startswith("r") and abs(x) < 1e-3 * r_total
            if near_lo or near_hi or tiny:
                out.append(nm)
    return out


def _sorted_pairs(r: np.ndarray, tau: np.ndarray, se: dict | None):
    order = np.argsort(tau)
    r, tau = np.asarray(r)[order], np.asarray(tau)[order]
    if se is not None:
        # renumber the pairs; R0 (pulse + rest fit) is not a pair and keeps its name
        se2 = {k: v for k, v in se.items()
               if k == "r0" or not (k[:1] == "r" and k[1:].isdigit()) and not k.startswith("tau")}
        for new, old in enumerate(order, start=1):
            se2[f"r{new}"] = se.get(f"r{old + 1}", np.nan)
            se2[f"tau{new}"] = se.get(f"tau{old + 1}", np.nan)
        se = se2
    return r, tau, order, se


def _finish(result: lmfit.minimizer.MinimizerResult, names_bound: list[str]) -> tuple[dict | None, list[str], bool, str]:
    se = None
    if result.errorbars:
        se = {nm: (float(p.stderr) if p.stderr is not None else np.nan) for nm, p in result.params.items()
              if p.vary}
    at_b = _at_bound(result.params, names_bound)
    ok = bool(result.success) and bool(result.errorbars) and not at_b and \
        se is not None and all(np.isfinite(v) for v in se.values())
    if ok:
        msg = "converged; all parameters inside their bounds"
    else:
        why = []
        if not result.success:
            why.append(f"lmfit did not converge ({result.message})")
        if not result.errorbars:
            why.append("no covariance (parameters not identifiable from these data)")
        if at_b:
            why.append("at bound: " + ", ".join(at_b))
        msg = "; ".join(why) or "standard errors not finite"
    return se, at_b, ok, msg


def _renumber(nm: str, rank: dict[int, int]) -> str:
    """Parameter name in the tau-sorted numbering (``r2`` -> ``r1`` if pair 2 is the faster)."""
    for pre in ("tau", "r", "x"):
        if nm.startswith(pre) and nm[len(pre):].isdigit() and nm != "r0":
            return f"{pre}{rank.get(int(nm[len(pre):]), int(nm[len(pre):]))}"
    return nm


def _rename_bounds(at_b: list[str], order: np.ndarray) -> list[str]:
    """Map parameter names at a bound to the tau-sorted numbering."""
    rank = {int(old) + 1: new for new, old in enumerate(order, start=1)}
    return [_renumber(nm, rank) for nm in at_b]


def _correlations(result: lmfit.minimizer.MinimizerResult, order: np.ndarray
                  ) -> dict[tuple[str, str], float] | None:
    """Correlations between the varied parameters of an lmfit result, in the tau-sorted numbering."""
    if not result.errorbars:
        return None
    rank = {int(old) + 1: new for new, old in enumerate(order, start=1)}
    names = [nm for nm, p in result.params.items() if p.vary]
    out: dict[tuple[str, str], float] = {}
    for i, a in enumerate(names):
        c = result.params[a].correl or {}
        for b in names[i + 1:]:
            if b in c and np.isfinite(c[b]):
                out[(_renumber(a, rank), _renumber(b, rank))] = float(c[b])
    return out

