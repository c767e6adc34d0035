"""parameters.json is checked on load (cyclerkit/cell/validate.py): wrong types, nulls where a value is
required, unphysical values and files that are not UTF-8 JSON are ConfigErrors naming the file and the
key path; valid files (hand-written, bundled, written back by the model) load unchanged."""
from __future__ import annotations

import copy
import json
from importlib import resources

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cyclerkit.cell.model import CellModel
from cyclerkit.errors import ConfigError, CyclerkitError


def good() -> dict:
    return {
        "capacity_Ah": 3.0, "coulombic_efficiency": 0.998, "n_rc": 1,
        "tables": [
            {"temperature_C": 10.0, "soc": [0.0, 0.5, 1.0], "ocv_V": [3.0, 3.6, 4.2],
             "r0_ohm": [0.03, 0.025, 0.028], "r1_ohm": [0.01, 0.01, 0.012], "tau1_s": [20.0, 22.0, None]},
            {"temperature_C": 25.0, "soc": [0.0, 0.25, 0.5, 0.75, 1.0], "ocv_V": [3.0, 3.4, 3.6, 3.9, 4.2],
             "r0_ohm": [0.02, 0.018, 0.017, 0.018, 0.019], "r1_ohm": [0.008] * 5, "c1_F": [2500.0] * 5},
        ],
        "arrhenius": {"ea_J_per_mol": 20000.0, "t_ref_C": 25.0, "elements": {"r1": {"ea_J_per_mol": 15000.0}}},
        "thermal": {"heat_capacity_J_per_K": 45.0, "thermal_resistance_K_per_W": 9.0},
        "voltage_limits_V": [2.5, 4.2],
        "hysteresis": {"soc_scale": 0.02},
    }


def load_file(tmp_path, doc_or_bytes) -> CellModel:
    p = tmp_path / "parameters.json"
    p.write_bytes(doc_or_bytes if isinstance(doc_or_bytes, bytes) else json.dumps(doc_or_bytes).encode())
    return CellModel.from_parameters(p)


def refused(tmp_path, doc_or_bytes, *words: str) -> str:
    with pytest.raises(ConfigError) as e:
        load_file(tmp_path, doc_or_bytes)
    msg = str(e.value)
    assert str(tmp_path / "parameters.json") in msg, msg
    for w in words:
        assert w in msg, (w, msg)
    assert "\n" not in msg
    return msg


def edited(path: str, value) -> dict:
    """good() with the value at a dotted key path (``tables[1].r0_ohm[3]``) replaced."""
    d = good()
    obj, parts = d, path.replace("]", "").replace("[", ".").split(".")
    for p in parts[:-1]:
        obj = obj[int(p)] if p.isdigit() else obj[p]
    last = parts[-1]
    if value is KeyError:
        del obj[int(last) if last.isdigit() else last]
    else:
        obj[int(last) if last.isdigit() else last] = value
    return d


def test_good_documents_load(tmp_path):
    m = load_file(tmp_path, good())
    assert m.capacity_Ah == 3.0 and m.n_rc == 1 and (m.v_min_V, m.v_max_V) == (2.5, 4.2)
    bundled = resources.files("cyclerkit").joinpath("data", "cells", "paper_lfp_50ah.json")
    CellModel.from_parameters(json.loads(bundled.read_text(encoding="utf-8")))
    again = CellModel.from_parameters(json.loads(json.dumps(m.to_parameters())))
    np.testing.assert_allclose(again.lookup([0.1, 0.7], 20.0)["r0_ohm"], m.lookup([0.1, 0.7], 20.0)["r0_ohm"])


def test_bom_is_accepted(tmp_path):
    m = load_file(tmp_path, b"\xef\xbb\xbf" + json.dumps(good()).encode())
    assert m.capacity_Ah == 3.0


@pytest.mark.parametrize("data,words", [
    (json.dumps(good()).replace('"ocv_V"', '"ocv_\u00b0V"').encode("latin-1"), ["not UTF-8", "line 1"]),
    (json.dumps(good(), indent=1).encode("utf-16"), ["not UTF-8"]),
    (b"{\"capacity_Ah\": 3.0,\n \"tables\": [\xff]}", ["not UTF-8", "byte 0xff", "line 2"]),
    (b"", ["not valid JSON"]),
    (b"{\"capacity_Ah\": 3.0,", ["not valid JSON"]),
    (b"[" * 100000, ["nested too deeply"]),
    (b"[1, 2, 3]", ["expected a JSON object"]),
    (b"\"parameters\"", ["expected a JSON object"]),
], ids=["latin1", "utf16", "stray-byte", "empty", "cut", "deep", "list", "string"])
def test_unreadable_files(tmp_path, data, words):
    refused(tmp_path, data, *words)


