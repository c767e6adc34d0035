"""Every error a user can cause through the Python API is a CyclerkitError subclass whose message says
what was wrong (docs/errors.md): bad files, bad values and arguments of the wrong kind, for cyclerkit.read,
characterise, CellModel.from_parameters, load_vehicle, load_cycle, simulate_drive,
procedure_from_profile and the schedule exporters."""
from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pandas as pd
import pytest

import cyclerkit as ck
from cyclerkit.errors import ConfigError, CyclerkitError, DataError, OutputError, ParseError, UsageError
from conftest import SAMPLE_DATA

ARBIN = SAMPLE_DATA / "exports" / "sample_data_arbin.csv"
CELL = resources.files("cyclerkit").joinpath("data", "cells", "paper_lfp_50ah.json")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("api")
    (d / "bad.bin").write_bytes(bytes(range(256)) * 4)
    (d / "latin.toml").write_bytes('name = "\xe9"\n'.encode("latin-1"))
    (d / "cycle.csv").write_text("time_s,speed_kmh\n0,0\n1,abc\n")
    (d / "folder").mkdir()
    (d / "afile").write_text("x")
    return d


@pytest.fixture(scope="module")
def drive():
    cyc, veh = ck.load_cycle("udds"), ck.load_vehicle()
    model = ck.CellModel.from_parameters(CELL)
    return cyc, veh, model, ck.simulate_drive(cyc, veh, model).profile


def _cases(files, drive):
    cyc, veh, model, prof = drive
    from cyclerkit.schedules.export import export
    from cyclerkit.schedules.limits import CellRating
    from cyclerkit.schedules.sources import Drive
    from cyclerkit.schedules.model import Step
    rating = CellRating(capacity_Ah=50, voltage_min_V=2.5, voltage_max_V=3.65, max_charge_current_A=100,
                        max_discharge_current_A=100)
    good = Drive([Step("current", "drive 1", value=-10.0, duration_s=30.0)], capacity_Ah=50)
    f = files
    return {
        "read missing": (lambda: ck.read(f / "nope.csv"), ParseError, "nope.csv"),
        "read folder": (lambda: ck.read(f / "folder"), ParseError, "folder"),
        "read None": (lambda: ck.read(None), UsageError, "file path"),
        "read binary as arbin": (lambda: ck.read(f / "bad.bin", format="arbin_csv"), ParseError, "bad.bin"),
        "characterise nothing": (lambda: ck.characterise([]), DataError, "no input"),
        "characterise missing": (lambda: ck.characterise([f / "nope.csv"]), ParseError, "nope.csv"),
        "characterise int": (lambda: ck.characterise(5), DataError, "expected a path"),
        "characterise temperature word": (lambda: ck.characterise([ARBIN], temperatures_C="abc"), DataError,
                                          "temperature"),
        "characterise temperature nan": (lambda: ck.characterise([ARBIN], temperatures_C=float("nan")), DataError,
                                         "temperature"),
        "characterise soc0": (lambda: ck.characterise([ARBIN], soc0=2.0), DataError, "soc0"),
        "characterise soc grid": (lambda: ck.characterise([ARBIN], soc_grid=[0.5, 2.0]), DataError, "soc_grid"),
        "characterise capacity": (lambda: ck.characterise([ARBIN], capacity_Ah=float("inf")), DataError,
                                  "capacity_Ah"),
        "characterise n_rc": (lambda: ck.characterise([ARBIN], n_rc=7), DataError, "n_rc"),
        "characterise twice": (lambda: ck.characterise([ARBIN, ARBIN], temperatures_C=[25, 40]), DataError,
                               "same data"),
        "cell folder": (lambda: ck.CellModel.from_parameters(f / "folder"), ConfigError, "folder"),
        "cell list": (lambda: ck.CellModel.from_parameters([1, 2]), ConfigError, "JSON object"),
        "cell binary": (lambda: ck.CellModel.from_parameters(f / "bad.bin"), ConfigError, "UTF-8"),
        "vehicle missing": (lambda: ck.load_vehicle(f / "nope.toml"), ConfigError, "nope.toml"),
        "vehicle latin-1": (lambda: ck.load_vehicle(f / "latin.toml"), ConfigError, "UTF-8"),
        "vehicle binary": (lambda: ck.load_vehicle(f / "bad.bin"), ConfigError, "bad.bin"),
        "cycle missing": (lambda: ck.load_cycle("no_such_cycle"), ParseError, "no_such_cycle"),
        "cycle bad value": (lambda: ck.load_cycle(f / "cycle.csv"), ParseError, "line 3"),
        "cycle binary": (lambda: ck.load_cycle(f / "bad.bin"), ParseError, "bad.bin"),
        "cycle repeat 0": (lambda: ck.load_cycle("udds", repeat=0), ConfigError, "repeat"),
        "cycle repeat word": (lambda: ck.load_cycle("udds", repeat="2"), ConfigError, "repeat"),
        "drive soc0 2": (lambda: ck.simulate_drive(cyc, veh, model, soc0=2), ConfigError, "soc0"),
        "drive soc0 -0.5": (lambda: ck.simulate_drive(cyc, veh, model, soc0=-0.5), ConfigError, "soc0"),
        "drive soc0 nan": (lambda: ck.simulate_drive(cyc, veh, model, soc0=float("nan")), ConfigError, "soc0"),
        "drive ambient word": (lambda: ck.simulate_drive(cyc, veh, model, ambient_C="x"), ConfigError, "ambient"),
        "drive cell missing": (lambda: ck.simulate_drive(cyc, veh, f / "nope.json"), ConfigError, "nope.json"),
        "drive cycle None": (lambda: ck.simulate_drive(None, veh, model), ConfigError, "DriveCycle"),
        "drive vehicle name": (lambda: ck.simulate_drive(cyc, "paper-ev", model), ConfigError, "VehicleConfig"),
        "procedure empty": (lambda: ck.procedure_from_profile(pd.DataFrame()), DataError, "cell_current_A"),
        "procedure NaN": (lambda: ck.procedure_from_profile(prof.assign(cell_current_A=np.nan)), DataError, "NaN"),
        "procedure inf": (lambda: ck.procedure_from_profile(prof.assign(duration_s=np.inf)), DataError,
                          "duration_s"),
        "procedure path": (lambda: ck.procedure_from_profile("profile.parquet"), DataError, "DataFrame"),
        "procedure min pulse": (lambda: ck.procedure_from_profile(prof, min_pulse_s=0), ConfigError, "min_pulse_s"),
        "export target": (lambda: export(good, ["excel"], f / "o1", rating=rating), ConfigError, "excel"),
        "export into a file": (lambda: export(good, ["maccor"], f / "afile", rating=rating), OutputError, "afile"),
        "export no rating": (lambda: export(good, ["maccor"], f / "o2", rating=CellRating()), DataError, "rating"),
        "export NaN step": (lambda: export(Drive([Step("current", "d", value=float("nan"), duration_s=3.0)]),
                                           ["maccor"], f / "o3", rating=rating), DataError, "NaN"),
        "export over the rating": (lambda: export(Drive([Step("current", "d", value=-500.0, duration_s=3.0)]),
                                                  ["maccor"], f / "o4", rating=rating), DataError, "rating"),
    }


