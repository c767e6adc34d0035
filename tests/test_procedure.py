"""Procedure synthesis: minimum pulse length, matching of throughput / RMS /
split, resampling, JSON output."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cyclerkit.cell import ecm
from cyclerkit.vehicle.drivecycles import load_cycle
from cyclerkit.errors import ConfigError, DataError
from cyclerkit.vehicle.phases import ACCELERATING, CRUISING, DECELERATING, STANDING, current_statistics
from cyclerkit.vehicle.procedure import (Tolerances, _quantile_levels, min_pulse_from_parameters,
                                 procedure_from_profile, resample_profile, synthesize_procedure)
from cyclerkit.vehicle.config import load_vehicle
from cyclerkit.vehicle.drive import simulate_drive

CELL_JSON = Path(__file__).resolve().parents[1] / "cyclerkit/data/cells/paper_lfp_50ah.json"


@pytest.fixture(scope="module")
def udds_profile():
    cell = ecm.CellModel.from_parameters(CELL_JSON)
    return simulate_drive(load_cycle("udds"), load_vehicle("paper-ev"), cell).profile


@pytest.mark.parametrize("tau", [10.0, 25.0, 60.0])
def test_udds_procedure_matches(udds_profile, tau):
    proc = procedure_from_profile(udds_profile, min_pulse_s=tau)
    durs = np.array([s.duration_s for s in proc.steps])
    assert (durs >= tau).all()
    assert np.allclose(durs, np.round(durs))                      # 1 s grid
    assert durs.sum() == udds_profile["duration_s"].sum()
    m = proc.matching
    assert m["within_tolerance"], m["errors"]
    ref = current_statistics(udds_profile["cell_current_A"], udds_profile["duration_s"])
    cur = np.array([s.current_A for s in proc.steps])
    got = current_statistics(cur, durs)
    assert got["charge_throughput_Ah"] == pytest.approx(ref["charge_throughput_Ah"], rel=1e-9)
    assert got["rms_current_A"] == pytest.approx(ref["rms_current_A"], rel=1e-9)
    assert got["charge_Ah"] == pytest.approx(ref["charge_Ah"], rel=1e-9)
    # cyclerkit sign: accelerating discharges, decelerating contains the charge levels
    acc = [s.current_A for s in proc.steps if s.phase == "accelerating"]
    assert acc and max(acc) < 0
    assert max(s.current_A for s in proc.steps if s.phase == "decelerating") > 0
    # fewer, longer levels for a longer tau
    assert len(proc.steps) <= 1369 / tau


def test_random_profiles_match_throughput_and_split():
    rng = np.random.default_rng(3)
    for _ in range(5):
        n = 900
        phase = rng.choice([STANDING, ACCELERATING, CRUISING, DECELERATING], size=n, p=[0.2, 0.3, 0.25, 0.25])
        cur = np.where(phase == ACCELERATING, rng.normal(-60, 20, n),
                       np.where(phase == CRUISING, rng.normal(-20, 8, n),
                                np.where(phase == DECELERATING, rng.normal(15, 15, n), -1.0)))
        d = np.ones(n)
        proc = synthesize_procedure(np.arange(n, dtype=float), d, cur, phase, min_pulse_s=25)
        e = proc.matching["errors"]
        assert abs(e["charge_throughput_rel"]) < 1e-9
        assert abs(e["charge_fraction_abs"]) < 1e-9
        assert abs(e["rms_current_rel"]) < 1e-9
        assert e["duration_rel"] == 0.0
        assert min(s.duration_s for s in proc.steps) >= 25


def test_single_level_cannot_match_rms_and_says_so():
    n = 400
    phase = np.full(n, ACCELERATING)
    cur = np.where(np.arange(n) % 2 == 0, -10.0, -30.0)
    proc = synthesize_procedure(np.arange(n, dtype=float), np.ones(n), cur, phase, min_pulse_s=25,
                                levels_per_group=1, blocks=1)
    assert len(proc.steps) == 1 and proc.steps[0].current_A == pytest.approx(-20.0)
    assert proc.matching["errors"]["rms_current_rel"] == pytest.approx(20 / np.sqrt(500) - 1)
    assert not proc.matching["checks"]["rms_current"]
    assert not proc.matching["within_tolerance"]
    ok = synthesize_procedure(np.arange(n, dtype=float), np.ones(n), cur, phase, min_pulse_s=25,
                              levels_per_group=2, blocks=1)
    assert sorted(s.current_A for s in ok.steps) == pytest.approx([-30.0, -10.0])
    assert ok.matching["within_tolerance"]


def test_quantile_levels_conserve_charge():
    rng = np.random.default_rng(0)
    i = rng.normal(-5, 3, 333)
    d = rng.uniform(0.5, 2.0, 333)
    for n in (1, 2, 3, 7):
        lv = _quantile_levels(i, d, n)
        assert np.sum(lv) * d.sum() / n == pytest.approx(np.sum(i * d), rel=1e-12)
        assert np.all(np.diff(np.abs(lv)) >= -1e-12)


def test_resample_conserves_charge():
    rng = np.random.default_rng(1)
    d = np.ones(1369)
    t = np.arange(1369.0)
    i = rng.normal(0, 10, 1369)
    for step in (1.0, 2.0, 7.0, 60.0):
        r = resample_profile(t, d, i, step)
        assert r["duration_s"].sum() == pytest.approx(1369.0)
        assert np.sum(r["current_A"] * r["duration_s"]) == pytest.approx(np.sum(i), rel=1e-12, abs=1e-9)
    np.testing.assert_allclose(resample_profile(t, d, i, 1.0)["current_A"], i, rtol=1e-12, atol=1e-12)
    r2 = resample_profile(t, d, i, 2.0)
    assert r2["current_A"].iloc[0] == pytest.approx((i[0] + i[1]) / 2)
    with pytest.raises(ConfigError):
        resample_profile(t, d, i, 0.0)


def test_min_pulse_from_bandwidth(tmp_path):
    tau, why = min_pulse_from_parameters(CELL_JSON)
    assert tau == pytest.approx(25.0)
    assert "0.04" in why
    doc = json.loads(CELL_JSON.read_text())
    for tab in doc["tables"]:
        tab["bandwidth_Hz"] = [0.02] * len(tab["soc"])
        tab["bandwidth_Hz"][0] = None
    assert min_pulse_from_parameters(doc)[0] == pytest.approx(50.0)
    for tab in doc["tables"]:
        del tab["bandwidth_Hz"]
    with pytest.raises(DataError, match="bandwidth"):
        min_pulse_from_parameters(doc)


def test_procedure_json(udds_profile, tmp_path):
    proc = procedure_from_profile(udds_profile, min_pulse_s=25)
    proc.safety = {"voltage_min_V": 2.5, "voltage_max_V": 3.65}
    proc.scale = {"capacity_Ah": 50.0}
    path = proc.write(tmp_path / "procedure.json")
    doc = json.loads(path.read_text())
    assert "CHARGES" in doc["sign_convention"]
    assert doc["total_duration_s"] == 1369.0
    st = doc["steps"]
    assert [s["index"] for s in st] == list(range(1, len(st) + 1))
    for s in st:
        assert s["mode"] in ("rest", "current") and s["unit"] == "A"
        assert s["end_conditions"]["time_s"] == s["duration_s"]
        assert s["end_conditions"]["voltage_min_V"] == 2.5
        assert s["direction"] == ("rest" if s["value"] == 0 else "charge" if s["value"] > 0 else "discharge")
    assert st[1]["start_s"] == st[0]["duration_s"]
    assert doc["matching"]["within_tolerance"] is True
    frame = proc.to_frame()
    assert len(frame) == 1369


def test_bad_inputs():
    with pytest.raises(ConfigError, match="min_pulse_s"):
        synthesize_procedure(np.arange(3.0), np.ones(3), np.ones(3), np.ones(3, int), min_pulse_s=0)
    with pytest.raises(DataError, match="shorter"):
        synthesize_procedure(np.arange(10.0), np.ones(10), np.ones(10), np.ones(10, int), min_pulse_s=25)


def test_tolerances_are_applied():
    n = 400
    phase = np.full(n, ACCELERATING)
    cur = np.where(np.arange(n) % 2 == 0, -10.0, -30.0)
    loose = synthesize_procedure(np.arange(n, dtype=float), np.ones(n), cur, phase, levels_per_group=1,
                                 blocks=1, tolerances=Tolerances(rms_rel=0.2))
    assert loose.matching["within_tolerance"]


def test_discharge_only_profile_writes_valid_json(tmp_path):
    n = 300
    phase = np.where(np.arange(n) < 100, STANDING, np.where(np.arange(n) < 200, ACCELERATING, CRUISING))
    cur = np.where(phase == STANDING, 0.0, np.where(phase == ACCELERATING, -40.0, -10.0))
    proc = synthesize_procedure(np.arange(n, dtype=float), np.ones(n), cur, phase)
    assert all(s.current_A <= 0 for s in proc.steps)
    assert proc.matching["errors"]["charge_Ah_rel"] == 0.0
    doc = json.loads(proc.write(tmp_path / "p.json").read_text())
    assert doc["matching"]["within_tolerance"] is True
    assert sum(s["duration_s"] for s in doc["steps"] if s["mode"] == "rest") == 100


def test_profile_without_speed_is_a_clear_error(udds_profile):
    with pytest.raises(DataError, match="speed_start_m_s"):
        procedure_from_profile(udds_profile.drop(columns=["speed_start_m_s"]))
    with pytest.raises(DataError, match="no column 'x_A'"):
        procedure_from_profile(udds_profile, current_column="x_A")