def test_folder_and_missing_file(tmp_path):
    (tmp_path / "cell").mkdir()
    with pytest.raises(ConfigError, match="is a folder"):
        CellModel.from_parameters(tmp_path / "cell")
    with pytest.raises(ConfigError, match="not found"):
        CellModel.from_parameters(tmp_path / "nope.json")


@pytest.mark.parametrize("path,value,words", [
    ("tables[1].r0_ohm[3]", "0.018", ["tables[1].r0_ohm[3]", "expected a number", "'0.018'"]),
    ("tables[0].ocv_V[1]", True, ["tables[0].ocv_V[1]", "boolean"]),
    ("capacity_Ah", "3.0", ["capacity_Ah", "expected a number"]),
    ("capacity_Ah", None, ["capacity_Ah", "missing"]),
    ("capacity_Ah", KeyError, ["capacity_Ah", "missing"]),
    ("tables[0].temperature_C", None, ["tables[0].temperature_C", "missing"]),
    ("tables[0].soc[1]", None, ["tables[0].soc[1]", "expected a number"]),
    ("tables[0].soc", "0,0.5,1", ["tables[0].soc", "expected a list"]),
    ("tables[0].r0_ohm", 0.02, ["tables[0].r0_ohm", "expected a list"]),
    ("tables", {"25": {}}, ["tables", "expected a list"]),
    ("tables", [], ["tables", "empty"]),
    ("tables[1]", [1, 2], ["tables[1]", "expected an object"]),
    ("n_rc", 1.5, ["n_rc", "whole number"]),
    ("n_rc", "2", ["n_rc"]),
    ("voltage_limits_V", 4.2, ["voltage_limits_V", "expected a list"]),
    ("voltage_limits_V", [2.5, "4.2"], ["voltage_limits_V[1]", "expected a number"]),
    ("voltage_limits_V", [2.5, 3.0, 4.2], ["voltage_limits_V", "[v_min, v_max]"]),
    ("thermal", [45.0, 9.0], ["thermal", "expected an object"]),
    ("thermal.heat_capacity_J_per_K", "45", ["thermal.heat_capacity_J_per_K"]),
    ("arrhenius.ea_J_per_mol", "20 kJ", ["arrhenius.ea_J_per_mol"]),
    ("arrhenius.elements.r1.ea_J_per_mol", [1], ["arrhenius.elements.r1.ea_J_per_mol"]),
    ("hysteresis.soc_scale", "1%", ["hysteresis.soc_scale"]),
    ("tables[0].r1_ohm", [0.01, 0.01], ["tables[0].r1_ohm", "2 values", "'soc' has 3"]),
])
def test_wrong_types_and_nulls_name_the_key_path(tmp_path, path, value, words):
    refused(tmp_path, edited(path, value), *words)


