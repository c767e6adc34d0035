"""Phase statistics on the raw UDDS trace (exact public-data facts), Table 1
as a plausibility band, current statistics and scaling."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from cyclerkit.vehicle.drivecycles import load_cycle
from cyclerkit.errors import ConfigError
from cyclerkit.vehicle.phases import (PHASE_RULES, PhaseThresholds, battery_size_factor, classify,
                                     current_histogram, current_statistics, phase_rule, phase_times,
                                     profile_statistics, scale_current, trace_from_profile)

PAPER_TABLE1 = {"total_s": 1369, "driving_s": 1180, "standing_s": 189, "accelerating_s": 506,
                "cruising_s": 247, "decelerating_s": 427, "braking_s": 271}


def _udds_times(th: PhaseThresholds) -> dict:
    c = load_cycle("udds")
    ph, d = classify(c.time_s, c.speed_m_s, th)
    return phase_times(ph, d)


def test_udds_raw_trace_exact():
    t = _udds_times(PhaseThresholds())
    assert t == {"total_s": 1369.0, "driving_s": 1128.0, "standing_s": 241.0, "accelerating_s": 447.0,
                 "cruising_s": 295.0, "decelerating_s": 386.0}


@pytest.mark.parametrize("a, acc, cru, dec", [(0.05, 496, 213, 419), (0.15, 402, 376, 350),
                                              (0.20, 365, 451, 312)])
def test_udds_threshold_table(a, acc, cru, dec):
    # reference notes section 10, other thresholds of the same rule
    t = _udds_times(PhaseThresholds(a_cruise_m_s2=a))
    assert (t["standing_s"], t["accelerating_s"], t["cruising_s"], t["decelerating_s"]) == (241, acc, cru, dec)


def test_udds_central_difference_samples():
    t = _udds_times(PhaseThresholds(difference="central"))
    assert (t["total_s"], t["standing_s"], t["accelerating_s"], t["cruising_s"], t["decelerating_s"]) \
        == (1370, 227, 473, 280, 390)


def test_table1_plausibility_band():
    """The raw-trace rule agrees with the paper's Table 1 to +-20 % in the
    moving phases; standing cannot (the trace has 241 stationary seconds, the
    paper 189 -- it must have used a processed trace)."""
    t = _udds_times(PhaseThresholds())
    for k in ("driving_s", "accelerating_s", "cruising_s", "decelerating_s"):
        assert t[k] == pytest.approx(PAPER_TABLE1[k], rel=0.20), k
    assert t["standing_s"] - PAPER_TABLE1["standing_s"] == 52
    # a smoothed rule (fit, not evidence) comes much closer
    s = _udds_times(PhaseThresholds(v_stand_m_s=0.5, a_cruise_m_s2=0.08, smoothing_window_s=9))
    for k in ("standing_s", "accelerating_s", "cruising_s", "decelerating_s"):
        assert s[k] == pytest.approx(PAPER_TABLE1[k], rel=0.05), k


@pytest.mark.parametrize("rule, table", [
    # the raw 1 Hz trace (reference notes section 10): 52 s more standing than the paper
    ("raw", (241, 447, 295, 386)),
    # 9-s centred moving average, standing below 0.5 m/s, |a| > 0.08 m/s^2: Table 1 within 8 s per phase
    ("paper-table1", (190, 498, 253, 428)),
])
def test_which_rule_gives_which_table(rule, table):
    t = _udds_times(phase_rule(rule))
    got = (t["standing_s"], t["accelerating_s"], t["cruising_s"], t["decelerating_s"])
    assert got == table and t["total_s"] == 1369
    paper = tuple(PAPER_TABLE1[k] for k in ("standing_s", "accelerating_s", "cruising_s", "decelerating_s"))
    worst = max(abs(a - b) for a, b in zip(got, paper))
    assert (worst <= 10) == (rule == "paper-table1")


def test_named_rule_overrides():
    r = phase_rule("paper-table1", a_cruise_m_s2=0.1)
    assert r.smoothing_window_s == 9.0 and r.a_cruise_m_s2 == 0.1 and "modified" in r.name
    assert phase_rule("raw") == PHASE_RULES["raw"] and "rule set 'raw'" in phase_rule("raw").describe()["rule"]
    with pytest.raises(ConfigError, match="paper-table1"):
        phase_rule("paper")


def test_current_statistics_by_hand():
    i = np.array([-2.0, 1.0, 0.0, -4.0])
    d = np.array([1.0, 2.0, 1.0, 0.5])
    v = np.array([3.0, 3.5, 3.2, 2.9])
    s = current_statistics(i, d, v)
    assert s["rms_current_A"] == pytest.approx(np.sqrt((4 + 2 + 0 + 8) / 4.5))
    assert s["mean_current_A"] == pytest.approx((-2 + 2 - 2) / 4.5)
    assert s["charge_throughput_Ah"] == pytest.approx((2 + 2 + 2) / 3600)
    assert s["charge_Ah"] == pytest.approx(2 / 3600)
    assert s["discharge_Ah"] == pytest.approx(4 / 3600)
    assert s["peak_discharge_current_A"] == 4.0 and s["peak_charge_current_A"] == 1.0
    assert s["charge_energy_Wh"] == pytest.approx(7 / 3600)
    assert s["discharge_energy_Wh"] == pytest.approx((6 + 5.8) / 3600)
    assert (s["charging_s"], s["discharging_s"], s["zero_current_s"]) == (2.0, 1.5, 1.0)


def test_histogram_time_weighted():
    i = np.array([-10.0, -10.0, 5.0, 5.0])
    d = np.array([1.0, 1.0, 1.0, 7.0])
    h = current_histogram(i, d, bins=np.array([-15, -5, 0, 10]))
    np.testing.assert_allclose(h["probability"], [0.2, 0.0, 0.8])
    h2 = current_histogram(np.random.default_rng(1).normal(size=500), np.ones(500), bins=17)
    assert sum(h2["probability"]) == pytest.approx(1.0)
    assert len(h2["bin_edges_A"]) == 18


def test_scaling():
    assert battery_size_factor(n_parallel=2) == 0.5
    assert battery_size_factor(n_parallel=2, from_capacity_Ah=50, to_capacity_Ah=3) == pytest.approx(0.03)
    np.testing.assert_allclose(scale_current([10.0, -20.0], n_parallel=4), [2.5, -5.0])
    with pytest.raises(ConfigError):
        battery_size_factor(from_capacity_Ah=50)
    with pytest.raises(ConfigError):
        battery_size_factor(n_parallel=0)


def test_threshold_validation():
    with pytest.raises(ConfigError, match="a_cruise"):
        PhaseThresholds(a_cruise_m_s2=-1)
    with pytest.raises(ConfigError, match="difference"):
        PhaseThresholds(difference="backward")
    d = PhaseThresholds().describe()
    assert d["a_cruise_m_s2"] == 0.1 and "no smoothing" in d["rule"]


def test_profile_statistics_per_cell_and_pack():
    c = load_cycle("udds")
    n = c.time_s.size - 1
    rng = np.random.default_rng(0)
    i_pack = rng.normal(-20, 15, n)
    prof = pd.DataFrame({"time_s": c.time_s[:-1], "duration_s": np.diff(c.time_s),
                         "speed_start_m_s": c.speed_m_s[:-1], "speed_end_m_s": c.speed_m_s[1:],
                         "pack_current_A": i_pack, "cell_current_A": i_pack / 2,
                         "pack_voltage_V": np.full(n, 300.0), "cell_voltage_V": np.full(n, 3.0)})
    t, v = trace_from_profile(prof)
    np.testing.assert_array_equal(v, c.speed_m_s)
    s = profile_statistics(prof, n_parallel=2, cell_capacity_Ah=50)
    assert s["standing_s"] == 241 and s["total_s"] == 1369
    assert s["braking_s"] == float((i_pack > 0).sum())
    assert s["cell"]["rms_current_A"] == pytest.approx(s["pack"]["rms_current_A"] / 2)
    assert s["cell"]["charge_throughput_Ah"] == pytest.approx(s["charge_throughput_Ah"] / 2)
    np.testing.assert_allclose(s["cell"]["histogram"]["probability"], s["histogram"]["probability"])
    assert s["cell"]["rms_c_rate"] == pytest.approx(s["cell"]["rms_current_A"] / 50)
    assert s["pack"]["discharge_energy_Wh"] == pytest.approx(
        np.sum(np.maximum(-i_pack, 0)) * 300 / 3600)
    for key in ("total_s", "driving_s", "standing_s", "accelerating_s", "cruising_s", "decelerating_s",
                "braking_s", "histogram", "thresholds", "rms_current_A", "charge_throughput_Ah"):
        assert key in s
