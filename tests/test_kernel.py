"""The compiled per-sample solve (cyclerkit.cell._kernel) against a slow,
obviously correct loop written straight from the model equations, on random
inputs: hysteresis, thermal, 1-3 RC pairs, current / voltage / power modes,
current, voltage and power limits, and current-dependent resistances."""
from __future__ import annotations

import math

import numpy as np
import pytest

from cyclerkit.cell.driven import simulate_power, simulate_voltage
from cyclerkit.cell.model import CellModel
from cyclerkit.cell.reference import reference_cell
from cyclerkit.cell.simulate import simulate
from cyclerkit.errors import ConfigError


def reference_loop(cell, t, x, *, mode, soc0, ambient, h0=0.0, thermal=True, i_lo=-math.inf, i_hi=math.inf,
                   v_min=-math.inf, v_max=math.inf):
    """Per-sample loop with :meth:`CellModel.lookup` at the actual state.

    mode "current": x is the cell current; "voltage": the terminal voltage
    target; "power": the cell power (limits as :func:`simulate_power`)."""
    nrc = cell.n_rc
    soc, temp, h = soc0, ambient, h0
    vk = np.zeros(nrc)
    q = 3600.0 * cell.capacity_Ah
    use_h = cell.has_hysteresis
    on = thermal and not cell.isothermal
    out = {k: [] for k in ("i", "v", "soc", "T", "h", "heat", "limited")}
    for k in range(t.size):
        p = cell.lookup(soc, temp)
        mean = float(p["ocv_V"])
        if use_h and h > 0:
            ocv = mean + h * (float(p["ocv_charge_V"]) - mean)
        elif use_h and h < 0:
            ocv = mean + h * (mean - float(p["ocv_discharge_V"]))
        else:
            ocv = mean
        e = ocv - vk.sum()
        limited = False
        if mode == "current":
            i = x[k]
        elif mode == "voltage":
            i = (x[k] - e) / float(p["r0_ohm"])
        else:
            r0 = float(p["r0_ohm"])
            disc = e * e + 4.0 * r0 * x[k]
            # P = i (e + i r0): the root that goes to P / e as r0 -> 0
            i = (-e + math.sqrt(disc)) / (2.0 * r0) if disc >= 0 else -e / (2.0 * r0)
            limited = disc < 0
        if i > i_hi or i < i_lo:
            i = min(max(i, i_lo), i_hi)
            limited = True
        if cell.current_dependence:
            p = cell.lookup(soc, temp, current_A=i)
        r0 = float(p["r0_ohm"])
        v = e + i * r0
        if mode == "power" and ((v < v_min and i < 0) or (v > v_max and i > 0)):
            lim = v_min if i < 0 else v_max
            i = (lim - e) / r0 if (lim < e if i < 0 else lim > e) else 0.0
            v = e + i * r0
            limited = True
        r = np.array([float(p[f"r{j}_ohm"]) for j in range(1, nrc + 1)])
        tau = np.array([float(p[f"tau{j}_s"]) for j in range(1, nrc + 1)])
        heat = i * i * r0 + float(np.sum(vk ** 2 / r))
        for name, val in zip(out, (i, v, soc, temp, h, heat, limited)):
            out[name].append(val)
        if k + 1 == t.size:
            break
        dt = t[k + 1] - t[k]
        a = np.exp(-dt / tau)
        vk = vk * a + r * (1 - a) * (-i)
        dq = (cell.coulombic_efficiency if i > 0 else 1.0) * i * dt
        soc += dq / q
        if use_h and i != 0:
            sgn = math.copysign(1.0, i)
            h = sgn + (h - sgn) * math.exp(-abs(dq) / (q * cell.hysteresis_soc_scale))
        if on:
            at = math.exp(-dt / (cell.thermal_resistance_K_per_W * cell.heat_capacity_J_per_K))
            target = ambient + cell.thermal_resistance_K_per_W * heat
            temp = target + (temp - target) * at
    return {k: np.array(v) for k, v in out.items()}


def _record(rng, n=600):
    t = np.cumsum(np.r_[0.0, rng.uniform(0.05, 4.0, n - 1)])     # irregular logging
    return t


CASES = [("nmc", 1, 25.0), ("lfp", 2, 0.0), ("nmc", 3, -15.0), ("lfp", 3, 50.0), ("nmc", 2, 70.0)]