CASE_NAMES = ["read missing", "read folder", "read None", "read binary as arbin", "characterise nothing",
              "characterise missing", "characterise int", "characterise temperature word",
              "characterise temperature nan", "characterise soc0", "characterise soc grid", "characterise capacity",
              "characterise n_rc", "characterise twice", "cell folder", "cell list", "cell binary",
              "vehicle missing", "vehicle latin-1", "vehicle binary", "cycle missing", "cycle bad value",
              "cycle binary", "cycle repeat 0", "cycle repeat word", "drive soc0 2", "drive soc0 -0.5",
              "drive soc0 nan", "drive ambient word", "drive cell missing", "drive cycle None", "drive vehicle name",
              "procedure empty", "procedure NaN", "procedure inf", "procedure path", "procedure min pulse",
              "export target", "export into a file", "export no rating", "export NaN step", "export over the rating"]


@pytest.mark.parametrize("name", CASE_NAMES)
def test_api_errors_are_cyclerkit_errors(files, drive, name):
    fn, cls, words = _cases(files, drive)[name]
    with pytest.raises(CyclerkitError) as e:
        fn()
    assert isinstance(e.value, cls), (type(e.value), e.value)
    assert words in str(e.value), str(e.value)
    assert not (files / "o1").exists(), "a refused export created its folder"


def test_case_list_is_complete(files, drive):
    assert sorted(_cases(files, drive)) == sorted(CASE_NAMES)


def test_procedure_json_of_the_wrong_shape(tmp_path):
    from cyclerkit.schedules.sources import PROCEDURE_FORMAT, read_procedure_json
    step = {"mode": "current", "value": 1.0, "duration_s": 5.0}
    for k, doc in enumerate([[1, 2], {"format": PROCEDURE_FORMAT, "steps": [5]},
                             {"format": PROCEDURE_FORMAT, "steps": {"a": 1}},
                             {"format": PROCEDURE_FORMAT, "steps": [step], "safety": {"voltage_min_V": "x",
                                                                                      "voltage_max_V": 3}},
                             {"format": PROCEDURE_FORMAT, "steps": [step], "safety": [1]},
                             {"format": PROCEDURE_FORMAT, "steps": [step], "matching": {"procedure": {"rms_current_A": "x"}}},
                             {"format": PROCEDURE_FORMAT, "steps": [step], "soc_start": 2.0},
                             {"format": PROCEDURE_FORMAT, "steps": [dict(step, value=True)]}]):
        p = tmp_path / f"p{k}.json"
        p.write_text(json.dumps(doc))
        with pytest.raises(DataError, match=f"p{k}.json"):
            read_procedure_json(p)
    p = tmp_path / "ok.json"
    p.write_text(json.dumps({"format": PROCEDURE_FORMAT, "steps": [step], "soc_start": 0.4,
                             "safety": {"voltage_min_V": 2.5, "voltage_max_V": 3.65}}))
    d = read_procedure_json(p)
    assert d.soc_start == 0.4 and d.voltage_limits_V == (2.5, 3.65) and d.steps[0].value == 1.0
