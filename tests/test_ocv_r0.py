"""OCV points / table (cyclerkit.characterisation.ocv) and R0 at current edges (cyclerkit.characterisation.resistance)."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from conftest import shared_file

from cyclerkit.cell import synthetic as sy
from cyclerkit.errors import DataError
from cyclerkit.characterisation.ocv import ocv_points, ocv_table
from cyclerkit.characterisation.resistance import r0_points
from cyclerkit.characterisation.segment import segment_steps
from cyclerkit.characterisation.soc import estimate_capacity, soc_trace



def test_ocv_points_match_true_branch_ocv(paper):
    cell, df, truth, s, soc = paper
    pts = ocv_points(df, s, soc)
    assert len(pts) == 20
    assert set(pts["branch"]) == {"charge", "discharge"}
    # the rests after discharge steps are on the discharge branch, after charge steps on the charge one
    rows = s.set_index("step").loc[pts["step"], "stop_row"].to_numpy() - 1
    true_soc = truth["soc"].to_numpy()[rows]
    look = cell.lookup(true_soc, 25.0)
    want = np.where(pts["branch"] == "discharge", look["ocv_discharge_V"], look["ocv_charge_V"])
    err_mV = (pts["ocv_V"].to_numpy() - want) * 1e3
    assert np.max(np.abs(err_mV)) < 2.0
    # the relaxation-fit extrapolation agrees too where it was fitted
    x = pts["ocv_extrapolated_V"].to_numpy()
    ok = np.isfinite(x)
    assert ok.sum() >= 15
    assert np.max(np.abs((x[ok] - want[ok]) * 1e3)) < 2.0
    assert np.all(np.abs(pts["dvdt_end_mV_per_h"]) < 5.0)
    assert np.isfinite(pts["temperature_C"]).all()


def test_ocv_table_branches_mean_and_hysteresis(paper):
    cell, df, _, s, soc = paper
    tab = ocv_table(ocv_points(df, s, soc))
    assert list(tab.columns) == ["soc", "ocv_discharge_V", "ocv_charge_V", "ocv_V", "hysteresis_mV"]
    both = tab[np.isfinite(tab["hysteresis_mV"]) & (tab["soc"] > 0.15) & (tab["soc"] < 0.85)]
    assert len(both) >= 10
    true_h = cell.lookup(both["soc"].to_numpy(), 25.0)["hysteresis_V"] * 1e3
    assert np.max(np.abs(both["hysteresis_mV"].to_numpy() - true_h)) < 2.0
    assert both["ocv_V"].to_numpy() == pytest.approx(
        0.5 * (both["ocv_charge_V"] + both["ocv_discharge_V"]).to_numpy())


def test_ocv_table_by_hand():
    pts = pd.DataFrame({"soc": [0.1, 0.5, 0.9, 0.3, 0.7, 0.5], "ocv_V": [3.5, 3.7, 4.0, 3.62, 3.85, 3.71],
                        "branch": ["discharge"] * 3 + ["charge"] * 3})
    tab = ocv_table(pts, soc_grid=np.array([0.0, 0.1, 0.3, 0.5, 0.7, 0.9]))
    d, c = tab["ocv_discharge_V"].to_numpy(), tab["ocv_charge_V"].to_numpy()
    assert d[1] == 3.5 and d[3] == 3.7 and d[5] == 4.0 and np.isnan(d[0])
    assert np.all(np.diff(d[1:]) > 0)                          # PCHIP keeps the points' monotonicity
    assert np.isnan(c[1]) and c[2] == 3.62 and c[3] == pytest.approx(3.71) and c[4] == 3.85
    assert np.isnan(c[5])                                      # no extrapolation beyond 0.7
    assert tab["hysteresis_mV"].iloc[3] == pytest.approx(10.0)
    assert tab["ocv_V"].iloc[1] == 3.5 and tab["ocv_V"].iloc[3] == pytest.approx(3.705)
    # default grid: the measured SOC points, merged
    assert ocv_table(pts)["soc"].tolist() == pytest.approx([0.1, 0.3, 0.5, 0.7, 0.9])


def test_ocv_needs_long_rests():
    df = pd.DataFrame({"test_time_second": np.arange(300.0), "voltage_volt": 3.7,
                       "current_ampere": np.r_[np.zeros(40), np.full(100, -1.0), np.zeros(160)]})
    s = segment_steps(df)
    with pytest.raises(DataError, match=r"no rest of >= 600 s found \(longest rest 159 s\)"):
        ocv_points(df, s, np.zeros(len(df)))


def test_r0_recovered_at_every_edge(paper):
    cell, df, truth, s, soc = paper
    r = r0_points(df, s, soc)
    assert set(r["edge"]) == {"on", "off"} and set(r["direction"]) == {"charge", "discharge"}
    assert (r["r0_ohm"] > 0).all()
    assert np.allclose(r["sample_delay_s"], 0.1, atol=1e-6)
    t = df["test_time_second"].to_numpy()
    true_soc = np.interp(r["t_edge_s"], t, truth["soc"].to_numpy())
    want = cell.lookup(true_soc, 25.0)["r0_ohm"]
    mid = (true_soc > 0.05) & (true_soc < 0.95)
    # two raw samples: 0.3 mV noise on a 30 mV step is ~1.4 % per edge; noise-averaged value < 3 %
    err_raw = r["r0_ohm"].to_numpy() / want - 1
    err_fit = r["r0_fit_ohm"].to_numpy() / want - 1
    assert np.max(np.abs(err_fit[mid])) < 0.03
    assert np.max(np.abs(err_raw[mid])) < 0.05
    assert abs(np.median(err_raw[mid])) < 0.01
    assert (r["flag"] == "").all()


def test_r0_in_hppc_pulses():
    cell = sy.reference_cell("nmc", capacity_Ah=3.0, thermal=False)
    run = sy.hppc_test(cell, 25.0, return_run=True)
    df, truth = run.frame(), run.true_record()
    s = segment_steps(df)
    r = r0_points(df, s, soc_trace(df, 3.0, steps=s))
    pulses = r[r["kind"].str.startswith("pulse")]
    assert len(pulses) >= 30
    true_soc = np.interp(pulses["t_edge_s"], df["test_time_second"], truth["soc"])
    want = cell.lookup(true_soc, 25.0)["r0_ohm"]
    err = pulses["r0_fit_ohm"].to_numpy() / want - 1
    assert np.max(np.abs(err[(true_soc > 0.1) & (true_soc < 0.95)])) < 0.03


def test_r0_misaligned_logging_and_ramps():
    # LG M50-like: the 2nd sample of the pulse step shows I = 0 but the voltage already loaded
    v = np.r_[3.70, 3.70, 3.70, 3.600, 3.598, 3.596, 3.595, np.full(20, 3.594), np.full(10, 3.69)]
    i = np.r_[0.0, 0.0, 0.0, 0.0, -5.0, -5.0, -5.0, np.full(20, -5.0), np.zeros(10)]
    df = pd.DataFrame({"test_time_second": np.arange(len(v)) * 0.1, "voltage_volt": v, "current_ampere": i,
                       "step_count": np.r_[1, 1, 1, 2, 2, 2, 2, np.full(20, 2), np.full(10, 3)]})
    r = r0_points(df, segment_steps(df), np.zeros(len(df)))
    on = r[r["edge"] == "on"].iloc[0]
    # before = a true rest sample (3.70 V), after = the first sample with |I| > half the step
    assert on["delta_voltage_V"] == pytest.approx(3.598 - 3.70)
    assert on["r0_ohm"] == pytest.approx(0.102 / 5.0)
    assert on["sample_delay_s"] == pytest.approx(0.2)             # row 2 (t = 0.2 s) to row 4 (0.4 s)
    # the same without step columns: the I = 0 sample is in the rest but its voltage has jumped
    r2 = r0_points(df.drop(columns="step_count"), segment_steps(df.drop(columns="step_count")), np.zeros(len(df)))
    assert r2[r2["edge"] == "on"]["r0_ohm"].iloc[0] == pytest.approx(0.102 / 5.0)


def test_r0_no_edges_is_an_error():
    df = pd.DataFrame({"test_time_second": np.arange(50.0), "voltage_volt": 3.7, "current_ampere": 0.0})
    with pytest.raises(DataError, match="no current edge"):
        r0_points(df, segment_steps(df), np.zeros(50))


def test_real_r0_anchors():
    import cyclerkit
    # Nissan Leaf 25 degC: 30 A pulses, R0 ~ 1.5-1.7 mOhm at mid SOC (0.5 s logging)
    df, _ = cyclerkit.read(shared_file("real_pulse_data", "nissan_leaf_ornl_hppc",
                                       "NissanLeaf-cell-Low-Current-HPPC-25C-2.csv"))
    s = segment_steps(df)
    est = estimate_capacity(df, s)
    r = r0_points(df, s, soc_trace(df, est.capacity_Ah, steps=s))
    mid = r[(r["kind"] == "pulse_discharge") & (r["edge"] == "on") & r["soc"].between(0.3, 0.7)]
    assert len(mid) >= 3
    assert 1.5e-3 <= mid["r0_ohm"].median() <= 1.7e-3
    # CC steps followed by the 60 s-logged 1 h rests are flagged: their "R0" includes relaxation
    late = r["sample_delay_s"] > 30
    assert late.sum() >= 9 and (r.loc[late, "flag"] == "long_sample_delay").all()
    assert r.loc[late, "r0_ohm"].isna().all() and (r.loc[late, "r0_delayed_ohm"] > 2e-3).all()
    # Panasonic 18650PF 25 degC: 1C (2.9 A) 10 s pulse at ~50 % SOC, R0 ~ 20.7 mOhm
    dfp, _ = cyclerkit.read(shared_file("real_pulse_data", "panasonic_18650pf_kollmeyer_hppc",
                                        "Panasonic 18650PF Data", "25degC", "5 pulse disch",
                                        "03-11-17_08.47 25degC_5Pulse_HPPC_Pan18650PF.mat"))
    sp = segment_steps(dfp)
    socp = soc_trace(dfp, 2.9, anchor=1.0, steps=sp)       # readme: SOC = 1 + Ah / 2.9
    rp = r0_points(dfp, sp, socp)
    one_c = rp[(rp["edge"] == "on") & (rp["current_A"].abs().between(2.8, 3.0)) & rp["soc"].between(0.4, 0.6)]
    assert len(one_c) >= 1
    assert one_c["r0_ohm"].median() == pytest.approx(20.7e-3, rel=0.05)


def test_real_lg_m50_misaligned_pulses():
    # LG M50 (WMG): the 2nd sample of a pulse has I = 0 but the loaded voltage; R0 from the rest
    # sample to the first sample with |I| > half the step: median of the six 25 degC cells ~28.8 mOhm
    import cyclerkit
    path = shared_file("real_pulse_data", "lgm50_wmg_pulse", "LGM50_5Ah_Pulse.mat")
    vals = []
    for cell_no in range(1, 7):
        df, _ = cyclerkit.read(path, record=f"LGM50_5Ah_Pulse/T25/SoC5/Cell{cell_no}/data")
        r = r0_points(df, segment_steps(df), np.full(len(df), 0.5))
        on = r[r["edge"] == "on"].iloc[0]
        assert on["direction"] == "discharge" and on["current_A"] == pytest.approx(-7.5, abs=0.05)
        assert on["sample_delay_s"] < 0.3
        vals.append(on["r0_ohm"])
    assert np.median(vals) == pytest.approx(28.8e-3, rel=0.03)
    assert 25e-3 < min(vals) and max(vals) < 33e-3


def test_real_lg_m50_off_edge_logged_before_the_voltage_moves():
    # LG M50 at 0 degC: the pulse's end logs two samples with I = 0 but the loaded voltage (same
    # time stamp), the relaxed voltage comes ~1 s later.  The edge is where the voltage moves: R0
    # positive and of the on edge's size (plus 1 s of relaxation), not ~0 from the stale samples
    import cyclerkit
    path = shared_file("real_pulse_data", "lgm50_wmg_pulse", "LGM50_5Ah_Pulse.mat")
    df, _ = cyclerkit.read(path, record="LGM50_5Ah_Pulse/T0/SoC5/Cell19/data")
    i = df["current_ampere"].to_numpy()
    v = df["voltage_volt"].to_numpy()
    end = int(np.flatnonzero(np.abs(np.diff(i)) > 1)[-1]) + 1          # first I = 0 row after the pulse
    assert i[end] == 0 and i[end + 1] == 0 and abs(v[end + 1] - v[end - 1]) < 1e-3   # the raw file's skew
    r = r0_points(df, segment_steps(df), np.full(len(df), 0.5))
    on, off = r[r["edge"] == "on"].iloc[0], r[r["edge"] == "off"].iloc[0]
    assert off["delta_voltage_V"] == pytest.approx(v[end + 2] - v[end - 1], abs=1e-9)
    assert 0.8 * on["r0_ohm"] < off["r0_ohm"] < 1.2 * on["r0_ohm"]
    assert off["sample_delay_s"] > 0.9                                 # stated: relaxation is inside it


def test_a_programmed_rest_logged_a_little_short_counts(paper):
    """A step lasts from its first to its last sample: a programmed 10 min rest logs as 599 s
    (real PyBOP Samsung HPPC); one logging interval / 1 % is allowed for, no more."""
    _, df, _, s, soc = paper
    rest = s[s["kind"] == "rest"]
    longest = float(rest["duration_s"].max())
    n_long = int((rest["duration_s"] >= longest - 1e-6).sum())
    assert len(ocv_points(df, s, soc, min_rest_s=longest * 1.005)) >= n_long
    with pytest.raises(DataError, match="no rest of >="):
        ocv_points(df, s, soc, min_rest_s=longest * 1.05 + 2 * float(rest["dt_median_s"].max()))
