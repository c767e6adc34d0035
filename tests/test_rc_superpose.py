"""The faster evaluation paths of the characterisation give what the direct ones give.

* :class:`cyclerkit.characterisation.rc_superpose.ChangeSuperposition` (the RC step
  responses superposed by one recursion over the current changes) against the direct
  (samples x changes) sum, value and tau derivative;
* a pulse-set fit of a record with many current changes, by either path, recovers the
  pairs it was generated with;
* the per-step median of :mod:`.segment` over contiguous steps against ``np.median``.
"""
from __future__ import annotations

import numpy as np
import pytest

from cyclerkit.characterisation import rc_pulse_set as rps
from cyclerkit.characterisation import rc_superpose
from cyclerkit.characterisation.rc_superpose import DIRECT_MAX_CHANGES, ChangeSuperposition
from cyclerkit.characterisation.segment import _group_median


def _direct(t_eval, t_change, d, tau):
    lag = rps.change_lag(t_eval, t_change)
    return (-np.expm1(-lag / tau)) @ d, rps._rc_basis_dtau(lag, d, tau)


@pytest.mark.parametrize("tau", [0.3, 25.0, 900.0, 1e5])
def test_recursion_equals_the_direct_sum(tau):
    rng = np.random.default_rng(3)
    t_change = np.sort(rng.uniform(0.0, 4000.0, 200))
    t_change[10] = t_change[9]                       # two changes logged at one time stamp
    d = rng.normal(0.0, 2.0, t_change.size)
    # samples before the first change, on change times and after the last one
    t_eval = np.sort(np.concatenate((rng.uniform(-50.0, 5000.0, 700), t_change[::7])))
    cs = ChangeSuperposition(t_eval, t_change, d)
    value, dtau = _direct(t_eval, t_change, d, tau)
    scale = np.max(np.abs(value))
    assert np.max(np.abs(cs.value(tau) - value)) <= 1e-12 * scale
    assert np.max(np.abs(cs.dtau(tau) - dtau)) <= 1e-12 * np.max(np.abs(dtau))
    assert np.all(cs.value(tau)[t_eval <= t_change[0]] == 0.0)


