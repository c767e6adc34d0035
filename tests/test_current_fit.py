"""Current factors fitted by simulating the table model on each pulse set (:mod:`.current_fit`).

Known truth: a cell whose R0 and R1 fall with the current (``current_dependence``), tested like
the Panasonic 18650PF HPPC (one 10 s pulse per set at 1, 2 and 4 C, each followed by a 20 min
rest; 0.5 C SOC moves between the levels).
"""
from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from cyclerkit.cell import synthetic as syn
from cyclerkit.characterisation import characterise
from cyclerkit.characterisation.current import CurrentDependence
from cyclerkit.characterisation.current_fit import SetFactorFit, apply_set_factors

RATES = (1.0, 2.0, 4.0)
TRUE_R0 = (np.array([0.5, 4.0]), np.array([1.0, 0.8]))
TRUE_R1 = (np.array([0.5, 4.0]), np.array([1.0, 0.5]))
TRUE_TAU1 = (np.array([0.5, 4.0]), np.array([1.0, 0.6]))


def _multi_rate_hppc(cell, temperature_C=25.0, soc_step=0.2, rest_s=1200.0):
    q = cell.capacity_Ah
    vmin = float(cell.v_min_V)
    run = syn.CyclerRun(cell, temperature_C, soc0=0.5, logging=syn.LoggingConfig(seed=3))
    run.cccv_charge(0.5 * q, step_id=1, cutoff_A=0.02 * q)
    run.rest(3600.0, step_id=2)
    for _ in range(round(1.0 / soc_step) + 1):
        run.cc(-0.5 * q, step_id=3, capacity_Ah=soc_step * q / 2, v_limit_V=vmin)
        run.rest(3600.0, step_id=4)
        for j, c in enumerate(RATES):
            run.cc(-c * q, step_id=5 + 2 * j, duration_s=10.0, v_limit_V=vmin)
            run.rest(rest_s, step_id=6 + 2 * j)
        if run.cc(-0.5 * q, step_id=12, capacity_Ah=soc_step * q / 2, v_limit_V=vmin) == "voltage":
            break
        run.rest(3600.0, step_id=13)
    return run.frame()


@pytest.fixture(scope="module")
def fitted():
    cell = syn.reference_cell("nmc")
    truth = dataclasses.replace(cell, current_dependence={"r0": TRUE_R0, "r1": TRUE_R1, "tau1": TRUE_TAU1})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = characterise([_multi_rate_hppc(truth)], temperatures_C=25.0, thermal=False,
                         capacity_Ah=cell.capacity_Ah)
    return truth, r


def test_fitted_factors_follow_the_pulse_sets(fitted):
    _, r = fitted
    cd = r.tests[0].current
    assert cd is not None and cd.fitted, r.flags
    assert any("current factors fitted on" in f for f in r.flags)
    # the factors the model carries at each pulse's C-rate and SOC: the truth's R0 factor (the
    # voltage step of the edge fixes it), and a model that follows every pulse set
    m = r.model
    for c in RATES[1:]:
        for s in (0.4, 0.6):
            f_model = float(m.lookup(s, 25.0, current_A=-c * m.capacity_Ah)["r0_ohm"] / m.lookup(s, 25.0)["r0_ohm"])
            f_true = float(np.interp(c, *TRUE_R0) / np.interp(cd.c_rate[0], *TRUE_R0))
            assert f_model == pytest.approx(f_true, abs=0.06), (c, s)
    # a time-constant factor, which the ratios of set fits (refitted at the reference time
    # constants) cannot give: 0.83 at 2C (fitted 0.80-0.83), 0.6 at 4C (fitted 0.45-0.49, traded
    # against R1: 0.42-0.45 for 0.5)
    for s in (0.3, 0.5, 0.7):
        look, ref = m.lookup(s, 25.0, current_A=-2.0 * m.capacity_Ah), m.lookup(s, 25.0)
        assert float(look["tau1_s"] / ref["tau1_s"]) == pytest.approx(np.interp(2.0, *TRUE_TAU1), abs=0.06)
        look, ref = m.lookup(s, 25.0, current_A=-4.0 * m.capacity_Ah), m.lookup(s, 25.0)
        assert float(look["r1_ohm"] / ref["r1_ohm"]) == pytest.approx(0.5, abs=0.15)
    # measured 0.65 mV (0.84 with the ratio factors; noise 0.3 mV)
    assert r.validation["rmse_pulses_mV"].iloc[0] < 0.75


def _cd(c_rate=(1.0, 2.0, 4.0)):
    c = np.asarray(c_rate)
    ones = np.ones(c.size)
    return CurrentDependence(c, {"r0": np.array([1.0, 0.9, np.nan])}, {"r0": ones}, {"r0": 0 * ones},
                             {"r0": [(np.zeros(0), np.zeros(0))] * c.size})


def _fit(soc, cls, f):
    return SetFactorFit(soc, [1.0, 2.0, 4.0][cls], cls, 0, {"r0": f, "r1": 1.0 / f}, 10.0, 2.0, 100)


def test_apply_set_factors_puts_each_set_along_soc():
    cd = _cd()
    fits = [_fit(s, c, 0.9 - 0.1 * c + 0.01 * k) for k, s in enumerate((0.2, 0.5, 0.8)) for c in (1, 2)]
    assert apply_set_factors(cd, fits)
    assert cd.fitted
    sv, rv = cd.by_soc["r0"][2]
    np.testing.assert_allclose(sv, [0.2, 0.5, 0.8])
    np.testing.assert_allclose(rv, [0.7, 0.71, 0.72])
    assert cd.factor["r0"][1] == pytest.approx(0.81) and cd.factor["r1"][2] == pytest.approx(1 / 0.71)


def test_apply_set_factors_keeps_the_ratios_where_a_class_has_too_few_sets():
    cd = _cd()
    before = cd.factor["r0"].copy()
    assert not apply_set_factors(cd, [_fit(0.5, 1, 0.8), _fit(0.6, 1, 0.8)])
    assert not cd.fitted
    np.testing.assert_array_equal(cd.factor["r0"], before)
    assert not apply_set_factors(cd, [])


def test_factors_on_the_grid_pass_through_each_set():
    """The model interpolates the factor linearly between grid points: the grid values must give
    each set's factor back at its SOC, also where a grid point lies between two levels."""
    from cyclerkit.characterisation.current import _through_points
    grid = np.array([0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3])
    sv = np.array([0.04, 0.09, 0.14, 0.19, 0.29])
    rv = np.array([1.0, 2.0, 1.5, 3.0, 2.0])
    f = _through_points(grid, sv, rv)
    np.testing.assert_allclose(np.interp(sv, grid, f), rv, atol=1e-4)
    assert np.all(f > 0) and f.max() <= 1.5 * rv.max()
    # a running median (the ratio factors' smoothing) would not
    assert not np.allclose(np.interp(sv, grid, np.interp(grid, sv, rv)), rv, atol=0.05)
