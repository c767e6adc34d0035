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


def _stats(out: Path) -> dict:
    return json.loads((out / "stats.json").read_text())


def test_pack_layout_and_sizing_options(tmp_path, capsys):
    assert main(["simulate", "--cycle", "udds", "--vehicle", "leaf", "--pack", "96s3p", "--no-plots",
                 "-o", str(tmp_path / "a")]) == 0
    s = _stats(tmp_path / "a")
    assert s["battery_pack"]["layout"] == "96s3p" and s["vehicle"]["pack"]["n_parallel"] == 3
    assert main(["simulate", "--cycle", "udds", "--pack-kWh", "24", "--pack-V", "300", "--no-plots",
                 "-o", str(tmp_path / "b")]) == 0
    s = _stats(tmp_path / "b")
    v_cell = s["battery_pack"]["nominal_voltage_V"] / s["vehicle"]["pack"]["n_series"]
    assert s["vehicle"]["pack"]["n_series"] == round(300 / v_cell)
    # whole strings: the energy is the target to within half a string
    string_kWh = s["battery_pack"]["energy_kWh"] / s["vehicle"]["pack"]["n_parallel"]
    assert abs(s["battery_pack"]["energy_kWh"] - 24) <= 0.5 * string_kWh and "rule" in s["battery_pack"]["sizing"]
    for bad in (["--pack", "96x2"], ["--pack", "96s2p", "--n-series", "90"], ["--pack-kWh", "24"],
                ["--soc-min", "0.8", "--soc-max", "0.5"], ["--aux-W", "lots"], ["--aux-W=20:300,10:500"],
                ["--interconnect-ohm", "-1"], ["--soc0", "0.95", "--soc-max", "0.9"],
                ["--soc0", "0.05", "--soc-min", "0.1"]):
        try:
            rc = main(["simulate", "--cycle", "udds", "--no-plots", "-o", str(tmp_path / "x"), *bad])
        except SystemExit as exc:        # argparse's own refusal
            rc = exc.code
        assert rc == 2, bad
        assert "Traceback" not in capsys.readouterr().err
        assert not (tmp_path / "x").exists()


def test_soc_window_aux_and_power_columns(tmp_path, capsys):
    out = tmp_path / "w"
    assert main(["simulate", "--cycle", "udds", "--repeat", "6", "--soc-min", "0.4", "--soc-max", "0.8",
                 "--ambient-C", "-5", "--aux-W=-10:3000,0:1500,20:300", "--interconnect-ohm", "0.0001",
                 "--no-plots", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    s = _stats(out)
    assert s["soc_start"] == 0.8 and s["soc_end"] >= 0.4 - 1e-12
    assert s["trip"]["range_end"] in ("soc_min", "lower voltage limit") and "range:" in text
    df, meta = read_profile_parquet(out / "profile.parquet")
    np.testing.assert_allclose(df["accessory_power_W"][df["driven"]], 2250.0)
    ns, npar = meta["n_series"], meta["n_parallel"]
    np.testing.assert_allclose(df["cell_power_W"] * ns * npar, df["pack_power_W"], rtol=1e-12)
    np.testing.assert_allclose(df["pack_power_W"], df["pack_current_A"] * df["pack_voltage_V"], rtol=1e-9, atol=1e-6)
    assert meta["power_columns"]["cell"] == "cell_power_W" and meta["soc_window"] == [0.4, 0.8]
    assert s["vehicle"]["pack"]["interconnect_resistance_ohm"] == 0.0001
    # Wh/km over the distance driven, not the cycle's
    assert s["consumption_Wh_per_km"] == pytest.approx(s["energy_Wh"]["battery_net_discharge_Wh"]
                                                       / s["trip"]["distance_driven_km"])


def test_phase_rule_option_and_thermal_source(tmp_path, capsys):
    out = tmp_path / "p"
    assert main(["simulate", "--cycle", "udds", "--phase-rule", "paper-table1", "--no-plots", "-o", str(out)]) == 0
    s = _stats(out)
    assert (s["standing_s"], s["accelerating_s"], s["cruising_s"], s["decelerating_s"]) == (190, 498, 253, 428)
    assert "paper-table1" in s["thresholds"]["rule"]
    # the bundled cell has fitted thermal parameters; an override of one threshold is named as such
    assert s["cell_model"]["thermal"]["source"] == "cell fit"
    assert main(["simulate", "--cycle", "udds", "--phase-rule", "paper-table1", "--v-stand", "0", "--no-plots",
                 "-o", str(tmp_path / "q")]) == 0
    assert "modified" in _stats(tmp_path / "q")["thresholds"]["name"]
    capsys.readouterr()


def test_soc0_above_the_files_window_raises_its_top(tmp_path, capsys):
    """Issue 11's example: --soc0 1.0 with the leaf (soc_max 0.95) starts full."""
    assert main(["simulate", "--cycle", "us06", "--vehicle", "leaf", "--soc0", "1.0", "--no-plots",
                 "-o", str(tmp_path / "f")]) == 0
    s = _stats(tmp_path / "f")
    assert s["soc_start"] == 1.0 and s["vehicle"]["pack"]["soc_max"] == 1.0
    df, _ = read_profile_parquet(tmp_path / "f" / "profile.parquet")
    assert df["soc"].max() <= 1.0 + 1e-9
    assert "soc_max raised" in capsys.readouterr().err