def _staircase_set(r0=0.02, r=(0.01, 0.015), tau=(12.0, 300.0)):
    """A relaxed start, 60 current levels of 20 s (a dynamic profile held in steps), a rest."""
    t = np.arange(0.0, 3600.0, 0.5)
    rng = np.random.default_rng(5)
    levels = rng.choice([-3.0, -1.5, 0.5, 1.5], 60)
    i = np.zeros(t.size)
    on = (t >= 100.0) & (t < 1300.0)
    i[on] = levels[((t[on] - 100.0) // 20.0).astype(int)]
    c = rps.interval_current(t, i, np.zeros(0, int))
    t_ch, d_i = rps._changes(t, c, 1e-6)
    assert t_ch.size > DIRECT_MAX_CHANGES
    v = 3.7 + r0 * i + sum(rk * rps.rc_basis(t, t_ch, d_i, tk) for rk, tk in zip(r, tau))
    v = v + rng.normal(0.0, 1e-4, t.size)
    return t, i, v, np.full(t.size, 3.7)


def test_pulse_set_fit_with_many_changes_by_either_path(monkeypatch):
    t, i, v, ocv = _staircase_set()
    fast = rps.fit_pulse_set(t, i, v, ocv, n_rc=2, n_grid=6)
    monkeypatch.setattr(rc_superpose, "DIRECT_MAX_CHANGES", 10 ** 6)
    direct = rps.fit_pulse_set(t, i, v, ocv, n_rc=2, n_grid=6)
    for f in (fast, direct):
        assert f.tau_s == pytest.approx([12.0, 300.0], rel=0.03)
        assert f.r_ohm == pytest.approx([0.01, 0.015], rel=0.03)
        assert f.r0_ohm == pytest.approx(0.02, rel=0.01)
    assert fast.tau_s == pytest.approx(direct.tau_s, rel=1e-6)
    assert fast.r_ohm == pytest.approx(direct.r_ohm, rel=1e-6)
    assert fast.rmse_mV == pytest.approx(direct.rmse_mV, rel=1e-6)


def test_group_median_over_contiguous_steps():
    rng = np.random.default_rng(7)
    counts = rng.integers(0, 40, 30)
    group = np.repeat(np.arange(counts.size), counts)
    x = np.round(rng.normal(size=group.size), 1)     # ties, as logged currents have
    x[rng.random(group.size) < 0.1] = np.nan
    got = _group_median(x, group, counts.size)
    for g in range(counts.size):
        xs = x[group == g]
        xs = xs[np.isfinite(xs)]
        assert (np.isnan(got[g]) if not xs.size else got[g] == np.median(xs))
    # rows not ordered by step take the lexsort path and give the same
    perm = rng.permutation(group.size)
    assert np.array_equal(_group_median(x[perm], group[perm], counts.size), got, equal_nan=True)


def _pulse_set(r0=0.02, r=(0.01, 0.015), tau=(8.0, 400.0), seed=11):
    """A relaxed start, a discharge pulse, a short rest, a charge pulse, a CC move, a long rest
    (the OCV falling along the move, so the OCV-correction hats have something to do)."""
    t = np.arange(0.0, 5400.0, 0.5)
    i = np.zeros(t.size)
    i[(t >= 60) & (t < 78)] = -3.0
    i[(t >= 118) & (t < 128)] = 2.0
    move = (t >= 200) & (t < 1400)
    i[move] = -1.5
    q = np.cumsum(np.concatenate(([0.0], i[:-1] * np.diff(t))))
    x = np.clip(q / q.min(), 0.0, 1.0)
    ocv = 3.8 - 0.05 * x
    c = rps.interval_current(t, i, np.zeros(0, int))
    t_ch, d_i = rps._changes(t, c, 1e-6)
    v = ocv + 0.003 * x * (1 - x) + r0 * i + sum(rk * rps.rc_basis(t, t_ch, d_i, tk) for rk, tk in zip(r, tau))
    v = v + np.random.default_rng(seed).normal(0.0, 2e-4, t.size)
    segs = [{"duration_s": 18.0, "dt_edge_s": 0.5}, {"duration_s": 40.0, "dt_edge_s": 0.5},
            {"duration_s": 1200.0, "dt_edge_s": 0.5}, {"duration_s": 4000.0, "dt_edge_s": 0.5}]
    return t, i, v, ocv, x, segs


@pytest.mark.parametrize("case", ["free", "prior", "held", "three"])
def test_analytic_pulse_set_jacobian_equals_finite_differences(monkeypatch, case):
    """The variable-projection Jacobian handed to least_squares equals scipy's finite-difference
    one of the same residual (at the start and at the optimum), and both fits agree."""
    from scipy.optimize import _numdiff, least_squares as real_lsq
    checked = []

    def checking_lsq(fun, x0, *, jac, **kw):
        if callable(jac):
            sol = real_lsq(fun, x0, jac=jac, **kw)
            for u in (np.asarray(x0, float), sol.x + 1e-3):
                u = np.clip(u, kw["bounds"][0] + 1e-4, kw["bounds"][1] - 1e-4)
                ja = jac(u)
                jf = _numdiff.approx_derivative(fun, u, method="3-point", rel_step=1e-6)
                assert ja.shape == jf.shape
                assert np.max(np.abs(ja - jf)) <= 1e-4 * np.max(np.abs(jf)) + 1e-12
                checked.append(u)
            return sol
        return real_lsq(fun, x0, jac=jac, **kw)

    t, i, v, ocv, x, segs = _pulse_set()
    kw = {"n_rc": 2, "charge_fraction": x, "segments": segs, "n_grid": 6}
    if case == "prior":
        kw["tau_prior_s"] = np.array([5.0, 600.0])
    elif case == "held":
        # both time constants free, the slow pair's R and R0 held (its tau moves the target y)
        kw.update(tau_fixed_s=[None, None], r_fixed_ohm=[None, 0.015], r0_fixed_ohm=0.02)
    elif case == "three":
        kw["n_rc"] = 3
    monkeypatch.setattr(rps, "least_squares", checking_lsq)
    fa = rps.fit_pulse_set(t, i, v, ocv, **kw)
    monkeypatch.undo()
    fd = rps.fit_pulse_set(t, i, v, ocv, analytic_jac=False, **kw)
    assert checked
    if case != "three":              # a third pair on 2-RC data is degenerate: its optimum is flat
        assert fa.tau_s == pytest.approx(fd.tau_s, rel=1e-4)
        assert fa.r_ohm == pytest.approx(fd.r_ohm, rel=1e-4)
        assert fa.r0_ohm == pytest.approx(fd.r0_ohm, rel=1e-4)
        assert fa.tau_s == pytest.approx([8.0, 400.0], rel=0.05)
    assert fa.rmse_mV <= fd.rmse_mV * (1 + 1e-4)
