"""Schedules: bad input refused with a clear message and nothing written;
the exported test run on fitted ECMs (the synthetic reference cell, the
bundled example cell, PyBaMM) stays inside the voltage limits and delivers
the throughput the export report states; the procedure-synthesis fixes."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cyclerkit.cell import synthetic as sy
from cyclerkit.cell import CellModel
from cyclerkit.errors import ConfigError, DataError
from cyclerkit.schedules.emulate import run_schedule
from cyclerkit.schedules.export import TARGETS, build, export
from cyclerkit.schedules.limits import rating_from
from cyclerkit.schedules.model import Profile, Schedule, Step, validate
from cyclerkit.schedules.plan import TestPlan, build_schedule, load_test
from cyclerkit.schedules.sources import Drive, read_procedure_json

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "cyclerkit/data/cells/paper_lfp_50ah.json"


def _rating(cell, i_chg, i_dis, **kw):
    return rating_from({"capacity_Ah": cell.capacity_Ah, "voltage_limits_V": [cell.v_min_V, cell.v_max_V]},
                       ("t", {"max_charge_current_A": i_chg, "max_discharge_current_A": i_dis, **kw}))


def _procedure(tmp_path: Path, steps: list[dict], **extra) -> Path:
    doc = {"format": "cyclerkit.vehicle.procedure/1", "steps": steps, "soc_start": 0.8} | extra
    p = tmp_path / "procedure.json"
    p.write_text(json.dumps(doc))
    return p


def _cli(*args: str) -> int:
    from cyclerkit.cli import main
    return main(list(args))


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("steps, match", [
    ([{"index": 1, "mode": "pulse", "value": -1.0, "duration_s": 10}], "unknown step type 'pulse'"),
    ([], "empty procedure"),
    ([{"index": 1, "mode": "current", "value": float("nan"), "duration_s": 10}], "NaN"),
    ([{"index": 1, "mode": "current", "value": -1.0, "duration_s": 0}], "duration 0"),
])
def test_bad_procedures_are_refused(tmp_path, capsys, steps, match):
    src = tmp_path / "in"
    src.mkdir()
    p = _procedure(src, steps)  # json.dumps writes NaN, which json.loads reads back as nan
    out = tmp_path / "out"
    rc = _cli("export", str(p), "--to", "all", "-o", str(out), "--capacity-Ah", "3", "--v-min", "3",
              "--v-max", "4.2", "--max-current-A", "6")
    assert rc == 1
    err = capsys.readouterr().err
    assert match in err and "procedure.json" in err
    assert not out.exists() or not any(out.iterdir())


def test_missing_rating_names_what_is_missing(tmp_path, capsys):
    p = _procedure(tmp_path, [{"index": 1, "mode": "current", "value": -1.0, "duration_s": 10}])
    out = tmp_path / "out"
    assert _cli("export", str(p), "--to", "maccor", "-o", str(out), "--capacity-Ah", "3", "--v-min", "3",
                "--v-max", "4.2") == 1
    err = capsys.readouterr().err
    assert "missing cell rating" in err and "max_discharge_current_A" in err and "nothing was written" in err
    assert not out.exists() or not any(out.iterdir())


def test_current_beyond_the_rating_is_refused_with_time_and_value_or_clipped(tmp_path):
    cell = sy.reference_cell("nmc", capacity_Ah=3.0, thermal=False)
    rating = _rating(cell, 3.0, 6.0)
    vals = np.full(600, -2.0)
    vals[100:105] = -8.5
    drive = Drive([Step("profile", "drive profile", profile=Profile(np.arange(600.0), np.ones(600), vals))],
                  soc_start=0.8)
    with pytest.raises(DataError, match=r"-8\.5 A at t = 100 s .*-6 A .*5 sample"):
        export(drive, ["maccor"], tmp_path / "a", rating=rating)
    assert not any((tmp_path / "a").iterdir()) if (tmp_path / "a").exists() else True
    res = export(drive, ["maccor", "csv"], tmp_path / "b", rating=rating, clip=True)
    assert len(res.clips) == 1 and "clipped -8.5 A to -6 A" in res.clips[0] and "5 s from t = 100 s" in res.clips[0]
    prof = next(s for s in res.schedule.steps if s.kind == "profile").profile
    assert prof.values.min() == -6.0


def test_profile_beyond_a_format_limit(tmp_path):
    cell = sy.reference_cell("nmc", capacity_Ah=3.0, thermal=False)
    rating = _rating(cell, 3.0, 6.0)
    prof = Profile(np.arange(0, 60, 0.05), np.full(1200, 0.05), np.where(np.arange(1200) % 2, -1.0, -0.5))
    drive = Drive([Step("profile", "drive profile", profile=prof)], soc_start=0.8)
    # 0.05 s segments are below the conservative FastWave minimum (0.1 s): refused, time and value named
    with pytest.raises(DataError, match=r"segment of 0.05 s at t = 0 s .*0.1 s"):
        export(drive, ["maccor"], tmp_path / "m", rating=rating)
    # a full profile has no verified BioLogic / Neware form
    for t in ("biologic", "neware"):
        with pytest.raises(DataError, match="profile"):
            export(drive, [t], tmp_path / t, rating=rating, limit_overrides={})
    # --to all skips them with the reason and writes the others
    res = export(drive, list(TARGETS), tmp_path / "all", rating=rating, strict=False, clip=True)
    assert set(res.skipped) == {"biologic", "neware"} and "maccor" in res.files
    assert any("resampled" in c for c in res.clips)
    # too many Maccor steps (3-digit step numbers): refused
    with pytest.raises(DataError, match="exceed the format's 999"):
        export(drive, ["maccor"], tmp_path / "rows", rating=rating, clip=True,
               limit_overrides={"maccor": {"max_rows": 1, "min_segment_s": 0.01}})


def test_model_validation():
    good = [Step("rest", "a", duration_s=1.0), Step("end", "end")]
    validate(Schedule("x", good))
    with pytest.raises(DataError, match="unknown step type 'zap'"):
        validate(Schedule("x", [Step("zap", "a", duration_s=1.0), Step("end", "end")]))
    with pytest.raises(DataError, match="empty procedure"):
        validate(Schedule("x", [Step("end", "end")]))
    with pytest.raises(DataError, match="NaN"):
        validate(Schedule("x", [Step("current", "a", value=float("nan"), duration_s=1.0), Step("end", "end")]))
    with pytest.raises(DataError, match="duplicate label"):
        validate(Schedule("x", [Step("rest", "a", duration_s=1.0), Step("rest", "a", duration_s=1.0),
                                Step("end", "end")]))


def test_test_toml(tmp_path):
    p = tmp_path / "test.toml"
    p.write_text('name = "range"\n[drive]\nuntil_voltage = true\n[soc]\nstart = 0.6\n'
                 '[capacity_check]\nenabled = true\n[limits]\nmax_discharge_c_rate = 2.0\n')
    plan = load_test(p)
    assert plan.until_voltage and plan.soc_start == 0.6 and plan.capacity_check
    assert plan.limits == {"max_discharge_c_rate": 2.0}
    p.write_text("[drive]\nrepeats = 3\n")
    with pytest.raises(ConfigError, match="unknown key 'drive.repeats'"):
        load_test(p)
    p.write_text("[soc]\nstart = 1.5\n")
    with pytest.raises(ConfigError, match="soc.start"):
        load_test(p)


# --------------------------------------------------------------------------- on the cell model
def _udds_like(cap: float, seconds: int = 600) -> list[Step]:
    rng = np.random.default_rng(4)
    out = []
    for k in range(seconds // 30):
        v = round(float(np.clip(rng.normal(-0.6, 0.5), -1.5, 0.6)) * cap, 4)
        out.append(Step("current" if v else "rest", f"drive {k + 1}", value=v, duration_s=30.0))
    return out


@pytest.mark.parametrize("cellname", ["reference", "example"])
def test_exported_test_stays_inside_limits_and_delivers_the_stated_throughput(tmp_path, cellname):
    if cellname == "reference":
        cell = sy.reference_cell("nmc", capacity_Ah=3.0, thermal=False)
    else:
        cell = CellModel.from_parameters(EXAMPLE)
    rating = _rating(cell, 1.0 * cell.capacity_Ah, 2.0 * cell.capacity_Ah)
    drive = Drive(_udds_like(cell.capacity_Ah), soc_start=0.9)
    res = export(drive, ["maccor", "arbin", "csv"], tmp_path, rating=rating, plan=TestPlan(repeat=3))
    # run what was WRITTEN (read back from the Maccor file), not the model in memory
    from cyclerkit.schedules.maccor import read_maccor
    sched = read_maccor(res.files["maccor"][0])
    run = run_schedule(sched, cell, soc0=0.3)
    s = sched.safety
    assert not run.safety_trips
    assert s.voltage_min_V < run.voltage_V.min() and run.voltage_V.max() <= s.voltage_max_V + 1e-9
    # drive steps are those inside the loop; 3 repetitions ran in full
    body = [st.label for st in sched.steps[[x.kind for x in sched.steps].index("loop_start") + 1:
                                            [x.kind for x in sched.steps].index("loop_end")]]
    ran = [r for r in run.runs if r.label in body]
    assert len(ran) == 3 * len(body)
    per_rep = sum(r.throughput_Ah for r in ran) / 3
    assert per_rep == pytest.approx(res.expected["drive_throughput_Ah_per_repetition"], rel=1e-6)
    # the SOC-setting discharge moved the counted charge: the drive starts at 0.9 of the cell's capacity
    soc_set = next(r for r in run.runs if r.kind == "current" and r.duration_s > 600)
    assert -soc_set.charge_Ah == pytest.approx(0.1 * cell.capacity_Ah, rel=2e-3)


def test_range_test_ends_at_the_lower_voltage_limit():
    cell = sy.reference_cell("nmc", capacity_Ah=3.0, thermal=False)
    rating = _rating(cell, 3.0, 6.0)
    sched = build(Drive([Step("current", "drive 1", value=-6.0, duration_s=60.0),
                         Step("rest", "drive 2", duration_s=60.0)], soc_start=0.5), rating,
                  TestPlan(until_voltage=True, capacity_check=True))
    run = run_schedule(sched, cell, soc0=0.5)
    ended = [r for r in run.runs if r.ended_by.startswith("voltage_V <=") and r.goto == "final rest"]
    assert len(ended) == 1
    assert not run.safety_trips
    labels = [r.label for r in run.runs]
    assert labels.index("final rest") > labels.index("drive 1") and "capacity discharge" in labels
    assert run.voltage_V.min() > sched.safety.voltage_min_V


@pytest.mark.slow
def test_exported_pybamm_experiment_runs_inside_limits(tmp_path):
    pybamm = pytest.importorskip("pybamm")
    from cyclerkit.cell.pybamm import load_parameter_values, write_pybamm as write_params
    from cyclerkit.schedules.pybamm import read_pybamm, to_experiment
    params = json.loads(EXAMPLE.read_text())
    write_params(params, tmp_path)
    cell = CellModel.from_parameters(EXAMPLE)
    rating = _rating(cell, 50.0, 100.0)
    drive = Drive(_udds_like(cell.capacity_Ah, 300), soc_start=0.8)
    plan = TestPlan(repeat=2, precondition=False, initial_rest_s=60, soc_rest_s=60, final_rest_s=60)
    res = export(drive, ["pybamm"], tmp_path, rating=rating, plan=plan)
    doc = read_pybamm(res.files["pybamm"][0])
    pv = load_parameter_values(tmp_path / "pybamm_parameters.json")
    pv.update({"Initial SoC": 0.995})
    model = pybamm.equivalent_circuit.Thevenin(options={"number of rc elements": 2})
    sol = pybamm.Simulation(model, parameter_values=pv, experiment=to_experiment(doc)).solve()
    v = sol["Voltage [V]"].entries
    assert res.schedule.safety.voltage_min_V < v.min() and v.max() < res.schedule.safety.voltage_max_V
    t = sol["Time [s]"].entries
    i = sol["Current [A]"].entries
    thr = np.trapezoid(np.abs(i), t) / 3600.0
    soc_set = 0.2 * cell.capacity_Ah
    stated = 2 * res.expected["drive_throughput_Ah_per_repetition"] + soc_set
    assert thr == pytest.approx(stated, rel=0.02)


# --------------------------------------------------------------------------- procedure-synthesis fixes
def _profile_arrays(cycle: str):
    from cyclerkit.vehicle import load_cycle, load_vehicle, simulate_drive
    cell = CellModel.from_parameters(EXAMPLE)
    return simulate_drive(load_cycle(cycle), load_vehicle("paper-ev"), cell).profile


@pytest.fixture(scope="module")
def profiles():
    return {c: _profile_arrays(c) for c in ("hwfet", "us06", "udds")}


@pytest.mark.parametrize("cycle, tau", [("hwfet", 25.0), ("us06", 38.0), ("udds", 25.0), ("us06", 10.0)])
def test_every_step_is_at_least_tau_and_within_the_peaks(profiles, cycle, tau):
    from cyclerkit.vehicle.procedure import procedure_from_profile
    df = profiles[cycle]
    proc = procedure_from_profile(df, min_pulse_s=tau)
    durs = np.array([s.duration_s for s in proc.steps])
    assert durs.min() >= tau                                     # rests too
    cur = np.array([s.current_A for s in proc.steps])
    i = df["cell_current_A"].to_numpy()
    assert cur.min() >= i.min() - 1e-9 and cur.max() <= i.max() + 1e-9
    m = proc.matching
    assert m["checks"]["within_peaks"] and m["within_tolerance"], m["errors"]
    h = m["histogram"]
    assert 0.0 <= h["total_variation"] <= 1.0 and len(h["profile"]) == len(h["procedure"]) == 20
    assert sum(h["profile"]) == pytest.approx(1.0) and sum(h["procedure"]) == pytest.approx(1.0)


def test_width_from_the_soc_window_and_stated(tmp_path):
    from cyclerkit.vehicle.matching import min_pulse_for_window
    doc = json.loads(EXAMPLE.read_text())
    for tab in doc["tables"]:
        tab["bandwidth_Hz"] = [0.2 if s >= 0.7 else 0.004 for s in tab["soc"]]
    tau, why, detail = min_pulse_for_window(doc, 0.8, 0.9, temperature_C=25.0)
    assert tau == pytest.approx(5.0) and "0.8..0.9" in why
    assert detail["median_all_s"] > tau
    tau_low, _, _ = min_pulse_for_window(doc, 0.1, 0.3)
    assert tau_low == pytest.approx(250.0)


def test_procedure_command_states_soc_limits_from_the_target_and_power_mode(tmp_path, capsys):
    from cyclerkit.commands.procedure import procedure_to_dir
    from cyclerkit.commands.simulate import simulate_to_dir
    simulate_to_dir(cell=EXAMPLE, cycle="hwfet", out_dir=tmp_path, vehicle="paper-ev", plots=False)
    prof = tmp_path / "profile.parquet"
    proc = procedure_to_dir(profile=prof, out_dir=tmp_path / "p", plots=False, capacity_Ah=5.0)
    doc = json.loads((tmp_path / "p" / "procedure.json").read_text())
    assert doc["soc_start"] == pytest.approx(0.9, abs=1e-6)
    # the 5 Ah cell's limits are not the 50 Ah LFP's: unknown without --cell / --v-min/--v-max
    assert doc["safety"]["voltage_min_V"] is None and doc["scale"]["capacity_Ah"] == 5.0
    proc = procedure_to_dir(profile=prof, out_dir=tmp_path / "q", plots=False, capacity_Ah=5.0, v_min=2.8, v_max=4.1)
    assert proc.safety["voltage_min_V"] == 2.8 and proc.safety["voltage_max_V"] == 4.1
    pw = procedure_to_dir(profile=prof, out_dir=tmp_path / "w", plots=False, cell=EXAMPLE, mode="power",
                          min_pulse_s=25)
    assert all(s.mode in ("power", "rest") for s in pw.steps)
    cc = pw.matching["current_check"]
    assert cc["available"] and abs(cc["charge_throughput_rel"]) < 0.03
    text = (tmp_path / "w" / "matching_report.txt").read_text()
    assert "constant-power" in text and "current of the power steps" in text and "starting SOC: 0.9" in text
    d = read_procedure_json(tmp_path / "w" / "procedure.json")
    assert d.mode == "power" and d.soc_start == pytest.approx(0.9, abs=1e-6)
