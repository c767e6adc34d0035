"""Closed-form checks of the equivalent-circuit model (cyclerkit.cell: model, simulate, driven, response)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cyclerkit.cell.driven import simulate_power, simulate_voltage
from cyclerkit.cell.model import CellModel
from cyclerkit.cell.response import impedance, step_response
from cyclerkit.cell.simulate import simulate
from cyclerkit.cell.temperature import R_GAS_J_PER_MOL_K as R_GAS
from cyclerkit.errors import ConfigError, DataError

R0, R1, R2, TAU1, TAU2 = 0.020, 0.010, 0.015, 20.0, 400.0


def flat_cell(**kw) -> CellModel:
    base = dict(capacity_Ah=3.0, r0_ohm=R0, r_ohm=(R1, R2), tau_s=(TAU1, TAU2), ocv_V=3.7)
    base.update(kw)
    return CellModel.constant(**base)


def arrhenius(r_ref, ea, t_c, t_ref_c=25.0):
    return r_ref * np.exp(ea / R_GAS * (1.0 / (np.asarray(t_c) + 273.15) - 1.0 / (t_ref_c + 273.15)))


# ---------------------------------------------------------------- simulate
def test_constant_current_step_matches_analytic_2rc():
    # 40,000 steps: long enough for rounding to accumulate in the state recursion
    cell = flat_cell(capacity_Ah=1e4)
    t = np.arange(0.0, 20000.0, 0.5)
    i = -2.0                                      # 2 A discharge from rest at t = 0
    res = simulate(cell, t, np.full(t.size, i), soc0=0.5, thermal=False)
    want = 3.7 + i * (R0 + R1 * (1 - np.exp(-t / TAU1)) + R2 * (1 - np.exp(-t / TAU2)))
    assert np.max(np.abs(res.voltage_V - want)) < 1e-12
    assert np.max(np.abs(step_response(cell, t, 0.5, 25.0, i) - want)) < 1e-12
    # relaxation after the current is removed: V1, V2 decay from their values
    t2 = np.arange(0.0, 3000.0, 1.0)
    cur = np.where(t2 < 100.0, -3.0, 0.0)
    r = simulate(cell, t2, cur, soc0=0.5, thermal=False)
    v1 = 3.0 * R1 * (1 - math.exp(-100 / TAU1))
    v2 = 3.0 * R2 * (1 - math.exp(-100 / TAU2))
    rest = t2 >= 100.0
    relax = 3.7 - v1 * np.exp(-(t2[rest] - 100) / TAU1) - v2 * np.exp(-(t2[rest] - 100) / TAU2)
    assert np.max(np.abs(r.voltage_V[rest] - relax)) < 1e-12


def test_soc_is_charge_over_capacity_with_efficiency_on_charge():
    eta = 0.98
    cell = flat_cell(coulombic_efficiency=eta)
    t = np.arange(0.0, 2701.0, 1.0)
    cur = np.where(t < 1800.0, 1.0, -2.0)
    res = simulate(cell, t, cur, soc0=0.2, thermal=False)
    want = 0.2 + (eta * 1.0 * 1800.0 - 2.0 * 900.0) / (3.0 * 3600.0)
    assert res.soc[-1] == pytest.approx(want, abs=1e-12)
    assert res.soc[1800] == pytest.approx(0.2 + eta * 1800.0 / 10800.0, abs=1e-12)


def test_nonuniform_time_steps_equal_uniform_at_same_instants():
    cell = flat_cell(capacity_Ah=50.0)
    t = np.round(np.arange(0.0, 4000.0, 0.1), 6)
    levels = np.repeat(np.random.default_rng(3).uniform(-5, 5, 40), 1000)
    fine = simulate(cell, t, levels, soc0=0.5, thermal=False)
    rng = np.random.default_rng(4)
    keep = rng.random(t.size) < 0.07
    keep[::1000] = True                          # every current edge is a sample
    keep[-1] = True
    coarse = simulate(cell, t[keep], levels[keep], soc0=0.5, thermal=False)
    assert np.max(np.abs(coarse.voltage_V - fine.voltage_V[keep])) < 1e-12
    assert np.max(np.abs(coarse.soc - fine.soc[keep])) < 1e-12


def test_nonuniform_time_steps_close_for_soc_dependent_tables():
    from cyclerkit.cell.synthetic import reference_cell
    cell = reference_cell("nmc", thermal=False)
    t = np.round(np.arange(0.0, 3000.0, 0.1), 6)
    cur = np.repeat([-3.0, 0.0, 1.5, -1.5, 0.0, 3.0], 5000)
    fine = simulate(cell, t, cur, soc0=0.6)
    keep = np.zeros(t.size, bool)
    keep[::20] = True                             # 2 s logging
    keep[::5000] = True
    keep[-1] = True
    coarse = simulate(cell, t[keep], cur[keep], soc0=0.6)
    # parameters are held per interval, so only a tiny difference is allowed
    assert np.max(np.abs(coarse.voltage_V - fine.voltage_V[keep])) < 2e-4


def test_thermal_steady_state_is_rt_times_i2_rtotal():
    cell = flat_cell(capacity_Ah=1e5, heat_capacity_J_per_K=45.0, thermal_resistance_K_per_W=10.0)
    tau_th = 450.0
    t = np.arange(0.0, 25 * tau_th, 1.0)
    i = 3.0
    res = simulate(cell, t, np.full(t.size, -i), soc0=0.5, ambient_C=20.0)
    rise = 10.0 * i * i * (R0 + R1 + R2)
    assert res.temperature_C[-1] - 20.0 == pytest.approx(rise, rel=1e-6)
    assert res.heat_W[-1] == pytest.approx(i * i * (R0 + R1 + R2), rel=1e-6)
    # isothermal run stays at the start temperature
    iso = simulate(cell, t, np.full(t.size, -i), soc0=0.5, ambient_C=20.0, thermal=False)
    assert np.all(iso.temperature_C == 20.0)
    # without a thermal model the cell follows a varying ambient, unless a start temperature is given
    ramp = np.linspace(10.0, 30.0, t.size)
    assert np.array_equal(simulate(cell, t, 0.0, soc0=0.5, ambient_C=ramp, thermal=False).temperature_C, ramp)
    assert np.all(simulate(cell, t, 0.0, soc0=0.5, ambient_C=ramp, thermal=False,
                           temperature0_C=15.0).temperature_C == 15.0)
    pw = simulate_power(cell, t[:50], -5.0, soc0=0.5, ambient_C=ramp[:50], thermal=False)
    assert np.array_equal(pw.temperature_C, ramp[:50])


def sequential_reference(cell, t, cur, soc0, ambient, h0=0.0):
    """Per-sample loop straight from the model equations (slow, obvious)."""
    n_rc = cell.n_rc
    soc, temp, h = soc0, ambient, h0
    v = np.zeros(n_rc)
    q = 3600.0 * cell.capacity_Ah
    thermal = not cell.isothermal
    volts, temps = [], []
    for k in range(t.size):
        p = cell.lookup(soc, temp)
        mean = float(p["ocv_V"])
        ocv = mean + (h * (float(p["ocv_charge_V"]) - mean) if h > 0
                      else h * (mean - float(p["ocv_discharge_V"])))
        r0 = float(p["r0_ohm"])
        volts.append(ocv + cur[k] * r0 - v.sum())
        temps.append(temp)
        if k + 1 == t.size:
            break
        dt = t[k + 1] - t[k]
        r = np.array([float(p[f"r{j}_ohm"]) for j in range(1, n_rc + 1)])
        tau = np.array([float(p[f"tau{j}_s"]) for j in range(1, n_rc + 1)])
        heat = cur[k] ** 2 * r0 + np.sum(v ** 2 / r)
        a = np.exp(-dt / tau)
        v = v * a + r * (1 - a) * (-cur[k])
        eff = cell.coulombic_efficiency if cur[k] > 0 else 1.0
        soc += eff * cur[k] * dt / q
        if cur[k] != 0:
            dh = math.exp(-abs(eff * cur[k] * dt) / (q * cell.hysteresis_soc_scale))
            h = math.copysign(1.0, cur[k]) + (h - math.copysign(1.0, cur[k])) * dh
        if thermal:
            ct, rt = cell.heat_capacity_J_per_K, cell.thermal_resistance_K_per_W
            at = math.exp(-dt / (rt * ct))
            temp = at * temp + (1 - at) * (ambient + rt * heat)
    return np.array(volts), np.array(temps)


@pytest.mark.parametrize("chem, n_rc, ambient", [("nmc", 2, 0.0), ("lfp", 1, 25.0), ("nmc", 3, -30.0),
                                                 ("lfp", 2, 70.0)])
def test_simulate_matches_sequential_reference(chem, n_rc, ambient):
    from cyclerkit.cell.synthetic import reference_cell
    cell = reference_cell(chem, n_rc=n_rc)
    rng = np.random.default_rng(n_rc)
    t = np.cumsum(np.r_[0.0, rng.uniform(0.2, 3.0, 2999)])          # irregular logging
    cur = np.repeat(rng.choice([-6.0, -3.0, 0.0, 1.5, 3.0], 30), 100)
    want_v, want_t = sequential_reference(cell, t, cur, 0.6, ambient, h0=-1.0)
    res = simulate(cell, t, cur, soc0=0.6, ambient_C=ambient, hysteresis0=-1.0, thermal_tol_K=1e-8,
                   max_thermal_iterations=40)
    assert np.max(np.abs(res.temperature_C - want_t)) < 1e-6
    default = simulate(cell, t, cur, soc0=0.6, ambient_C=ambient, hysteresis0=-1.0)
    assert default.thermal_iterations < 12
    assert np.max(np.abs(default.temperature_C - want_t)) < 2e-3
    assert np.max(np.abs(res.voltage_V - want_v)) < 1e-7
    assert res.temperature_C.max() > ambient + 0.5                     # it did heat up
    # power mode on the same trajectory: P = I V reproduces the current
    p = res.current_A * res.voltage_V
    pw = simulate_power(cell, t, p, soc0=0.6, ambient_C=ambient, hysteresis0=-1.0, v_min_V=0.0,
                        v_max_V=10.0, soc_tol=1e-12, temperature_tol_K=1e-9, max_iterations=10)
    assert not pw.limited.any()
    assert np.max(np.abs(pw.cell_current_A - cur)) < 1e-6


def test_hysteresis_branches_after_charge_and_discharge():
    cell = flat_cell(hysteresis_V=0.02)
    t = np.arange(0.0, 4000.0, 1.0)
    cur = np.where(t < 1000, -3.0, np.where(t < 2000, 0.0, np.where(t < 3000, 3.0, 0.0)))
    r = simulate(cell, t, cur, soc0=0.5, thermal=False)
    assert r.ocv_V[1999] == pytest.approx(3.69, abs=1e-6)     # discharge branch at rest
    assert r.ocv_V[3999] == pytest.approx(3.71, abs=1e-6)     # charge branch at rest
    inst = flat_cell(hysteresis_V=0.02, hysteresis_soc_scale=0.0)
    r2 = simulate(inst, t, cur, soc0=0.5, thermal=False)
    assert r2.ocv_V[1] == pytest.approx(3.69) and r2.ocv_V[2001] == pytest.approx(3.71)
    assert r2.ocv_V[0] == pytest.approx(3.70)                 # h0 = 0: mean
    off = simulate(cell, t, cur, soc0=0.5, thermal=False, hysteresis=False)
    assert np.all(off.ocv_V == 3.7)


def test_chained_simulations_equal_one_run():
    from cyclerkit.cell.synthetic import reference_cell
    cell = reference_cell("lfp")
    t = np.arange(0.0, 3000.0, 1.0)
    cur = np.where(t < 1500, -2.0, 1.0)
    whole = simulate(cell, t, cur, soc0=0.5, thermal_tol_K=1e-9)
    a = simulate(cell, t[:1201], cur[:1201], soc0=0.5, thermal_tol_K=1e-9)
    b = simulate(cell, t[1200:], cur[1200:], thermal_tol_K=1e-9, **a.final_state())
    assert np.max(np.abs(b.voltage_V - whole.voltage_V[1200:])) < 1e-7


@pytest.mark.parametrize("thermal", [True, False])
def test_chunked_simulation_equals_single_pass(thermal):
    from cyclerkit.cell.synthetic import reference_cell
    cell = reference_cell("nmc")
    t = np.arange(0.0, 5000.0, 1.0)
    cur = np.where((t // 300) % 2 == 0, -3.0, 1.5)
    ramp = np.linspace(15.0, 35.0, t.size)
    one = simulate(cell, t, cur, soc0=0.8, ambient_C=ramp, thermal=thermal, thermal_tol_K=1e-9)
    many = simulate(cell, t, cur, soc0=0.8, ambient_C=ramp, thermal=thermal, thermal_tol_K=1e-9,
                    chunk_size=777)
    assert many.voltage_V.shape == one.voltage_V.shape
    assert np.max(np.abs(many.voltage_V - one.voltage_V)) < 1e-8
    assert np.max(np.abs(many.temperature_C - one.temperature_C)) < 1e-7
    np.testing.assert_allclose(many.v_rc_V, one.v_rc_V, atol=1e-10)


def test_bad_time_raises_data_error():
    with pytest.raises(DataError, match="non-decreasing"):
        simulate(flat_cell(), [0.0, 2.0, 1.0], [0.0, 0.0, 0.0], soc0=0.5)
    with pytest.raises(DataError, match="length"):
        simulate(flat_cell(), [0.0, 1.0], [0.0, 0.0, 0.0], soc0=0.5)


# ---------------------------------------------------------------- lookup
def test_arrhenius_lookup_reproduces_exponential():
    ea = 25000.0
    cell = flat_cell(ea_J_per_mol={"r0": ea, "r1": 30000.0})
    temps = np.array([-20.0, 0.0, 10.0, 25.0, 40.0, 60.0])
    p = cell.lookup(0.5, temps)
    np.testing.assert_allclose(p["r0_ohm"], arrhenius(R0, ea, temps), rtol=1e-12)
    np.testing.assert_allclose(p["r1_ohm"], arrhenius(R1, 30000.0, temps), rtol=1e-12)
    np.testing.assert_allclose(p["r2_ohm"], R2, rtol=1e-12)   # no Ea: clamped (constant)


def test_temperature_tables_interpolate_in_inverse_temperature():
    soc = np.linspace(0, 1, 5)
    temps = np.array([0.0, 25.0, 45.0])
    ea = 28000.0
    r0 = np.vstack([arrhenius(0.02, ea, t) * (1 + 0.5 * (1 - soc)) for t in temps])
    ocv = np.vstack([3.3 + 0.5 * soc + 1e-3 * (t - 25) for t in temps])
    tau = np.vstack([np.full(5, 20.0 + 0.5 * (25 - t)) for t in temps])
    cell = CellModel(capacity_Ah=2.0, soc=soc, temperatures_C=temps, ocv_V=ocv, r0_ohm=r0,
                     r_ohm=[r0 / 2], tau_s=[tau], ea_J_per_mol={"r0": ea})
    tt = np.array([-15.0, 5.0, 12.5, 33.0, 50.0])
    s = np.array([0.1, 0.3, 0.55, 0.8, 1.0])
    p = cell.lookup(s, tt)
    np.testing.assert_allclose(p["r0_ohm"], arrhenius(0.02, ea, tt) * (1 + 0.5 * (1 - s)), rtol=1e-12)
    # r1 has no Ea: exact inside the table range, clamped outside it
    r1_in = arrhenius(0.01, ea, np.clip(tt, 0, 45)) * (1 + 0.5 * (1 - s))
    np.testing.assert_allclose(p["r1_ohm"], r1_in, rtol=1e-12)
    np.testing.assert_allclose(p["ocv_V"], 3.3 + 0.5 * s + 1e-3 * (np.clip(tt, 0, 45) - 25), atol=1e-12)
    np.testing.assert_allclose(p["tau1_s"], 20.0 + 0.5 * (25 - np.clip(tt, 0, 45)), rtol=1e-12)
    # SOC clamped at the grid ends, scalar in -> 0-d out
    q = cell.lookup(-0.2, 25.0)
    assert q["ocv_V"].shape == () and float(q["ocv_V"]) == pytest.approx(3.3)


def test_nan_table_entries_are_filled_along_soc():
    soc = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    r0 = np.array([[np.nan, 0.03, np.nan, 0.02, np.nan]])
    cell = CellModel(capacity_Ah=1.0, soc=soc, temperatures_C=[25.0], ocv_V=3.0 + soc[None, :],
                     r0_ohm=r0, r_ohm=[], tau_s=[])
    np.testing.assert_allclose(cell.r0_ohm[0], [0.03, 0.03, 0.025, 0.02, 0.02])


# ---------------------------------------------------------------- parameters.json
def hand_written_parameters() -> dict:
    return {
        "capacity_Ah": 50.0, "coulombic_efficiency": 0.995, "n_rc": 2,
        "tables": [
            {"temperature_C": 40.0, "soc": [0.0, 0.5, 1.0],
             "ocv_V": [3.0, 3.3, 3.5], "r0_ohm": [0.0012, 0.0010, 0.0011],
             "r1_ohm": [0.0008, 0.0006, 0.0007], "c1_F": [30000.0, 40000.0, None],
             "tau1_s": [24.0, 24.0, None],
             "r2_ohm": [0.0010, 0.0009, 0.0010], "tau2_s": [500.0, 450.0, 480.0],
             "fit_rmse_mV": [0.5, 0.4, None], "bandwidth_Hz": [0.04, 0.04, 0.04]},
            {"temperature_C": 10.0, "soc": [0.0, 0.25, 0.5, 0.75, 1.0],
             "ocv_V": [2.99, 3.2, 3.29, 3.4, 3.49],
             "ocv_charge_V": [3.0, 3.21, 3.3, 3.41, 3.5], "ocv_discharge_V": [2.98, 3.19, 3.28, 3.39, 3.48],
             "r0_ohm": [0.0030, None, 0.0025, None, 0.0028],
             "r1_ohm": [0.0016, 0.0015, 0.0014, 0.0015, 0.0016],
             "tau1_s": [30.0, 30.0, 30.0, 30.0, 30.0],
             "r2_ohm": [0.002, 0.002, 0.002, 0.002, 0.002], "c2_F": [300000.0] * 5},
        ],
        "arrhenius": {"ea_J_per_mol": 22000.0, "t_ref_C": 25.0,
                      "elements": {"r1": {"ea_J_per_mol": 18000.0, "ea_stderr_J_per_mol": 900.0}}},
        "voltage_limits_V": [2.5, 3.65],
    }


def test_from_parameters_reads_hand_written_dict(tmp_path):
    d = hand_written_parameters()
    m = CellModel.from_parameters(d)
    assert m.capacity_Ah == 50.0 and m.coulombic_efficiency == 0.995 and m.n_rc == 2
    np.testing.assert_allclose(m.temperatures_C, [10.0, 40.0])      # sorted
    np.testing.assert_allclose(m.soc, [0.0, 0.25, 0.5, 0.75, 1.0])  # union grid
    assert m.ea_J_per_mol == {"r1": 18000.0, "r0": 22000.0}
    assert (m.v_min_V, m.v_max_V) == (2.5, 3.65)
    assert m.isothermal
    # branches only in one table -> not used (mean OCV)
    assert not m.has_hysteresis
    p40 = m.lookup([0.0, 0.25, 1.0], 40.0)
    np.testing.assert_allclose(p40["r0_ohm"], [0.0012, 0.0011, 0.0011])
    np.testing.assert_allclose(p40["tau1_s"], [24.0, 24.0, 24.0])   # null tau filled along SOC
    p10 = m.lookup([0.25, 0.75], 10.0)
    np.testing.assert_allclose(p10["r0_ohm"], [0.00275, 0.00265])   # null filled along SOC
    np.testing.assert_allclose(m.lookup(0.5, 10.0)["tau2_s"], 0.002 * 300000.0)  # tau = R C
    # between 10 and 40 C: ln R linear in 1/T
    x = lambda c: 1 / (c + 273.15)
    w = (x(25.0) - x(10.0)) / (x(40.0) - x(10.0))
    want = math.exp(math.log(0.0025) + w * (math.log(0.0010) - math.log(0.0025)))
    assert float(m.lookup(0.5, 25.0)["r0_ohm"]) == pytest.approx(want, rel=1e-12)
    # below 10 C: Arrhenius extrapolation with the global Ea for R0
    assert float(m.lookup(0.5, -10.0)["r0_ohm"]) == pytest.approx(
        0.0025 * math.exp(22000 / R_GAS * (x(-10.0) - x(10.0))), rel=1e-12)
    # file path and round trip through to_parameters
    f = tmp_path / "parameters.json"
    f.write_text(json.dumps(d))
    m2 = CellModel.from_parameters(f)
    m3 = CellModel.from_parameters(json.loads(json.dumps(m2.to_parameters())))
    for mm in (m2, m3):
        for key in ("ocv_V", "r0_ohm", "r1_ohm", "tau1_s", "r2_ohm", "tau2_s"):
            np.testing.assert_allclose(mm.lookup([0.1, 0.6], [15.0, 35.0])[key],
                                       m.lookup([0.1, 0.6], [15.0, 35.0])[key], rtol=1e-12)
    assert m3.ea_J_per_mol == m.ea_J_per_mol


def test_from_parameters_minimal_and_errors(tmp_path):
    minimal = {"capacity_Ah": 3.0, "tables": [{"temperature_C": 25.0, "soc": [0, 1], "ocv_V": [3.0, 4.2],
                                               "r0_ohm": [0.02, 0.02]}]}
    m = CellModel.from_parameters(minimal)
    assert m.n_rc == 0 and m.coulombic_efficiency == 1.0
    r = simulate(m, [0.0, 1.0], [-1.0, -1.0], soc0=0.5)
    assert r.voltage_V[0] == pytest.approx(3.6 - 0.02)
    with pytest.raises(ConfigError, match="capacity_Ah"):
        CellModel.from_parameters({"tables": minimal["tables"]})
    bad = json.loads(json.dumps(minimal))
    bad["tables"][0]["r0_ohm"] = [0.02]
    with pytest.raises(ConfigError, match=r"tables\[0\].*r0_ohm"):
        CellModel.from_parameters(bad)
    pct = json.loads(json.dumps(minimal))
    pct["tables"][0]["soc"] = [0, 100]
    with pytest.raises(ConfigError, match="percent"):
        CellModel.from_parameters(pct)
    with pytest.raises(ConfigError, match="not found"):
        CellModel.from_parameters(tmp_path / "missing.json")
    neg = json.loads(json.dumps(minimal))
    neg["tables"][0]["soc"] = [0, 0.5, 1]
    neg["tables"][0]["ocv_V"] = [3.0, 3.6, 4.2]
    neg["tables"][0]["r0_ohm"] = [0.02, 0.0, 0.03]       # a failed fit is written as null, not 0
    with pytest.raises(ConfigError, match=r"tables\[0\]\.r0_ohm\[1\]: must be > 0"):
        CellModel.from_parameters(neg)
    neg["tables"][0]["r0_ohm"] = [0.02, None, 0.03]
    assert float(CellModel.from_parameters(neg).lookup(0.5)["r0_ohm"]) == pytest.approx(0.025)
    two = json.loads(json.dumps(minimal))
    two["n_rc"] = 1
    with pytest.raises(ConfigError, match="r1_ohm"):
        CellModel.from_parameters(two)


def test_current_dependence_reads_writes_and_validates(tmp_path):
    d = hand_written_parameters()
    nt, ns = 2, 5                                  # the model grid: 10 and 40 C, union SOC grid of 5 points
    f3 = [[[1.0, 0.9 - 0.01 * a - 0.02 * b, 0.8] for b in range(ns)] for a in range(nt)]
    d["current_dependence"] = {"r0": {"c_rate": [0.2, 1.0, 2.0], "factor": [1.0, 0.9, 0.85]},
                               "r1": {"c_rate": [0.0, 1.0, 4.0], "factor": f3}}
    m = CellModel.from_parameters(d)
    base = CellModel.from_parameters(hand_written_parameters())
    # 1.5 C = 75 A on the 50 Ah cell: R0 factor 0.875 (between 1 and 2 C); R1 at 10 C, SOC 0.25:
    # between 0.88 (1 C) and 0.8 (4 C)
    p = m.lookup(0.25, 10.0, current_A=-75.0)
    q = base.lookup(0.25, 10.0)
    assert float(p["r0_ohm"]) == pytest.approx(0.875 * float(q["r0_ohm"]), rel=1e-12)
    assert float(p["r1_ohm"]) == pytest.approx((0.88 + (0.8 - 0.88) * 0.5 / 3.0) * float(q["r1_ohm"]), rel=1e-12)
    assert float(m.lookup(0.25, 10.0, current_A=1.0)["r0_ohm"]) == float(q["r0_ohm"])   # below 0.2 C: 1.0
    assert float(m.lookup(0.25, 10.0)["r0_ohm"]) == float(q["r0_ohm"])                  # no current: tables
    again = CellModel.from_parameters(json.loads(json.dumps(m.to_parameters())))
    for key, (axis, factor) in m.current_dependence.items():
        np.testing.assert_array_equal(again.current_dependence[key][0], axis)
        np.testing.assert_array_equal(again.current_dependence[key][1], factor)
    for bad, words in ((("r0", {"c_rate": [0.0, 1.0], "factor": [0.9, 0.8]}), "1.0 at the lowest"),
                       (("r0", {"c_rate": [1.0, 0.5], "factor": [1.0, 0.8]}), "ascending"),
                       (("r0", {"c_rate": [0.0, 1.0], "factor": [1.0, -0.8]}), "> 0"),
                       (("r1", {"c_rate": [0.0, 1.0], "factor": [[1.0, 0.8]]}), "expected"),
                       (("r7", {"c_rate": [0.0, 1.0], "factor": [1.0, 0.8]}), "not a resistance"),
                       (("r0", {"factor": [1.0, 0.8]}), "needs 'c_rate'")):
        dd = hand_written_parameters()
        dd["current_dependence"] = dict([bad])
        f = tmp_path / "p.json"
        f.write_text(json.dumps(dd))
        with pytest.raises(ConfigError, match=words) as err:
            CellModel.from_parameters(f)
        assert str(f) in str(err.value)


# ---------------------------------------------------------------- power mode
def test_simulate_power_solves_p_equals_iv_and_matches_simulate():
    from cyclerkit.cell.synthetic import reference_cell
    cell = reference_cell("lfp", capacity_Ah=50.0)
    t = np.arange(0.0, 1370.0)
    rng = np.random.default_rng(0)
    p_pack = np.repeat(rng.uniform(-40e3, 15e3, 137), 10)
    ns, npar = 96, 1
    r = simulate_power(cell, t, p_pack, n_series=ns, n_parallel=npar, soc0=0.8, ambient_C=25.0)
    ok = ~r.limited
    assert ok.mean() > 0.95
    pv = r.pack_current_A * r.pack_voltage_V
    np.testing.assert_allclose(pv[ok], p_pack[ok], rtol=1e-9)
    np.testing.assert_allclose(r.unmet_power_W[ok], 0.0, atol=1e-6)
    # the returned current drives simulate() to the same voltage
    again = simulate(cell, t, r.cell_current_A, soc0=0.8, ambient_C=25.0, thermal_tol_K=1e-8)
    assert np.max(np.abs(again.voltage_V - r.cell_voltage_V)) < 1e-5
    assert np.max(np.abs(again.soc - r.soc)) < 1e-6
    assert r.soc[-1] < 0.8 and r.temperature_C.max() > 25.0


def test_simulate_power_flags_limits():
    cell = flat_cell()                       # E = 3.7 V, R0 = 20 mOhm -> Pmax = E^2/(4 R0) = 171 W
    pmax = 3.7 ** 2 / (4 * R0)
    t = np.arange(4.0)
    r = simulate_power(cell, t, np.array([-0.5 * pmax, -1.5 * pmax, 10.0, -0.5 * pmax]), soc0=0.5,
                       thermal=False)
    assert list(r.power_limited) == [False, True, False, False]
    assert r.cell_current_A[1] == pytest.approx(-3.7 / (2 * R0) + 0.0, rel=0.05)
    assert r.unmet_power_W[1] < -0.4 * pmax           # short by about a third of the request
    assert r.delivered_power_W[1] == pytest.approx(r.cell_current_A[1] * r.cell_voltage_V[1])
    # current limit (pack level, shared by 2 parallel cells) and voltage limits
    r2 = simulate_power(cell, [0.0, 1.0, 2.0], [-200.0, -10.0, 300.0], n_series=1, n_parallel=2,
                        soc0=0.5, current_limit_A=20.0, v_min_V=3.4, v_max_V=3.85, thermal=False)
    assert r2.current_limited[0] and not r2.current_limited[1]
    assert abs(r2.pack_current_A[0]) == pytest.approx(20.0) or r2.voltage_limited[0]
    assert r2.voltage_limited[2] and r2.cell_voltage_V[2] == pytest.approx(3.85, abs=1e-12)
    assert r2.limited[0] and not r2.limited[1]
    assert np.all(r2.cell_voltage_V >= 3.4 - 1e-12)


def test_simulate_voltage_holds_cv():
    from cyclerkit.cell.synthetic import reference_cell
    cell = reference_cell("nmc")
    t = np.arange(0.0, 600.0, 1.0)
    r = simulate_voltage(cell, t, 4.1, soc0=0.8, current_limit_A=3.0, min_current_A=0.0)
    free = ~r.current_limited
    np.testing.assert_allclose(r.voltage_V[free], 4.1, atol=1e-12)
    assert np.all(np.diff(r.current_A[free]) <= 1e-9)        # CV current tapers
    again = simulate(cell, t, r.current_A, soc0=0.8, thermal_tol_K=1e-8)
    assert np.max(np.abs(again.voltage_V - r.voltage_V)) < 1e-5


# ---------------------------------------------------------------- frequency domain
def test_impedance_limits_and_corner():
    cell = flat_cell()
    z = impedance(cell, [0.0, 1e6], 0.5, 25.0)
    assert z[0].real == pytest.approx(R0 + R1 + R2) and z[0].imag == 0.0
    assert z[1].real == pytest.approx(R0, rel=1e-6)
    zc = impedance(cell, 1.0 / (2 * np.pi * TAU1), 0.5)
    one = R1 / (1 + 1j)
    two = R2 / (1 + 1j * TAU2 / TAU1)
    assert zc == pytest.approx(R0 + one + two)
    dv = step_response(cell, [-1.0, 0.0, 1e5], 0.5, 25.0, current_A=1.0, relative=True)
    np.testing.assert_allclose(dv, [0.0, R0, R0 + R1 + R2])


# ---------------------------------------------------------------- properties
from hypothesis import given, settings
from hypothesis import strategies as st


@settings(max_examples=30, deadline=None)
@given(r0=st.floats(1e-4, 0.1), r1=st.floats(1e-4, 0.1), r2=st.floats(1e-4, 0.1),
       tau1=st.floats(0.05, 100.0), tau2=st.floats(100.0, 1e4), i=st.floats(-50.0, 50.0),
       dt=st.floats(0.01, 20.0))
def test_step_response_property(r0, r1, r2, tau1, tau2, i, dt):
    cell = CellModel.constant(1e6, r0_ohm=r0, r_ohm=(r1, r2), tau_s=(tau1, tau2), ocv_V=3.3)
    t = np.arange(0.0, 400 * dt, dt)
    res = simulate(cell, t, np.full(t.size, i), soc0=0.5, thermal=False)
    want = step_response(cell, t, 0.5, 25.0, i)
    assert np.max(np.abs(res.voltage_V - want)) <= 1e-12 * max(1.0, abs(i))