@pytest.mark.parametrize("path,value,words", [
    ("tables[0].soc", [1.0, 0.5, 0.0], ["tables[0].soc[1]", "reversed"]),
    ("tables[1].soc", [0.0, 0.5, 0.25, 0.75, 1.0], ["tables[1].soc[2]", "not strictly ascending"]),
    ("tables[1].soc", [0.0, 0.25, 0.25, 0.75, 1.0], ["tables[1].soc[2]", "not strictly ascending"]),
    ("tables[0].soc", [0, 50, 100], ["percent"]),
    ("tables[0].soc", [-0.2, 0.5, 1.0], ["tables[0].soc[0]", "fraction 0-1"]),
    ("tables[0].ocv_V", [4.2, 3.6, 3.0], ["tables[0].ocv_V[1]", "OCV falls with SOC", "reversed"]),
    ("tables[1].ocv_V", [3.0, 3.4, 3.35, 3.9, 4.2], ["tables[1].ocv_V[2]", "50 mV lower"]),
    ("tables[0].ocv_V", [3.0, -3.6, 4.2], ["tables[0].ocv_V[1]", "> 0"]),
    ("tables[0].ocv_V", [3000.0, 3600.0, 4200.0], ["tables[0].ocv_V[0]", "<= 10"]),
    ("tables[1].r0_ohm[3]", -0.018, ["tables[1].r0_ohm[3]", "must be > 0"]),
    ("tables[1].r0_ohm[0]", 0, ["tables[1].r0_ohm[0]", "must be > 0"]),
    ("tables[0].r1_ohm[2]", -1e-3, ["tables[0].r1_ohm[2]", "must be > 0"]),
    ("tables[0].tau1_s[0]", 0.0, ["tables[0].tau1_s[0]", "must be > 0"]),
    ("tables[1].c1_F[4]", -2500.0, ["tables[1].c1_F[4]", "must be > 0"]),
    ("capacity_Ah", 0.0, ["capacity_Ah", "> 0"]),
    ("capacity_Ah", -3.0, ["capacity_Ah", "> 0"]),
    ("voltage_limits_V", [4.2, 2.5], ["voltage_limits_V", "reversed"]),
    ("voltage_limits_V", [0.0, 4.2], ["voltage_limits_V[0]", "> 0"]),
    ("coulombic_efficiency", 1.2, ["coulombic_efficiency", "<= 1"]),
    ("coulombic_efficiency", 0.0, ["coulombic_efficiency", "> 0"]),
    ("coulombic_efficiency", -0.5, ["coulombic_efficiency"]),
    ("tables[0].temperature_C", 298.15, ["tables[0].temperature_C", "kelvin"]),
    ("tables[0].temperature_C", -300.0, ["tables[0].temperature_C", ">= -100"]),
    ("arrhenius.t_ref_C", 1e6, ["arrhenius.t_ref_C"]),
    ("thermal.thermal_resistance_K_per_W", 0.0, ["thermal.thermal_resistance_K_per_W", "> 0"]),
    ("hysteresis.soc_scale", -0.01, ["hysteresis.soc_scale", ">= 0"]),
])
def test_unphysical_values_are_refused(tmp_path, path, value, words):
    refused(tmp_path, edited(path, value), *words)


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity", "1e999"])
def test_nan_and_inf_are_refused(tmp_path, literal):
    text = json.dumps(good()).replace('"capacity_Ah": 3.0', f'"capacity_Ah": {literal}')
    refused(tmp_path, text.encode(), "capacity_Ah", "finite")
    text = json.dumps(good()).replace("0.025", literal)
    refused(tmp_path, text.encode(), "tables[0].r0_ohm[1]", "finite")


def test_small_ocv_dips_are_accepted(tmp_path):
    """Noise on a flat plateau (a few mV below the running maximum) is not an error."""
    d = edited("tables[1].ocv_V", [3.30, 3.305, 3.301, 3.31, 3.32])
    d["tables"][0]["ocv_V"] = [3.30, 3.31, 3.32]
    assert load_file(tmp_path, d).ocv_V.shape == (2, 5)


def test_numpy_values_in_a_dict_are_numbers():
    d = good()
    d["capacity_Ah"] = np.float32(3.0)
    d["n_rc"] = np.int64(1)
    d["tables"][0]["r0_ohm"] = np.array([0.03, 0.025, 0.028])
    assert CellModel.from_parameters(d).capacity_Ah == 3.0


# ------------------------------------------------------------------ any single edit
_PATHS = ["capacity_Ah", "coulombic_efficiency", "n_rc", "tables", "tables[0]", "tables[1].temperature_C",
          "tables[1].soc", "tables[1].soc[2]", "tables[0].ocv_V", "tables[0].ocv_V[0]", "tables[1].r0_ohm[4]",
          "tables[0].r1_ohm", "tables[0].tau1_s[2]", "tables[1].c1_F", "arrhenius", "arrhenius.elements",
          "arrhenius.elements.r1", "thermal", "thermal.heat_capacity_J_per_K", "voltage_limits_V",
          "voltage_limits_V[0]", "hysteresis", "hysteresis.soc_scale"]
JSON_VALUES = st.recursive(st.none() | st.booleans() | st.integers(-10**6, 10**6)
                           | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=8),
                           lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=6), inner,
                                                                                       max_size=4),
                           max_leaves=12)


@settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(_PATHS), value=JSON_VALUES | st.just(KeyError))
def test_any_single_edit_loads_or_names_the_file(tmp_path_factory, path, value):
    """Whatever one value becomes, the file loads or is refused with a ConfigError naming it."""
    tmp = tmp_path_factory.mktemp("p", numbered=True)
    p = tmp / "parameters.json"
    p.write_text(json.dumps(edited(path, copy.deepcopy(value))))
    try:
        m = CellModel.from_parameters(p)
    except CyclerkitError as exc:
        assert isinstance(exc, ConfigError) and str(p) in str(exc) and "\n" not in str(exc), exc
        return
    assert m.capacity_Ah > 0 and np.all(np.isfinite(m.ocv_V)) and np.all(m.r0_ohm > 0)
