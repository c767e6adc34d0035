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
    monkeypatch.setattr(rps, "DIRECT_MAX_CHANGES", 10 ** 6)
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