@pytest.mark.parametrize("chem, n_rc, ambient", CASES)
def test_current_mode_equals_reference_loop(chem, n_rc, ambient):
    rng = np.random.default_rng(n_rc * 7 + int(ambient))
    cell = reference_cell(chem, n_rc=n_rc)
    t = _record(rng)
    cur = np.repeat(rng.uniform(-9.0, 6.0, 30), 20)
    cur[rng.random(t.size) < 0.1] = 0.0
    want = reference_loop(cell, t, cur, mode="current", soc0=0.55, ambient=ambient, h0=0.3)
    got = simulate(cell, t, cur, soc0=0.55, ambient_C=ambient, hysteresis0=0.3)
    assert got.temperature_C.max() > ambient + 0.5                 # the thermal coupling is exercised
    assert np.ptp(got.hysteresis_state) > 1.0                      # both branches visited
    np.testing.assert_allclose(got.voltage_V, want["v"], rtol=1e-12, atol=0)
    np.testing.assert_allclose(got.temperature_C, want["T"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.soc, want["soc"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.hysteresis_state, want["h"], rtol=0, atol=1e-11)
    np.testing.assert_allclose(got.heat_W, want["heat"], rtol=1e-10, atol=1e-15)


@pytest.mark.parametrize("chem, n_rc, ambient", CASES[:3])
def test_power_mode_with_limits_equals_reference_loop(chem, n_rc, ambient):
    rng = np.random.default_rng(100 + n_rc)
    cell = reference_cell(chem, n_rc=n_rc)
    t = _record(rng)
    # cell power up to well beyond the maximum deliverable, both signs
    p = np.repeat(rng.uniform(-160.0, 60.0, 40), 15)
    kw = dict(i_lo=-25.0, i_hi=25.0, v_min=cell.v_min_V + 0.3, v_max=cell.v_max_V - 0.1)
    want = reference_loop(cell, t, p, mode="power", soc0=0.3, ambient=ambient, h0=-1.0, **kw)
    got = simulate_power(cell, t, p, soc0=0.3, ambient_C=ambient, hysteresis0=-1.0, current_limit_A=25.0,
                         v_min_V=kw["v_min"], v_max_V=kw["v_max"])
    assert got.current_limited.any() and got.voltage_limited.any()  # the limits are exercised
    assert (~got.limited).sum() > 100
    np.testing.assert_allclose(got.cell_current_A, want["i"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(got.cell_voltage_V, want["v"], rtol=1e-12, atol=0)
    np.testing.assert_allclose(got.temperature_C, want["T"], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(got.limited, want["limited"])
    free = ~got.limited
    np.testing.assert_allclose(got.delivered_power_W[free], p[free], rtol=1e-12)


def test_voltage_mode_equals_reference_loop():
    rng = np.random.default_rng(5)
    cell = reference_cell("nmc", n_rc=2)
    t = _record(rng, 400)
    target = np.repeat(rng.uniform(3.6, 4.15, 20), 20)
    want = reference_loop(cell, t, target, mode="voltage", soc0=0.6, ambient=10.0, i_lo=-4.0, i_hi=3.0)
    got = simulate_voltage(cell, t, target, soc0=0.6, ambient_C=10.0, current_limit_A=3.0, min_current_A=-4.0)
    assert got.current_limited.any() and (~got.current_limited).any()
    np.testing.assert_allclose(got.current_A, want["i"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(got.voltage_V, want["v"], rtol=1e-12, atol=0)


def _cd_cell(**kw) -> CellModel:
    base = reference_cell("nmc", n_rc=2)
    factor3 = np.stack([np.stack([np.linspace(1.0, 0.6 + 0.1 * a + 0.05 * b, 4) for b in range(base.soc.size)])
                        for a in range(base.temperatures_C.size)])
    from dataclasses import replace
    return replace(base, current_dependence={"r0": ([0.0, 0.5, 1.5, 3.0], [1.0, 0.9, 0.75, 0.7]),
                                             "r1": ([0.1, 1.0, 2.0, 4.0], factor3),
                                             "tau2": ([0.0, 2.0, 4.0], [1.0, 1.6, 2.0])}, **kw)


def test_current_dependent_resistance_equals_reference_loop():
    rng = np.random.default_rng(11)
    cell = _cd_cell()
    t = _record(rng)
    cur = np.repeat(rng.uniform(-12.0, 9.0, 30), 20)               # 0 to 4 C
    want = reference_loop(cell, t, cur, mode="current", soc0=0.6, ambient=20.0)
    got = simulate(cell, t, cur, soc0=0.6, ambient_C=20.0)
    np.testing.assert_allclose(got.voltage_V, want["v"], rtol=1e-12, atol=0)
    np.testing.assert_allclose(got.heat_W, want["heat"], rtol=1e-10, atol=1e-15)
    plain = simulate(reference_cell("nmc", n_rc=2), t, cur, soc0=0.6, ambient_C=20.0)
    assert np.max(np.abs(plain.voltage_V - got.voltage_V)) > 0.02  # the factor matters
    # power mode with the current-dependent R0: P = I V holds, and the current replays the voltage
    p = got.current_A * got.voltage_V
    pw = simulate_power(cell, t, p, soc0=0.6, ambient_C=20.0, v_min_V=0.0, v_max_V=10.0)
    assert not pw.limited.any()
    np.testing.assert_allclose(pw.cell_current_A, cur, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(pw.delivered_power_W, p, rtol=1e-12)
    vt = simulate_voltage(cell, t, got.voltage_V, soc0=0.6, ambient_C=20.0)
    np.testing.assert_allclose(vt.current_A, cur, rtol=1e-9, atol=1e-9)


def test_two_level_pulse_with_current_dependence_by_hand():
    # flat cell: OCV 3.7 V, R0 20 mOhm, one RC 10 mOhm / 20 s, 3 Ah; R0 falls to 0.8 x at 2 C (linear
    # from 1.0 at 0 C), R1 to 0.5 x at 1 C and beyond (clamped)
    cell = CellModel.constant(3.0, r0_ohm=0.02, r_ohm=(0.01,), tau_s=(20.0,), ocv_V=3.7,
                              heat_capacity_J_per_K=None)
    from dataclasses import replace
    cell = replace(cell, current_dependence={"r0": ([0.0, 2.0], [1.0, 0.8]), "r1": ([0.0, 1.0], [1.0, 0.5])})
    t = np.arange(0.0, 61.0)
    cur = np.where(t < 30, -1.5, -4.5)                               # 0.5 C for 30 s, then 1.5 C
    r = simulate(cell, t, cur, soc0=0.5, thermal=False)
    r0_a, r0_b = 0.02 * (1 - 0.2 * 0.25), 0.02 * (1 - 0.2 * 0.75)    # 19 and 17 mOhm
    r1_a, r1_b = 0.01 * (1 - 0.5 * 0.5), 0.01 * 0.5                  # 7.5 and 5 mOhm
    v1_30 = 1.5 * r1_a * (1 - math.exp(-30 / 20))
    want = np.where(t < 30, 3.7 - 1.5 * r0_a - 1.5 * r1_a * (1 - np.exp(-t / 20)),
                    3.7 - 4.5 * r0_b - (v1_30 * np.exp(-(t - 30) / 20) + 4.5 * r1_b * (1 - np.exp(-(t - 30) / 20))))
    np.testing.assert_allclose(r.voltage_V, want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.r0_ohm, np.where(t < 30, r0_a, r0_b), rtol=1e-14)
    assert float(cell.lookup(0.5, 25.0, current_A=-4.5)["r1_ohm"]) == pytest.approx(r1_b, rel=1e-14)
    # the voltage mode solves through the same factor: impose the voltage back
    v = simulate_voltage(cell, t, r.voltage_V, soc0=0.5, thermal=False)
    np.testing.assert_allclose(v.current_A, cur, rtol=1e-10)


def test_current_dependent_time_constant_by_hand():
    # one RC 10 mOhm; tau 20 s at 0 C rising linearly to 40 s at 2 C (clamped beyond): a 1 C
    # pulse relaxes with tau 30 s, a 3 C pulse with 40 s
    cell = CellModel.constant(3.0, r0_ohm=0.02, r_ohm=(0.01,), tau_s=(20.0,), ocv_V=3.7,
                              heat_capacity_J_per_K=None)
    from dataclasses import replace
    cell = replace(cell, current_dependence={"tau1": ([0.0, 2.0], [1.0, 2.0])})
    t = np.arange(0.0, 61.0)
    for c_rate, tau in ((1.0, 30.0), (3.0, 40.0)):
        r = simulate(cell, t, -3.0 * c_rate, soc0=0.5, thermal=False)
        want = 3.7 - 3.0 * c_rate * (0.02 + 0.01 * (1 - np.exp(-t / tau)))
        np.testing.assert_allclose(r.voltage_V, want, rtol=0, atol=1e-12)
        got = cell.lookup(0.5, 25.0, current_A=-3.0 * c_rate)
        assert float(got["tau1_s"]) == pytest.approx(tau, rel=1e-14)
        assert float(got["c1_F"]) == pytest.approx(tau / 0.01, rel=1e-14)
    assert float(cell.lookup(0.5, 25.0)["tau1_s"]) == 20.0           # no current: the table
    with pytest.raises(ConfigError, match="tau1"):
        replace(cell, current_dependence={"tau2": ([0.0, 2.0], [1.0, 2.0])})


@pytest.mark.parametrize("thermal", [True, False])
def test_scalar_ambient_equals_the_same_ambient_per_sample(thermal):
    # a scalar ambient reaches the kernel as one value, an array as n values: same run, bit for bit,
    # in every mode and through the chunked path
    rng = np.random.default_rng(3)
    cell = reference_cell("nmc", n_rc=2)
    t = _record(rng, 300)
    cur = np.repeat(rng.uniform(-9.0, 6.0, 15), 20)
    flat = np.full(t.size, 31.0)
    a = simulate(cell, t, cur, soc0=0.5, ambient_C=31.0, thermal=thermal)
    b = simulate(cell, t, cur, soc0=0.5, ambient_C=flat, thermal=thermal)
    for name in ("voltage_V", "temperature_C", "heat_W", "v_rc_V"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert (a.temperature_C.max() > 31.5) == thermal                 # heats up, or follows the ambient
    c = simulate(cell, t, cur, soc0=0.5, ambient_C=31.0, thermal=thermal, chunk_size=70)
    np.testing.assert_allclose(c.voltage_V, a.voltage_V, rtol=1e-12)
    np.testing.assert_allclose(c.temperature_C, a.temperature_C, rtol=0, atol=1e-9)
    p = a.current_A * a.voltage_V
    pa = simulate_power(cell, t, p, soc0=0.5, ambient_C=31.0, thermal=thermal, v_min_V=0.0, v_max_V=10.0)
    pb = simulate_power(cell, t, p, soc0=0.5, ambient_C=flat, thermal=thermal, v_min_V=0.0, v_max_V=10.0)
    np.testing.assert_array_equal(pa.cell_current_A, pb.cell_current_A)
    np.testing.assert_allclose(pa.cell_current_A, cur, rtol=1e-9, atol=1e-9)
    va = simulate_voltage(cell, t, a.voltage_V, soc0=0.5, ambient_C=31.0, thermal=thermal)
    np.testing.assert_allclose(va.current_A, cur, rtol=1e-9, atol=1e-9)
    if not thermal:                                                  # the cell follows a varying ambient
        ramp = np.linspace(10.0, 40.0, t.size)
        np.testing.assert_array_equal(simulate(cell, t, cur, soc0=0.5, ambient_C=ramp, thermal=False).temperature_C,
                                      ramp)


def _specialised_signatures():
    from cyclerkit.cell import _kernel
    return {sig for sig in _kernel._loop.signatures if str(sig[0]).startswith("Tuple(")}


def test_long_records_run_a_loop_specialised_for_their_configuration(monkeypatch):
    # records of SPECIALISE_FROM samples or more run a loop compiled with the configuration as
    # constants: the same results as the generic loop (which the tests above hold to the reference)
    from cyclerkit.cell import _kernel
    rng = np.random.default_rng(8)
    cell = reference_cell("nmc", n_rc=2)
    t = _record(rng, 800)
    cur = np.repeat(rng.uniform(-9.0, 6.0, 40), 20)
    assert t.size < _kernel.SPECIALISE_FROM
    generic = simulate(cell, t, cur, soc0=0.5, ambient_C=5.0, hysteresis0=-0.4)
    import numba
    # mode, RC pairs, several temperatures, Ea, current dependence, hysteresis, thermal, follow ambient
    config = numba.typeof(_kernel.spec(_kernel.CURRENT, 2, True, True, False, True, True, False, constant=True))
    monkeypatch.setattr(_kernel, "SPECIALISE_FROM", 0)
    special = simulate(cell, t, cur, soc0=0.5, ambient_C=5.0, hysteresis0=-0.4)
    assert config in {sig[0] for sig in _specialised_signatures()}      # the specialised loop ran
    for name in ("voltage_V", "soc", "temperature_C", "hysteresis_state", "v_rc_V"):
        np.testing.assert_allclose(getattr(special, name), getattr(generic, name), rtol=1e-14, atol=1e-15)
    assert special.temperature_C.max() > 5.5 and np.ptp(special.hysteresis_state) > 1.0


@pytest.fixture
def specialised(monkeypatch):
    from cyclerkit.cell import _kernel
    monkeypatch.setattr(_kernel, "SPECIALISE_FROM", 0)


@pytest.mark.slow
@pytest.mark.parametrize("chem, n_rc, ambient", CASES)
def test_specialised_loops_equal_reference_loop(specialised, chem, n_rc, ambient):
    # every mode through loops compiled per configuration (one compilation each: slow)
    test_current_mode_equals_reference_loop(chem, n_rc, ambient)
    if (chem, n_rc, ambient) in CASES[:3]:
        test_power_mode_with_limits_equals_reference_loop(chem, n_rc, ambient)


@pytest.mark.slow
def test_specialised_loops_other_modes_equal_reference_loop(specialised):
    test_voltage_mode_equals_reference_loop()
    test_current_dependent_resistance_equals_reference_loop()
    test_two_level_pulse_with_current_dependence_by_hand()
    test_current_dependent_time_constant_by_hand()
    for thermal in (True, False):
        test_scalar_ambient_equals_the_same_ambient_per_sample(thermal)
