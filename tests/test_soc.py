"""Capacity, coulombic efficiency and SOC (cyclerkit.characterisation.soc)."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from conftest import shared_file

from cyclerkit.cell import synthetic as sy
from cyclerkit.errors import DataError
from cyclerkit.characterisation.segment import segment_steps
from cyclerkit.characterisation.soc import (cumulative_charge_Ah, estimate_capacity, soc_anchor, soc_trace,
                                            unlogged_soc_moves)


@pytest.fixture(scope="module")
def cell():
    return sy.reference_cell("nmc", capacity_Ah=3.0, thermal=False, coulombic_efficiency=0.998)


def test_capacity_and_efficiency_from_slow_capacity_test(cell):
    run = sy.capacity_test(cell, 25.0, c_rate=0.05, charge_c_rate=0.5, return_run=True)
    df, truth = run.frame(), run.true_record()
    s = segment_steps(df)
    est = estimate_capacity(df, s)
    assert est.method == "full_discharge"
    # truth: the model's SOC span between the end of the CV charge (C/50 cut-off leaves the cell
    # ~0.8 % short of full) and the C/20 discharge cut-off, times the model capacity
    full = int(s.loc[s["kind"] == "cv_charge", "stop_row"].iloc[0]) - 1
    empty = int(s.loc[s["kind"] == "cc_discharge", "stop_row"].iloc[0]) - 1
    true_cap = 3.0 * (truth["soc"].iloc[full] - truth["soc"].iloc[empty])
    assert est.capacity_Ah == pytest.approx(true_cap, rel=0.005)
    assert est.capacity_Ah == pytest.approx(3.0, rel=0.015)
    assert est.coulombic_efficiency == pytest.approx(0.998, abs=5e-4)
    assert len(est.full_discharges_Ah) == 1


def test_capacity_counts_pulse_test_between_limits(cell):
    # paper test: the full discharge is the counted charge from the end of the CV charge to the
    # discharge that ends at v_min; check it against the cycler's own (true-current) counters
    df = sy.paper_pulse_rest_test(cell, 25.0)
    s = segment_steps(df)
    est = estimate_capacity(df, s)
    full_end = int(s.loc[s["kind"] == "cv_charge", "stop_row"].iloc[0]) - 1
    empty_end = int(s.loc[(s["kind"] == "cc_discharge") &
                          (s["v_end_V"] <= df["voltage_volt"].min() + 0.02), "stop_row"].iloc[0]) - 1
    d = df["discharging_capacity_ah"].to_numpy() - df["charging_capacity_ah"].to_numpy()
    assert est.capacity_Ah == pytest.approx(d[empty_end] - d[full_end], rel=2e-3)
    # at 0.5 C the cut-off is reached a little before true empty: 90-100 % of the true capacity
    assert 0.9 * 3.0 < est.capacity_Ah < 3.0
    # the user's value wins but the record's figure is noted
    user = estimate_capacity(df, s, capacity_Ah=3.1)
    assert user.capacity_Ah == 3.1 and user.method == "user" and "full discharge" in " ".join(user.notes)
    with pytest.raises(DataError, match="positive"):
        estimate_capacity(df, s, capacity_Ah=-1.0)


def test_soc_trace_follows_true_soc(cell):
    run = sy.paper_pulse_rest_test(cell, 25.0, return_run=True)
    df, truth = run.frame(), run.true_record()
    s = segment_steps(df)
    row, val, why = soc_anchor(df, s)
    assert val == 1.0 and "CV" in why
    soc = soc_trace(df, 3.0, coulombic_efficiency=0.998, steps=s)
    true = truth["soc"].to_numpy()
    # anchored at the end of the CV charge (the C/50 CV cut-off leaves SOC_true ~0.8 % short of full)
    assert true[row] == pytest.approx(1.0, abs=0.01)
    assert np.max(np.abs((soc - soc[row]) - (true - true[row]))) < 0.003
    # a numeric anchor is the SOC of the first row
    soc0 = soc_trace(df, 3.0, coulombic_efficiency=0.998, anchor=float(true[0]), steps=s)
    assert np.max(np.abs(soc0 - true)) < 0.003
    # 'empty' anchors SOC 0 at the discharge that ends on the cut-off
    se = soc_trace(df, 3.0, anchor="empty", steps=s)
    assert se.min() == pytest.approx(0.0, abs=0.01)


def test_soc_bridges_a_gap_with_the_capacity_counter():
    # 1 A discharge for 1 h logged, then a 1 h gap (not logged) at 1 A, then 1 h logged
    t = np.r_[np.arange(0, 3600, 1.0), np.arange(7200, 10800, 1.0)]
    i = np.full(len(t), -1.0)
    q = np.r_[-t[:3600] / 3600.0, -(t[3600:] - 0.0) / 3600.0]
    df = pd.DataFrame({"test_time_second": t, "voltage_volt": 3.7, "current_ampere": i, "net_capacity_ah": q})
    soc = soc_trace(df, 10.0, anchor=1.0)
    assert soc[-1] == pytest.approx(1.0 - 10799 / 3600 / 10.0, abs=1e-6)
    # without the counter the gap is integrated as logged: both samples show 1 A, so the same here,
    # but a gap at rest-current ends (Panasonic) needs the counter:
    i2 = i.copy()
    i2[3599] = 0.0
    i2[3600] = 0.0
    df2 = df.assign(current_ampere=i2)
    assert cumulative_charge_Ah(df2)[-1] == pytest.approx(q[-1] - q[0], abs=2e-3)
    assert cumulative_charge_Ah(df2.drop(columns="net_capacity_ah"))[-1] > q[-1] + 0.9


def test_an_unlogged_move_between_rests_is_found_a_logging_pause_is_not(cell):
    """Rows cut out of a synthetic HPPC: across a pause inside a long rest the rest voltage stays;
    across a cut that removes a SOC-change discharge it moves, and nothing gives that charge."""
    df = sy.paper_pulse_rest_test(cell, 25.0)
    s = segment_steps(df)
    rests = s[(s["kind"] == "rest") & (s["duration_s"] > 1800)]
    r = rests.iloc[len(rests) // 2]
    a, b = int(r["start_row"]), int(r["stop_row"])
    pause = df.drop(index=df.index[a + (b - a) // 3:a + 2 * (b - a) // 3]).reset_index(drop=True)
    assert unlogged_soc_moves(pause, segment_steps(pause)) == []
    # cut from the middle of this long rest to the middle of the next one: the pulses and the
    # SOC step between them are gone, the rest voltages on each side differ
    nxt = rests.iloc[len(rests) // 2 + 1]
    c = int(nxt["start_row"]) + (int(nxt["stop_row"]) - int(nxt["start_row"])) // 2
    cut = df.drop(index=df.index[(a + b) // 2:c]).drop(columns=[x for x in df.columns if "capacity" in x])
    cut = cut.reset_index(drop=True)
    moves = unlogged_soc_moves(cut, segment_steps(cut))
    assert len(moves) == 1
    row, gap_s, v0, v1 = moves[0]
    assert row == (a + b) // 2 and gap_s > 1800 and abs(v1 - v0) > 0.01


def test_soc_errors():
    df = pd.DataFrame({"test_time_second": np.arange(100.0), "voltage_volt": np.linspace(3.6, 3.7, 100),
                       "current_ampere": np.r_[np.zeros(10), np.full(90, 1.0)]})
    with pytest.raises(DataError, match="anchor"):
        soc_trace(df, 2.0)
    with pytest.raises(DataError, match="positive"):
        soc_trace(df, 0.0)
    with pytest.raises(DataError, match="CV"):
        soc_trace(df, 2.0, anchor="full")
    # trapezoid: half of the 0 -> 1 A interval plus 89 full seconds at 1 A
    assert soc_trace(df, 2.0, anchor=0.5)[-1] == pytest.approx(0.5 + 89.5 / 3600 / 2.0, rel=1e-9)


def test_real_nissan_capacity():
    import cyclerkit
    df, _ = cyclerkit.read(shared_file("real_pulse_data", "nissan_leaf_ornl_hppc",
                                       "NissanLeaf-cell-Low-Current-HPPC-25C-2.csv"))
    est = estimate_capacity(df)
    # CC-CV to 4.2 V then pulses and 10 % steps to 3.0 V: ~31 Ah (rated 33.1 Ah, ORNL uses 32)
    assert est.method == "full_discharge"
    assert 30.5 < est.capacity_Ah < 32.0
    soc = soc_trace(df, est.capacity_Ah)
    assert soc.max() == pytest.approx(1.0, abs=0.002) and soc.min() == pytest.approx(0.0, abs=0.002)


def test_real_nissan_cycling_capacity_and_efficiency():
    import cyclerkit
    df, _ = cyclerkit.read(shared_file("real_pulse_data", "nissan_leaf_ornl_hppc",
                                       "NissanLeaf-cell-Cycling-10C-24C-40C.csv"))
    est = estimate_capacity(df)
    # 8 C/15 cycles between CC-CV charges and 3.0 V: ~30 Ah each
    assert est.method == "full_discharge" and len(est.full_discharges_Ah) >= 7
    assert 29.0 < est.capacity_Ah < 31.0
    # discharge / recharge measures slightly above 1 here (cycles at different temperatures): capped
    assert est.coulombic_efficiency == 1.0
    assert any("> 1" in n for n in est.notes)
