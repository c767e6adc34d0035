"""RC pairs of every analysable pulse/rest of a record (lmfit), n = 1, 2, 3 compared by BIC.

:func:`fit_all` runs the relaxation fit (:func:`.rc_relaxation.fit_relaxation`)
or the pulse + rest fit (:func:`.rc_pulse_rest.fit_pulse_rest`), or
``"auto"`` (the relaxation fit, replaced by the pulse + rest fit where only
that one is good), over every rest that directly follows a CC step or pulse
(:func:`.rc_windows.analysable_rests`), warm-starting each from the
neighbouring SOC; :func:`fit_all_detailed` also returns the fit objects
(whose :meth:`~.rc_result.RelaxationFit.report` the characterisation result
shows).  :func:`fast_pair_fits` refits the rests too short for n pairs with
one pair.

The module also re-exports the fitting API, so ``rc_fit.fit_relaxation``,
``rc_fit.fit_pulse_rest``, ``rc_fit.RelaxationFit`` and the window helpers
keep working.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from ..errors import DataError
from .rc_pulse_rest import fit_pulse_rest, piecewise_current
from .rc_relaxation import fit_relaxation
from .rc_result import BOUND_TOL, RCFit, RelaxationFit, log_decimate
from .rc_windows import _LOAD, analysable_rests, relaxation_window

#: Levenberg-Marquardt evaluations allowed to a fit that serves only the BIC comparison (a pair
#: count other than the reported one): a third pair on two-pair data wanders for ~300 along a flat
#: valley and is then reported as not converged; those that converge need < 80.
COMPARE_MAX_NFEV = 200

__all__ = ["fit_all", "fit_all_detailed", "fast_pair_fits", "fit_relaxation", "fit_pulse_rest", "RelaxationFit",
           "RCFit", "relaxation_window", "analysable_rests", "piecewise_current", "log_decimate", "BOUND_TOL"]


def _row_from_fit(fit: RelaxationFit | None, n_rc: int) -> dict[str, Any]:
    row: dict[str, Any] = {}
    se = (fit.stderr or {}) if fit is not None else {}
    for k in range(1, max(n_rc, 2) + 1):
        have = fit is not None and k <= fit.n_rc
        row[f"r{k}_ohm"] = fit.r_ohm[k - 1] if have else np.nan
        row[f"r{k}_stderr_ohm"] = se.get(f"r{k}", np.nan) if have else np.nan
        row[f"tau{k}_s"] = fit.tau_s[k - 1] if have else np.nan
        row[f"tau{k}_stderr_s"] = se.get(f"tau{k}", np.nan) if have else np.nan
        row[f"c{k}_F"] = fit.c_F[k - 1] if have else np.nan
    row["ocv_V"] = fit.ocv_V if fit is not None else np.nan
    row["rmse_mV"] = fit.rmse_mV if fit is not None else np.nan
    row["at_bound"] = ",".join(fit.at_bound) if fit is not None else ""
    row["success"] = bool(fit.success) if fit is not None else False
    row["message"] = fit.message if fit is not None else "not fitted"
    row["r0_ohm"] = fit.r0_ohm if (fit is not None and fit.r0_ohm is not None) else np.nan
    return row



def fit_all(df: pd.DataFrame, steps: pd.DataFrame, soc: np.ndarray, *, n_rc: int = 2,
            method: str = "relaxation", warm_start: bool = True, compare_n: tuple[int, ...] = (1, 2, 3),
            max_points: int = 600, min_rest_samples: int = 10, bic_margin: float = 2.0,
            tau_max_fraction: float = 1.0 / 3.0) -> pd.DataFrame:
    """RC fits of every analysable pulse/rest of a record, one table row per rest.

    The table of :func:`fit_all_detailed` (same parameters), without the fit objects.
    """
    return fit_all_detailed(df, steps, soc, n_rc=n_rc, method=method, warm_start=warm_start, compare_n=compare_n,
                            max_points=max_points, min_rest_samples=min_rest_samples, bic_margin=bic_margin,
                            tau_max_fraction=tau_max_fraction)[0]


def fit_all_detailed(df: pd.DataFrame, steps: pd.DataFrame, soc: np.ndarray, *, n_rc: int = 2,
                     method: str = "relaxation", warm_start: bool = True, compare_n: tuple[int, ...] = (1, 2, 3),
                     max_points: int = 600, min_rest_samples: int = 10, bic_margin: float = 2.0,
                     tau_max_fraction: float = 1.0 / 3.0) -> tuple[pd.DataFrame, dict[int, RelaxationFit]]:
    """RC fits of every analysable pulse/rest of a record, and the fit of each.

    Parameters
    ----------
    df, steps, soc
        Record, its step table and SOC per row.
    n_rc : {1, 2, 3}
        RC pairs of the reported parameters.
    method : {"relaxation", "pulse_rest", "auto"}
        :func:`fit_relaxation` on the rest, or :func:`fit_pulse_rest` on the
        pulse plus rest (window from the end of the preceding rest), or
        ``"auto"``: the relaxation fit, replaced by the pulse + rest fit where
        the relaxation fit of ``n_rc`` pairs is not good and the pulse + rest
        one is (the row's ``method`` says which was used).
    warm_start : bool
        Start each fit from the previous successful one of the same
        direction and similar pulse length (the neighbouring SOC).
    compare_n : tuple of int
        RC counts fitted for the BIC comparison (``bic_n1``..``bic_n3``;
        NaN where not fitted or not identifiable).
    max_points : int
        Decimated samples per fit.

    Returns
    -------
    table : DataFrame
        One row per analysable rest: ``step`` (the rest), ``soc``,
        ``direction``, ``pulse_current_A``, ``pulse_duration_s``, ``rest_s``,
        ``n_rc``, ``r1_ohm``, ``r1_stderr_ohm``, ``tau1_s``, ``tau1_stderr_s``,
        ``c1_F``, ``r2_ohm``, ... (``r3``.. when n_rc = 3), ``ocv_V``,
        ``rmse_mV``, ``at_bound`` (comma list, '' if none), ``success``,
        ``message``, ``r0_ohm`` (pulse_rest only), ``bic_n1``, ``bic_n2``,
        ``bic_n3``, ``n_rc_supported`` (smallest n whose BIC is within
        ``bic_margin`` of the best among the successful fits; 0 when none
        succeeded), ``dt_s``, ``after_reversal`` (the pulse reverses the
        current direction of the previous loaded step: the OCV moves between
        hysteresis branches during it; the pulse + rest fit then models that
        transition), ``method`` (the one used for the row).
    fits : dict of int -> RelaxationFit
        The ``n_rc`` fit of each rest that could be fitted, by the rest's ``step``
        number (its :meth:`~RelaxationFit.report` is the lmfit-style account).

    Raises
    ------
    DataError
        If there is no rest directly after a CC step or pulse, or none is long
        enough for its sampling.
    """
    if method not in ("relaxation", "pulse_rest", "auto"):
        raise DataError(f"method must be 'relaxation', 'pulse_rest' or 'auto', got {method!r}")
    if n_rc not in (1, 2, 3):
        raise DataError(f"n_rc must be 1, 2 or 3, got {n_rc!r}")
    ks = analysable_rests(steps, min_rest_samples=min_rest_samples)
    if not len(ks):
        kinds = steps["kind"].to_numpy().astype(str)
        if not (kinds == "rest").any():
            raise DataError("no rest in the record: RC fits need a rest after each pulse")
        if not np.isin(kinds, _LOAD).any():
            raise DataError("no constant-current pulse or CC step in the record: RC fits need pulses "
                            "followed by rests")
        raise DataError(f"no rest of >= {min_rest_samples} samples directly follows a CC step or pulse: "
                        "RC fits need a rest after each pulse")
    t = df["test_time_second"].to_numpy(dtype=float)
    v = df["voltage_volt"].to_numpy(dtype=float)
    i = np.nan_to_num(df["current_ampere"].to_numpy(dtype=float))
    ns = sorted(set(compare_n) | {n_rc})
    last_fit: dict[tuple, RelaxationFit] = {}
    kinds_all = steps["kind"].to_numpy().astype(str)
    cur_all = steps["current_mean_A"].to_numpy(dtype=float)
    rows = []
    errors = []
    kept: dict[int, RelaxationFit] = {}
    for k in ks:
        w = relaxation_window(df, steps, int(k))
        direction = "charge" if w["current_A"] > 0 else "discharge"
        prev_load = [j for j in range(int(k) - 2, -1, -1) if kinds_all[j] != "rest"]
        reversal = bool(prev_load) and np.sign(cur_all[prev_load[0]]) != np.sign(w["current_A"])
        key_base = (direction, round(np.log2(max(w["pulse_duration_s"], 1e-3))))
        fits: dict[int, RelaxationFit | None] = {}
        errs: dict[int, str] = {}
        def run(meth: str) -> tuple[dict[int, RelaxationFit | None], dict[int, str]]:
            out: dict[int, RelaxationFit | None] = {}
            bad: dict[int, str] = {}
            for n in ns:
                ws = last_fit.get(key_base + (meth, n)) if warm_start else None
                try:
                    if meth == "relaxation":
                        f = fit_relaxation(w["time_s"], w["voltage_V"], current_A=w["current_A"],
                                           pulse_duration_s=w["pulse_duration_s"], n_rc=n, dt_s=w["dt_s"],
                                           warm_start=ws, t_edge_s=w["t_edge_s"], max_points=max_points,
                                           tau_max_fraction=tau_max_fraction,
                                           max_nfev=None if n == n_rc else COMPARE_MAX_NFEV)
                    else:
                        a_l = int(steps["start_row"].iloc[k - 1])
                        prev_rest_start = int(steps["start_row"].iloc[k - 2]) if k >= 2 else a_l
                        a = max(prev_rest_start, a_l - 20)
                        b = int(steps["stop_row"].iloc[k])
                        # the RC branches are relaxed at the window start only after a long rest
                        relaxed = k >= 2 and kinds_all[k - 2] == "rest" and \
                            float(steps["duration_s"].iloc[k - 2]) >= 600.0
                        f = fit_pulse_rest(t[a:b], i[a:b], v[a:b], n_rc=n, warm_start=ws, max_points=max_points,
                                           fit_hysteresis=reversal, fit_initial_state=not relaxed,
                                           tau_max_fraction=tau_max_fraction)
                except DataError as exc:
                    f, bad[n] = None, str(exc)
                out[n] = f
                if f is not None and f.success and warm_start:
                    last_fit[key_base + (meth, n)] = f
            return out, bad

        used = "relaxation" if method == "auto" else method
        fits, errs = run(used)
        if method == "auto" and not (fits.get(n_rc) is not None and fits[n_rc].success):
            # the rest alone does not identify the pairs (short rest, coarse rest logging): the
            # whole pulse + rest sees them during the pulse too
            fits_p, errs_p = run("pulse_rest")
            if fits_p.get(n_rc) is not None and fits_p[n_rc].success:
                fits, errs, used = fits_p, errs_p, "pulse_rest"
        main = fits.get(n_rc)
        row = {"step": int(steps["step"].iloc[k]), "soc": float(soc[int(steps["stop_row"].iloc[k]) - 1]),
               "direction": direction, "pulse_current_A": w["current_A"],
               "pulse_duration_s": w["pulse_duration_s"], "rest_s": w["rest_s"], "n_rc": n_rc}
        row.update(_row_from_fit(main, n_rc))
        if main is not None:
            kept[row["step"]] = main
        if main is None:
            err = errs.get(n_rc, "not fitted")
            row["message"] = err
            errors.append(err)
        bics = {n: (fits[n].bic if fits.get(n) is not None else np.nan) for n in (1, 2, 3)}
        for n in (1, 2, 3):
            row[f"bic_n{n}"] = bics[n]
        good = {n: fits[n].bic for n in ns if fits.get(n) is not None and fits[n].success}
        if good:
            best = min(good.values())
            row["n_rc_supported"] = int(min(n for n, b in good.items() if b <= best + bic_margin))
        else:
            row["n_rc_supported"] = 0
        row["dt_s"] = w["dt_s"]
        row["after_reversal"] = reversal
        row["method"] = used
        rows.append(row)
    out = pd.DataFrame(rows)
    if out["ocv_V"].isna().all():
        raise DataError("no pulse/rest could be fitted: " + (errors[0] if errors else "unknown reason"))
    return out, kept


def fast_pair_fits(df: pd.DataFrame, steps: pd.DataFrame, fits: pd.DataFrame, n_rc: int, *,
                   tau_max_fraction: float = 1.0) -> pd.DataFrame | None:
    """One-RC refits of the rests too short for the n-RC fit (every tau at the rest/3 ceiling).

    A short rest (HPPC's 40 s after a pulse) sampled at 1 s cannot hold two
    time constants.  One RC pair fitted to it, with tau allowed up to
    ``tau_max_fraction`` x the rest (default the whole rest; the n-RC fits
    use 1/3), still gives the fast pair; :func:`cyclerkit.characterisation.table.build_table` uses these for
    pair 1 only where no n-RC fit resolved pair 1, and says so in
    ``rc_source`` (the time constant is then less certain than the rest/3 rule
    would accept; its standard error is in the table).
    """
    if "at_bound" not in fits.columns:
        return None
    rows = []
    pos = {int(st): k for k, st in enumerate(steps["step"].astype(int))}
    longest = float(np.nanmax(fits["rest_s"].to_numpy(float))) if "rest_s" in fits.columns else np.nan
    for _, f in fits.iterrows():
        ab = {x for x in str(f["at_bound"] or "").split(",") if x}
        if not any(f"tau{k}" in ab for k in range(1, n_rc + 1)):
            continue                  # the n-RC fit resolved its time constants
        rest = float(f.get("rest_s", np.nan))
        # only rests too SHORT for n pairs: however the n-RC fit failed there
        # (every tau at the rest/3 ceiling, or one collapsed onto the sampling
        # floor), one pair is what such a rest can hold
        if not np.isfinite(rest) or (np.isfinite(longest) and rest > 0.25 * longest):
            continue                  # a long rest whose fit failed is not a short-rest case
        k = pos.get(int(f["step"]))
        if k is None:
            continue
        try:
            w = relaxation_window(df, steps, k)
            g = fit_relaxation(w["time_s"], w["voltage_V"], current_A=w["current_A"],
                                      pulse_duration_s=w["pulse_duration_s"], n_rc=1, dt_s=w["dt_s"],
                                      t_edge_s=w["t_edge_s"], tau_max_fraction=tau_max_fraction)
        except (DataError, ValueError):
            continue
        se = g.stderr or {}
        rows.append({"step": int(f["step"]), "soc": float(f["soc"]), "direction": f.get("direction", ""),
                     "r1_ohm": g.r_ohm[0], "r1_stderr_ohm": se.get("r1", np.nan), "tau1_s": g.tau_s[0],
                     "tau1_stderr_s": se.get("tau1", np.nan), "rmse_mV": g.rmse_mV,
                     "at_bound": ",".join(g.at_bound), "rest_s": float(f.get("rest_s", np.nan))})
    return pd.DataFrame(rows) if rows else None
