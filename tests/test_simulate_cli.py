"""``cyclerkit simulate`` and ``cyclerkit procedure`` end to end."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cyclerkit.cli import main
from cyclerkit.commands.simulate import simulate_to_dir
from cyclerkit.vehicle.profile import read_profile_parquet

CELL_JSON = Path(__file__).resolve().parents[1] / "cyclerkit/data/cells/paper_lfp_50ah.json"

STATS_KEYS = ("total_s", "driving_s", "standing_s", "accelerating_s", "cruising_s", "decelerating_s",
              "braking_s", "histogram", "thresholds", "rms_current_A", "charge_throughput_Ah", "limits")
PROFILE_COLS = ("time_s", "speed_m_s", "tractive_force_N", "motor_torque_Nm", "motor_speed_rpm",
                "battery_power_W", "pack_current_A", "cell_current_A", "pack_voltage_V", "cell_voltage_V",
                "soc", "temperature_C")


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    rc = main(["simulate", "--cell", str(CELL_JSON), "--cycle", "udds", "--vehicle", "paper-ev",
               "--out", str(out)])
    assert rc == 0
    return out


def test_simulate_outputs(sim_dir, capsys):
    stats = json.loads((sim_dir / "stats.json").read_text())
    for k in STATS_KEYS:
        assert k in stats, k
    assert (stats["total_s"], stats["standing_s"], stats["accelerating_s"], stats["cruising_s"],
            stats["decelerating_s"]) == (1369, 241, 447, 295, 386)
    assert stats["thresholds"]["a_cruise_m_s2"] == 0.1
    assert sum(stats["histogram"]["probability"]) == pytest.approx(1.0)
    df, meta = read_profile_parquet(sim_dir / "profile.parquet")
    for c in PROFILE_COLS:
        assert c in df, c
    assert len(df) == 1369
    assert meta["n_series"] == 92 and meta["cell_capacity_Ah"] == 50.0
    d = df["duration_s"].to_numpy()
    assert stats["rms_current_A"] == pytest.approx(np.sqrt(np.sum(df["pack_current_A"] ** 2 * d) / d.sum()))
    assert stats["braking_s"] == float(d[df["pack_current_A"] > 0].sum())
    for png in ("overview.png", "motor_map.png", "current_histogram.png"):
        assert (sim_dir / png).stat().st_size > 10_000


def test_procedure_command(sim_dir, tmp_path, capsys):
    rc = main(["procedure", "--profile", str(sim_dir / "profile.parquet"), "--out", str(tmp_path),
               "--min-pulse-s", "30", "--resample-s", "5", "--no-plots"])
    assert rc == 0
    doc = json.loads((tmp_path / "procedure.json").read_text())
    assert doc["min_pulse_s"] == 30
    assert all(s["duration_s"] >= 30 for s in doc["steps"])
    assert doc["matching"]["within_tolerance"]
    assert doc["safety"]["voltage_min_V"] == 2.5 and doc["safety"]["voltage_max_V"] == 3.65
    assert "within tolerance: yes" in (tmp_path / "matching_report.txt").read_text()
    prof = pd.read_csv(tmp_path / "current_profile.csv", comment="#")
    assert prof["duration_s"].sum() == pytest.approx(1369)
    df, _ = read_profile_parquet(sim_dir / "profile.parquet")
    assert np.sum(prof["current_A"] * prof["duration_s"]) == pytest.approx(
        np.sum(df["cell_current_A"] * df["duration_s"]), rel=1e-5)
    # tau from the cell's bandwidth when not given: 1/0.04 Hz
    rc = main(["procedure", "--profile", str(sim_dir / "profile.parquet"), "--out", str(tmp_path / "b"),
               "--no-plots", "--capacity-Ah", "5", "--cell", str(CELL_JSON)])
    assert rc == 0
    doc2 = json.loads((tmp_path / "b" / "procedure.json").read_text())
    assert doc2["min_pulse_s"] == 25
    assert doc2["scale"]["battery_size_factor"] == pytest.approx(0.1)
    assert doc2["matching"]["profile"]["rms_current_A"] == pytest.approx(
        doc["matching"]["profile"]["rms_current_A"] / 10, rel=1e-9)


def test_repeat_and_python_api(tmp_path):
    res, stats = simulate_to_dir(cell=CELL_JSON, cycle="udds", out_dir=tmp_path, repeat=2, plots=False,
                                 vehicle="leaf", target_capacity_Ah=5.0)
    assert stats["total_s"] == 2 * 1369 and stats["standing_s"] == 2 * 241
    assert res.config.pack.n_parallel == 2
    assert stats["cell"]["rms_current_A"] == pytest.approx(stats["pack"]["rms_current_A"] / 2)
    # 50 Ah cell -> 5 Ah cell at the same C-rate
    tc = stats["target_cell"]
    assert tc["rms_current_A"] == pytest.approx(stats["cell"]["rms_current_A"] / 10)
    assert tc["rms_c_rate"] == pytest.approx(stats["cell"]["rms_c_rate"])
    assert tc["battery_size_factor_from_pack"] == pytest.approx(0.05)


def test_bad_cycle_file_reports_line(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,speed_kmh\n0,0\n1,10\n2,-3\n3,0\n")
    rc = main(["simulate", "--cycle", str(bad), "--out", str(tmp_path / "o")])
    assert rc == 1
    err = capsys.readouterr().err
    assert "line 4" in err and "speed_kmh" in err and "negative" in err


def test_bad_vehicle_file_reports_field(tmp_path, capsys):
    src = Path(__file__).resolve().parents[1] / "cyclerkit/data/vehicles/paper-ev.toml"
    v = tmp_path / "v.toml"
    shutil.copy(src, v)
    v.write_text(v.read_text().replace("mass_kg = 1300.0", "mass_kg = -1300.0"))
    rc = main(["simulate", "--cycle", "udds", "--vehicle", str(v), "--out", str(tmp_path / "o")])
    assert rc == 1
    err = capsys.readouterr().err
    assert "mass_kg" in err and "[vehicle]" in err


def test_missing_profile(tmp_path, capsys):
    rc = main(["procedure", "--profile", str(tmp_path / "none.parquet"), "--out", str(tmp_path)])
    assert rc == 1
    assert "none.parquet" in capsys.readouterr().err
