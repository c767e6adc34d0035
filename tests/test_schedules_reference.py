"""Schedules against the real reference files (shared/data/schedules_reference):
same element names and order, padded enumerations, INI sections and keys,
Modulo Bat rows; the readers read the real files and the written ones alike;
BEEP (optional) reads every .000 cyclerkit writes with the same steps."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from cyclerkit.errors import ParseError
from cyclerkit.schedules.arbin import LIMIT_KEYS, STEP_KEYS_7, STEP_KEYS_8, parse_ini, read_arbin, write_arbin
from cyclerkit.schedules.biologic import ROWS, read_biologic, read_table, write_biologic
from cyclerkit.schedules.limits import rating_from
from cyclerkit.schedules.maccor import CHILD_ORDER, read_maccor, write_maccor, xml_structure
from cyclerkit.schedules.maccor_waveform import read_mwf
from cyclerkit.schedules.model import Profile, Step, describe
from cyclerkit.schedules.plan import TestPlan, build_schedule
from cyclerkit.schedules.sources import detect_schedule, read_schedule

from conftest import shared_file

REF = ("schedules_reference",)
MACCOR = ["EXP.000", "diagnosticV5.000", "drivingV1.000", "goto_end_example.000", "xTESLADIAG_000004_CH69.000"]
RATING = rating_from({"capacity_Ah": 3.0, "voltage_limits_V": [2.7, 4.2]},
                     ("t", {"max_charge_current_A": 6.0, "max_discharge_current_A": 9.0, "thermocouple": 1,
                            "temperature_max_C": 55.0}))


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    drive = [Step("rest", "drive 1", duration_s=30.0), Step("current", "drive 2", value=-6.5, duration_s=25.0),
             Step("current", "drive 3", value=2.5, duration_s=25.0)]
    prof = Profile(np.arange(100.0), np.ones(100), np.round(np.sin(np.arange(100) / 7) * 4, 3))
    sched = build_schedule(TestPlan(repeat=3, capacity_check=True), RATING, drive, soc_start=0.7)
    psched = build_schedule(TestPlan(repeat=2), RATING, [Step("profile", "drive profile", profile=prof)], soc_start=0.9)
    files = {"maccor": write_maccor(sched, out, name="pulse"), "maccor_profile": write_maccor(psched, out, name="prof"),
             "sdu": write_arbin(sched, out, name="pulse", dialect="sdu"),
             "sdx": write_arbin(sched, out, name="pulse", dialect="sdx"),
             "biologic": write_biologic(sched, out, name="pulse")}
    return sched, files


def _enums(path: Path) -> dict[str, set[str]]:
    root = ET.parse(path).getroot()
    out: dict[str, set[str]] = {"StepType": set(), "StepMode": set(), "EndType": set(), "Oper": set(),
                                "ReportType": set()}
    for ts in root.find("ProcSteps"):
        out["StepType"].add(ts.findtext("StepType"))
        out["StepMode"].add(ts.findtext("StepMode"))
        for e in ts.iter("EndEntry"):
            out["EndType"].add(e.findtext("EndType"))
            out["Oper"].add(e.findtext("Oper"))
            assert [c.tag for c in e][:5] == ["EndType", "SpecialType", "Oper", "Step", "Value"]
            assert e.findtext("SpecialType") == " "
            assert len(e.findtext("Step")) == 3 and e.findtext("Step").isdigit()
        for r in ts.iter("ReportEntry"):
            out["ReportType"].add(r.findtext("ReportType"))
    return out


def test_maccor_structure_matches_the_real_files(written):
    sched, files = written
    ref_enums: dict[str, set[str]] = {}
    for name in MACCOR:
        p = shared_file(*REF, "maccor", name)
        assert set(xml_structure(p)) == {CHILD_ORDER}
        for k, v in _enums(p).items():
            ref_enums.setdefault(k, set()).update(v)
        head = ET.parse(p).getroot().find("header")
        assert [c.tag for c in head] == ["BuildTestVersion", "FileFormatVersion", "ProcDesc"]
    for key in ("maccor", "maccor_profile"):
        path = files[key][0]
        assert set(xml_structure(path)) == {CHILD_ORDER}
        mine = _enums(path)
        # every padded enumeration written is one Maccor's own files use, byte for byte
        for k in ("StepType", "StepMode", "Oper", "ReportType"):
            assert mine[k] <= ref_enums[k], (k, mine[k] - ref_enums[k])
        assert mine["EndType"] - ref_enums["EndType"] <= {"Themocpl"}  # documented, not in these five files
        text = path.read_text()
        assert text.splitlines()[1] == '<?maccor-application progid="Maccor Procedure File"?>'
        assert "<Limits/>" in text and "<Reports/>" in text
        head = ET.parse(path).getroot().find("header")
        ref_head = ET.parse(shared_file(*REF, "maccor", "goto_end_example.000")).getroot().find("header")
        assert ET.tostring(head.find("BuildTestVersion")) == ET.tostring(ref_head.find("BuildTestVersion"))


def test_maccor_reader_reads_real_and_written_files(written):
    for name in MACCOR:
        s = read_maccor(shared_file(*REF, "maccor", name))
        raw = ET.parse(shared_file(*REF, "maccor", name)).getroot().find("ProcSteps")
        assert len(s.steps) == len(raw)
        assert [st.kind == "end" for st in s.steps][-1]
    x = read_maccor(shared_file(*REF, "maccor", "xTESLADIAG_000004_CH69.000"))
    assert (x.safety.voltage_min_V, x.safety.voltage_max_V) == (2.9, 4.25)
    cccv = x.steps[5]
    assert (cccv.kind, cccv.value, cccv.cv_voltage_V, cccv.cutoff_current_A, cccv.c_rate) == ("cccv", 2.0, 4.2, 0.5, True)
    loop = x.steps[8]
    assert (loop.kind, loop.loop_to, loop.loop_count) == ("loop_end", "5", 30)
    d = read_maccor(shared_file(*REF, "maccor", "drivingV1.000"))
    assert [s.kind for s in d.steps].count("profile") == 2   # FastWave steps (their MWF is not in the folder)
    sched, files = written
    back = read_maccor(files["maccor"][0])
    assert [s.kind for s in back.steps if s.kind != "loop_start"] == [s.kind for s in sched.steps if s.kind != "loop_start"]
    assert back.safety.thermocouple == 1 and back.safety.temperature_max_C == 55.0


def test_maccor_negative_fixture_is_refused():
    with pytest.raises(ParseError, match="Do Test"):
        read_maccor(shared_file(*REF, "beep_extra", "maccor", "EXP_missing.000"))


def test_mwf_layout_matches_maccor_files(written):
    sched, files = written
    la4 = shared_file(*REF, "maccor", "LA4_ref_default.mwf")
    us06 = shared_file(*REF, "beep_extra", "maccor_waveform", "US06_reference_custom_settings.mwf")
    p = read_mwf(la4)
    assert p.values.size == 1106 and p.total_s == pytest.approx(1369.0)
    assert p.quantity == "power_W" and p.values[0] == 0.0
    assert read_mwf(us06).total_s == pytest.approx(600.0)
    mwf = [f for f in files["maccor_profile"] if f.suffix == ".MWF"][0]
    raw = mwf.read_bytes()
    assert raw.count(b"\r\n") == raw.count(b"\n")
    ref_rows = [ln.split("\t") for ln in la4.read_text().splitlines()]
    for row in (ln.split("\t") for ln in mwf.read_text().splitlines()):
        assert len(row) == 12 == len(ref_rows[0])
        assert row[0] in ("C", "D") and row[1] in ("I", "P") and row[6] == "V" and row[9] == "T" and row[11] == "A"
        assert row[7] == (">=" if row[0] == "C" else "<=")


def test_arbin_sections_and_keys_match_the_sdu(written):
    ref = parse_ini(shared_file(*REF, "arbin", "20170630-3_6C_9per_5C.sdu"))
    sched, files = written
    mine = parse_ini(files["sdu"][0])
    names = [n for n, _ in mine]
    assert names[:3] == [n for n, _ in ref][:3] == ["Version Section", "Signature Section", "Schedule"]
    assert list(dict(mine)["Schedule"]) == list(dict(ref)["Schedule"])      # same 74 keys, same order
    ref_steps = [kv for n, kv in ref if n.startswith("Schedule_Step") and "_Limit" not in n]
    ref_limits = [kv for n, kv in ref if "_Limit" in n]
    assert all(tuple(kv) == STEP_KEYS_7 for kv in ref_steps)
    assert all(tuple(kv) == LIMIT_KEYS for kv in ref_limits)
    for n, kv in mine:
        if n.startswith("Schedule_Step") and "_Limit" not in n:
            assert tuple(kv) == STEP_KEYS_7
            assert int(kv["m_uLimitNum"]) == sum(1 for m, _ in mine if m.startswith(n + "_Limit"))
        elif "_Limit" in n:
            assert tuple(kv) == LIMIT_KEYS
    assert [n for n in names if n.startswith("Schedule_UserDefineSafety")] == \
        [n for n, _ in ref if n.startswith("Schedule_UserDefineSafety")]
    raw = files["sdu"][0].read_bytes()
    assert raw.count(b"\r\n") == raw.count(b"\n")
    # MITS Pro 8 dialect: sorted step keys with m_nMaxCurrent, version 8
    sdx = parse_ini(files["sdx"][0])
    assert dict(sdx)["Version Section"]["Current_Version"] == "Schedule Version 8.00.11"
    assert all(tuple(kv) == STEP_KEYS_8 for n, kv in sdx if n.startswith("Schedule_Step") and "_Limit" not in n)
    # every jump names an existing label
    labels = {kv["m_szLabel"] for n, kv in mine if n.startswith("Schedule_Step") and "_Limit" not in n}
    for n, kv in mine:
        if "_Limit" in n:
            assert kv["m_szGotoStep"] in labels | {"Next Step", "End Test"}


def test_arbin_reader_reads_real_and_written(written):
    s = read_arbin(shared_file(*REF, "arbin", "20170630-3_6C_9per_5C.sdu"))
    assert (s.safety.voltage_min_V, s.safety.voltage_max_V) == (1.8, 4.0)
    assert (s.safety.discharge_current_max_A, s.safety.charge_current_max_A) == (5.0, 10.0)
    cc1 = next(x for x in s.steps if x.label == "CC1")
    assert (cc1.kind, cc1.value, cc1.cv_voltage_V, cc1.cutoff_current_A) == ("cccv", 3.96, 3.6, 0.022)
    assert len(s.steps) == 16
    sched, files = written
    for k in ("sdu", "sdx"):
        back = read_arbin(files[k][0])
        assert [x.kind for x in back.steps] == [x.kind for x in sched.steps]
        assert back.safety.voltage_min_V == pytest.approx(sched.safety.voltage_min_V)
        assert back.safety.temperature_max_C == pytest.approx(55.0)


def test_biologic_rows_and_columns_match_the_mps(written):
    for rel in (("biologic", "formationV1.mps"),
                ("beep_extra", "biologic", "BCS - 171.64.160.115_Ta19_ourprotocol_gdocSEP2019_CC7.mps")):
        p = shared_file(*REF, *rel)
        head, cols = read_table(p)
        assert tuple(cols[0]) == ROWS
        s = read_biologic(p)
        assert len([x for x in s.steps if x.kind not in ("loop_start", "end")]) == len(cols)
    f = read_biologic(shared_file(*REF, "biologic", "formationV1.mps"))
    assert f.capacity_Ah == pytest.approx(0.2)
    assert [x.loop_count for x in f.steps if x.kind == "loop_end"] == [2]   # ctrl_repeat 1 = two executions
    sched, files = written
    path = files["biologic"][0]
    lines = path.read_bytes().decode("latin-1").split("\r\n")
    assert lines[0] == "BT-LAB SETTING FILE"
    table = lines[lines.index("Modulo Bat") + 1:]
    table = [ln for ln in table if ln]
    assert [ln[:20].rstrip() for ln in table] == list(ROWS)
    assert len({len(ln) for ln in table}) == 1 and (len(table[0]) - 20) % 20 == 0


def test_detection_and_info_on_real_files(capsys):
    from cyclerkit.cli import main
    for rel, fmt in ((("maccor", "EXP.000"), "maccor"), (("arbin", "20170630-3_6C_9per_5C.sdu"), "arbin"),
                     (("biologic", "formationV1.mps"), "biologic"), (("maccor", "LA4_ref_default.mwf"), "maccor_waveform")):
        p = shared_file(*REF, *rel)
        assert detect_schedule(p) == fmt
        d = describe(read_schedule(p))
        assert d["n_steps"] > 0
    assert main(["info", str(shared_file(*REF, "maccor", "xTESLADIAG_000004_CH69.000"))]) == 0
    out = capsys.readouterr().out
    assert "28 steps" in out and "safety:      voltage 2.9..4.25 V" in out and "total time:" in out


def test_beep_reads_every_written_procedure(written, tmp_path):
    beep = pytest.importorskip("beep.protocol.maccor", reason="beep (optional) is not installed")
    sched, files = written
    for key in ("maccor", "maccor_profile"):
        proc = beep.Procedure.from_file(str(files[key][0]))
        steps = proc["MaccorTestProcedure"]["ProcSteps"]["TestStep"]
        ours = ET.parse(files[key][0]).getroot().find("ProcSteps")
        assert len(steps) == len(ours)
        assert [s["StepType"] for s in steps] == [t.findtext("StepType").strip() for t in ours]
        assert [s["StepValue"] or "" for s in steps] == [t.findtext("StepValue") or "" for t in ours]
