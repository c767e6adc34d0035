"""Synthetic known-truth cells and cycler procedures (cyclerkit.cell.synthetic)."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from cyclerkit.cell import synthetic as sy
from cyclerkit.cell.simulate import simulate
from cyclerkit.cell.temperature import R_GAS_J_PER_MOL_K as R_GAS
from cyclerkit.errors import ConfigError


@pytest.fixture(scope="module")
def nmc():
    return sy.reference_cell("nmc")


@pytest.fixture(scope="module")
def paper_run(nmc):
    return sy.paper_pulse_rest_test(nmc, 25.0, return_run=True)


def steps_of(df: pd.DataFrame) -> pd.DataFrame:
    g = df.groupby("step_count", sort=True)
    out = g.agg(step_id=("step_id", "first"), step_type=("step_type", "first"),
                t_first=("test_time_second", "first"), t_last=("test_time_second", "last"),
                current=("current_ampere", "median"), n=("voltage_volt", "size"))
    out["t_start"] = out["t_last"].shift(1).fillna(0.0)      # previous step's end record
    out["duration_s"] = out["t_last"] - out["t_start"]
    return out


# ---------------------------------------------------------------- reference cells
def test_reference_cells_have_the_specified_magnitudes(nmc):
    p = nmc.lookup(0.5, 25.0)
    assert 0.018 < float(p["r0_ohm"]) < 0.024
    assert 0.009 < float(p["r1_ohm"]) < 0.013 and 15 < float(p["tau1_s"]) < 25
    assert 0.013 < float(p["r2_ohm"]) < 0.02 and 300 < float(p["tau2_s"]) < 500
    assert float(nmc.lookup(0.0, 25.0)["r0_ohm"]) > 1.4 * float(p["r0_ohm"])     # rises at low SOC
    ocv = nmc.lookup(np.array([0.0, 1.0]), 25.0)["ocv_V"]
    np.testing.assert_allclose(ocv, [3.0, 4.2], atol=1e-9)
    assert 0.003 < float(p["hysteresis_V"]) < 0.01
    assert nmc.heat_capacity_J_per_K == pytest.approx(45.0) and nmc.thermal_resistance_K_per_W == 10.0
    # Arrhenius between and beyond the tables
    x = lambda c: 1 / (c + 273.15)
    for t in (-30.0, 5.0, 37.0, 70.0):
        ratio = float(nmc.lookup(0.5, t)["r0_ohm"]) / float(p["r0_ohm"])
        assert ratio == pytest.approx(math.exp(25e3 / R_GAS * (x(t) - x(25.0))), rel=1e-10)

    lfp = sy.reference_cell("lfp", capacity_Ah=50.0)
    q = lfp.lookup(np.linspace(0.2, 0.9, 15), 25.0)
    assert np.all((q["ocv_V"] > 3.19) & (q["ocv_V"] < 3.36))                      # flat plateau
    assert np.all((q["hysteresis_V"] > 0.01) & (q["hysteresis_V"] < 0.021))
    assert float(lfp.lookup(0.5, 25.0)["r0_ohm"]) == pytest.approx(
        float(sy.reference_cell("lfp").lookup(0.5, 25.0)["r0_ohm"]) * 3 / 50)
    with pytest.raises(ConfigError):
        sy.reference_cell("lco")


def test_truth_table_matches_lookup(nmc):
    tt = sy.truth_table(nmc, 10.0)
    assert list(tt["soc"]) == pytest.approx([k / 10 for k in range(11)])
    assert {"ocv_V", "ocv_charge_V", "ocv_discharge_V", "r0_ohm", "r1_ohm", "tau1_s", "r2_ohm",
            "tau2_s", "c1_F", "c2_F"} <= set(tt.columns)
    p = nmc.lookup(tt["soc"].to_numpy(), 10.0)
    np.testing.assert_allclose(tt["tau2_s"], p["tau2_s"])
    assert (tt["r0_ohm"] > sy.truth_table(nmc, 25.0)["r0_ohm"]).all()


# ---------------------------------------------------------------- paper test
def test_paper_test_step_sequence_and_rests(paper_run):
    df = paper_run.frame()
    for col in ("test_time_second", "voltage_volt", "current_ampere", "step_id", "step_count",
                "step_type", "cycle_count", "surface_temperature_celsius",
                "ambient_temperature_celsius", "charging_capacity_ah", "discharging_capacity_ah"):
        assert col in df.columns
    st = steps_of(df)
    ids = st["step_id"].tolist()
    assert ids[:3] == [1, 2, 3]
    types = dict(zip(st["step_id"], st["step_type"].astype(str)))
    assert types == {1: "CC_CHG", 2: "CV_CHG", 3: "REST", 4: "CC_DCH", 5: "REST", 6: "CC_CHG",
                     7: "REST", 8: "CV_CHG"}
    body = ids[3:]
    n_dch = body.count(4)
    assert body[:2 * n_dch] == [4, 5] * n_dch and 9 <= n_dch <= 11
    rest_durations = st.loc[st["step_type"] == "REST", "duration_s"]
    np.testing.assert_allclose(rest_durations, 3600.0, atol=1e-6)
    dch = st[st["step_id"] == 4]
    np.testing.assert_allclose(dch["duration_s"].iloc[:-1], 720.0, atol=1e-6)   # 10 % at 0.5 C
    assert dch["duration_s"].iloc[-1] < 720.0                                   # ended at v_min
    np.testing.assert_allclose(dch["current"], -1.5, atol=0.003)
    assert ids[-2:] == [8, 7]                                                   # topped up by CV, rest
    assert (df["cycle_count"] == 1).all()
    # the cycler stops at the limits
    assert df["voltage_volt"].min() >= 3.0 - 0.002 and df["voltage_volt"].max() <= 4.2 + 0.002


def test_paper_test_soc_reaches_empty_and_full(paper_run):
    rec = paper_run.true_record()
    assert rec["soc"].max() > 0.985
    assert rec["soc"].min() < 0.05
    assert rec["soc"].iloc[-1] > 0.98
    # end of each rest is at equilibrium: voltage equals the OCV branch of the last direction
    cell = paper_run.cell
    ends = rec.groupby("step_count").tail(1)
    ends = ends[rec.loc[ends.index, "step_id"] == 5]
    want = cell.lookup(ends["soc"].to_numpy(), 25.0)["ocv_discharge_V"]
    # small residual: cell temperature still settles after the pulse (entropic term)
    np.testing.assert_allclose(ends["voltage_volt"], want, atol=2e-4)


def test_logging_noise_and_quantisation(paper_run):
    df = paper_run.frame()
    v = df["voltage_volt"].to_numpy()
    i = df["current_ampere"].to_numpy()
    np.testing.assert_allclose(np.round(v / 1e-4) * 1e-4, v, atol=1e-9)        # 0.1 mV ADC steps
    np.testing.assert_allclose(np.round(i / 1e-3) * 1e-3, i, atol=1e-9)        # 1 mA ADC steps
    rec = paper_run.true_record()
    err = v - rec["voltage_volt"].to_numpy()
    assert 0.2e-3 < err.std() < 0.45e-3                                         # 0.3 mV noise + ADC
    rest = (df["step_type"] == "REST").to_numpy()
    assert np.unique(i[rest]).size >= 3                                         # noisy zero current
    # reproducible with the seed, different with another
    again = paper_run.frame()
    assert np.array_equal(again["voltage_volt"].to_numpy(), v)
    paper_run.log.seed = 1
    try:
        assert not np.array_equal(paper_run.frame()["voltage_volt"].to_numpy(), v)
    finally:
        paper_run.log.seed = 0


def test_sampling_fast_after_edges(paper_run):
    df = paper_run.frame()
    t = df["test_time_second"].to_numpy()
    sc = df["step_count"].to_numpy()
    starts = np.flatnonzero(np.diff(sc) != 0) + 1
    # first record of a step is 0.1 s after the previous step's end record
    np.testing.assert_allclose(t[starts] - t[starts - 1], 0.1, atol=1e-6)
    k = starts[2]                                      # first CC discharge step
    d = np.diff(t[k:k + 120])
    assert np.allclose(d[:90], 0.1, atol=1e-6) and np.allclose(d[100:115], 1.0, atol=1e-6)
    rest = starts[3]
    d = np.diff(t[rest:rest + 130])
    assert np.allclose(d[:90], 0.1, atol=1e-6) and np.allclose(d[100:125], 10.0, atol=1e-6)
    # step time restarts at every edge: first record of a step at 0.1 s
    np.testing.assert_allclose(df["step_time_second"].to_numpy()[starts], 0.1, atol=1e-6)
    assert df["step_time_second"].iloc[0] == 0.0
    # capacities are cumulative counters from the true current
    assert np.all(np.diff(df["charging_capacity_ah"]) >= 0)
    assert np.all(np.diff(df["discharging_capacity_ah"]) >= 0)


def test_generated_record_is_reproduced_by_simulate(nmc):
    log = sy.LoggingConfig.noiseless()
    run = sy.paper_pulse_rest_test(nmc, 25.0, logging=log, return_run=True, both_directions=False)
    df = run.frame()
    rec = run.true_record()
    t = df["test_time_second"].to_numpy()
    i = df["current_ampere"].to_numpy()
    # the record's current is the true current; re-simulating the whole log gives the logged voltage
    # except for the 0.1 s after each edge that the log does not show (forward hold of the old current)
    res = simulate(nmc, t, i, soc0=rec["soc"].iloc[0], ambient_C=25.0, hysteresis0=-1.0)
    err = np.abs(res.voltage_V - df["voltage_volt"].to_numpy())
    assert np.median(err) < 2e-4 and err.max() < 5e-3


# ---------------------------------------------------------------- other procedures
def test_hppc_pulses(nmc):
    df = sy.hppc_test(nmc, 25.0)
    st = steps_of(df)
    pulses = st[st["step_id"].isin([4, 6])]
    np.testing.assert_allclose(pulses["duration_s"], 10.0, atol=1e-6)
    np.testing.assert_allclose(pulses.loc[pulses["step_id"] == 4, "current"], -3.0, atol=0.003)
    np.testing.assert_allclose(pulses.loc[pulses["step_id"] == 6, "current"], 2.25, atol=0.003)
    between = st[st["step_id"].isin([5, 7])]
    np.testing.assert_allclose(between["duration_s"], 40.0, atol=1e-6)
    n_sets = int((st["step_id"] == 4).sum())
    assert 8 <= n_sets <= 10
    assert df.attrs["synthetic"]["true_soc_end"] < 0.05


def test_capacity_and_gitt(nmc):
    cap = sy.capacity_test(nmc, 25.0, c_rate=0.2, recharge=False)
    st = steps_of(cap)
    dch = cap[cap["step_id"] == 4]
    q = dch["discharging_capacity_ah"].iloc[-1] - dch["discharging_capacity_ah"].iloc[0]
    assert 0.94 * 3.0 < q < 3.0
    assert list(st["step_id"]) == [1, 2, 3, 4, 5]
    g = sy.gitt_test(nmc, 25.0, soc_step=0.1, c_rate=0.2, rest_s=1800.0)
    gst = steps_of(g)
    assert (gst["step_id"] == 4).sum() >= 9
    np.testing.assert_allclose(gst.loc[gst["step_id"] == 5, "duration_s"], 1800.0, atol=1e-6)


def test_three_temperature_paper_test():
    lfp = sy.reference_cell("lfp", capacity_Ah=50.0)
    tests = sy.at_temperatures(sy.paper_pulse_rest_test, lfp, (10.0, 25.0, 40.0))
    assert list(tests) == [10.0, 25.0, 40.0]
    frames = list(tests.values())
    assert (frames[1]["ambient_temperature_celsius"] == 25.0).all()
    # colder -> higher resistance -> larger voltage jump at the first discharge edge
    jumps = []
    for df in frames:
        st = steps_of(df)
        k = st.index[st["step_id"] == 4][0]
        rows = df.index[df["step_count"] == k]
        jumps.append(df.loc[rows[0] - 1, "voltage_volt"] - df.loc[rows[0], "voltage_volt"])
    assert jumps[0] > jumps[1] > jumps[2] > 0


def test_edge_voltage_jump_gives_true_r0(nmc):
    """The logged data carry the truth: dV/dI at each discharge edge (first
    record 0.1 s after it) is R0 plus 0.1 s of RC response."""
    run = sy.paper_pulse_rest_test(nmc, 25.0, logging=sy.LoggingConfig.noiseless(), return_run=True,
                                   both_directions=False)
    df = run.frame()
    rec = run.true_record()
    sc = df["step_count"].to_numpy()
    starts = np.flatnonzero(np.diff(sc) != 0) + 1
    checked = 0
    for k in starts:
        if df["step_id"].iloc[k] != 4:
            continue
        dv = df["voltage_volt"].iloc[k] - df["voltage_volt"].iloc[k - 1]
        di = df["current_ampere"].iloc[k] - df["current_ampere"].iloc[k - 1]
        p = nmc.lookup(rec["soc"].iloc[k - 1], 25.0)
        fast = sum(float(p[f"r{j}_ohm"]) * (1 - math.exp(-0.1 / float(p[f"tau{j}_s"]))) for j in (1, 2))
        assert dv / di == pytest.approx(float(p["r0_ohm"]) + fast, rel=2e-3)
        checked += 1
    assert checked >= 9
