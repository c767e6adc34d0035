"""Command-line fuzz suite (issue 9): seeded and hypothesis mutations of the real exports in
/work/shared (truncation, byte flips, encodings, shifted rows), bad options, bad JSON / TOML / Parquet
inputs, through every command.  Every case: exit 0 with values equal to the original where the mutation
did not touch them, or exit 1/2 with one error line naming the file or option; never a traceback; no
temporary left; the output file or folder unchanged on failure (tests/cli_fuzz.py holds the harness).

The default run is the quick part; ``-m slow`` adds more seeds, the large exports and the kill tests at
more points.  ``CYCLERKIT_FUZZ_LOG=cases.jsonl`` logs every case.
"""
from __future__ import annotations

import functools
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import cyclerkit
from cli_fuzz import Cases, Mutation, binary_mutations, body_lines, compare_rows, run_cli, text_mutations
from conftest import SHARED

REPO = Path(__file__).resolve().parents[1]
CELL_JSON = resources.files("cyclerkit").joinpath("data", "cells", "paper_lfp_50ah.json")
VEHICLE_TOML = resources.files("cyclerkit").joinpath("data", "vehicles", "paper-ev.toml")

TEXT_QUICK = ["real_exports/arbin/sample_data_arbin.csv", "real_exports/maccor/maccor_example.001",
              "real_exports/maccor/maccor_test_file_4267-66-6519.041",
              "real_exports/biologic/Sample_data_biologic_timestamped.txt",
              "real_exports/biologic/gcpl.issue_149.mpt", "real_exports/basytec/sample_data_basytec.txt",
              "real_exports/novonix/sample_data_novonix.csv", "real_exports/maccor/sample_data_maccor.csv",
              "real_exports/biologic/Sample_data_biologic_no_header.mpt"]
TEXT_SLOW = ["real_exports/maccor/maccor_three.txt", "real_exports/neware/nw_regular_export_ife_example.csv",
             "real_exports/novonix/test_Nova_Form-CH01-01_short.csv", "real_exports/maccor/maccor_002.txt",
             "real_exports/biologic/Sample_data_biologic_01_MB_CA1.txt",
             "real_exports/maccor/PreDiag_000229_000229_truncated.034", "real_exports/biologic/mb.old.mpt",
             "real_pulse_data/nissan_leaf_ornl_hppc/NissanLeaf-cell-Low-Current-HPPC-25C-2.csv",
             "real_exports/maccor/maccor_test_file_4267-66-6519.EDA0001.041"]
BINARY_QUICK = ["real_exports/biologic/mb.issue_95.mpr", "real_exports/neware/test.ndax",
                "real_pulse_data/samsung_inr21700_30t_pybop/sample_hppc_pulse.xlsx",
                "real_pulse_data/panasonic_18650pf_kollmeyer_hppc/10degC/5 pulse test/03-27-17_10.29 3423_dis5_10p.mat"]
BINARY_SLOW = ["real_exports/arbin/bs542_004_gr_li_50ua_50mv_1v_191020_Channel_11.xlsx",
               "real_pulse_data/samsung_inr21700_30t_pybop/multipulse_hppc.xlsx",
               "real_pulse_data/lgm50_wmg_pulse/LGM50_5Ah_OCV.mat", "real_exports/arbin/arbin_example.res"]

needs_shared = pytest.mark.skipif(SHARED is None, reason="../shared/data not available")


def shared(rel: str) -> Path:
    p = SHARED / "data" / rel
    if not p.exists():
        pytest.skip(f"{p} not available")
    return p


@functools.lru_cache(maxsize=None)
def original(path: Path):
    return cyclerkit.read(path)


def _case_dir(root: Path, k: int) -> Path:
    d = root / f"case{k:04d}"
    d.mkdir(parents=True)
    return d


# ------------------------------------------------------------------ exports through info / convert
def fuzz_export(tmp_path: Path, rel: str, n: int, seed: int, cases: Cases, *, binary: bool,
                commands=("info", "convert"), offset: int = 0, info_every: int = 1) -> None:
    src = shared(rel)
    data = src.read_bytes()
    try:
        df0 = original(src)[0]
    except cyclerkit.CyclerkitError:  # not readable as it is (a workbook needing --map): errors only
        df0 = None
    spans = None if binary or df0 is None else body_lines(data, len(df0))
    rng = np.random.default_rng(seed)
    muts = binary_mutations(data, rng, n) if binary else text_mutations(data, spans, rng, n, offset)
    for k, m in enumerate(muts):
        work = _case_dir(tmp_path, k)
        f = work / src.name
        f.write_bytes(m.data)
        if "info" in commands and k % info_every == 0:
            cases.run(["info", f] + (["--json"] if k % 2 else []), names=[f.name], work=work,
                      what=f"{rel} {m.kind}")
        if "convert" in commands:
            out = work / "previous.bdf.parquet"
            out.write_bytes(b"the previous run's output")
            cases.run(["convert", f, "-o", out, "-q"], names=[f.name], work=work, out=out,
                      what=f"{rel} {m.kind}", on_success=lambda o, out=out, m=m: compare_rows(
                          df0, cyclerkit.read(out)[0], m) if df0 is not None and not binary else [])


@needs_shared
@pytest.mark.parametrize("rel", TEXT_QUICK)
def test_text_exports_mutated(tmp_path, rel):
    cases = Cases(f"text export {rel}")
    # 7 kinds per file, in turn, so that the nine files cover every kind several times
    fuzz_export(tmp_path, rel, 7, seed=9, cases=cases, binary=False, offset=7 * TEXT_QUICK.index(rel),
                info_every=3)
    cases.check()


@needs_shared
@pytest.mark.parametrize("rel", BINARY_QUICK)
def test_binary_exports_mutated(tmp_path, rel):
    cases = Cases(f"binary export {rel}")
    fuzz_export(tmp_path, rel, 5, seed=9, cases=cases, binary=True)
    cases.check()


@needs_shared
@pytest.mark.slow
@pytest.mark.parametrize("rel", TEXT_QUICK + TEXT_SLOW)
def test_text_exports_mutated_slow(tmp_path, rel):
    cases = Cases(f"text export {rel} (slow)")
    fuzz_export(tmp_path, rel, 60 if rel in TEXT_QUICK else 25, seed=1234, cases=cases, binary=False)
    cases.check()


@needs_shared
@pytest.mark.slow
@pytest.mark.parametrize("rel", BINARY_QUICK + BINARY_SLOW)
def test_binary_exports_mutated_slow(tmp_path, rel):
    cases = Cases(f"binary export {rel} (slow)")
    fuzz_export(tmp_path, rel, 25, seed=1234, cases=cases, binary=True)
    cases.check()


@st.composite
def edits(draw, data: bytes):
    b = bytearray(data)
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["flip", "cut", "insert", "drop"]))
        if not b:
            break
        k = draw(st.integers(0, len(b) - 1))
        if op == "flip":
            b[k] = draw(st.integers(0, 255))
        elif op == "cut":
            del b[k:]
        elif op == "insert":
            b[k:k] = draw(st.binary(min_size=1, max_size=8))
        else:
            del b[k:k + draw(st.integers(1, 20))]
    return bytes(b)


@needs_shared
@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_hypothesis_edits_of_small_exports(tmp_path, data):
    rel = data.draw(st.sampled_from(TEXT_QUICK[:2] + BINARY_QUICK[3:]))
    src = shared(rel)
    mutated = data.draw(edits(src.read_bytes()))
    work = tmp_path / f"h{abs(hash(mutated)) % 10**9}"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    f = work / src.name
    f.write_bytes(mutated)
    cases = Cases("hypothesis edits")
    out = work / "o.bdf.parquet"
    cases.run(["convert", f, "-o", out], names=[f.name], work=work, out=out, what=rel)
    cases.check()


# ------------------------------------------------------------------ characterise
@pytest.fixture(scope="module")
def hppc_csv(tmp_path_factory) -> Path:
    """A short synthetic HPPC test at 25 degC (Arbin CSV, ~4000 rows) that characterises in seconds."""
    from cyclerkit.cell import synthetic as syn
    from cyclerkit.parsers.writers import write_arbin_csv
    cell = syn.reference_cell("nmc", thermal=False)
    df = syn.hppc_test(cell, 25.0, soc_step=0.25, rest_s=1200.0,
                       logging=syn.LoggingConfig(fast_window_s=5.0, rest_dt_s=30.0, active_dt_s=5.0, seed=1))
    p = tmp_path_factory.mktemp("hppc") / "hppc_25C.csv"
    write_arbin_csv(df, p)
    return p


def _folder_with_previous_run(work: Path) -> Path:
    out = work / "out"
    out.mkdir()
    (out / "parameters.json").write_text("{\"previous\": true}")
    (out / "my_notes.txt").write_text("the user's own file")
    return out


QUICK_CHARACTERISE = ("first_row_short",)


@pytest.mark.parametrize("kinds", [QUICK_CHARACTERISE, pytest.param(None, marks=pytest.mark.slow)],
                         ids=["quick", "all"])
def test_characterise_mutated(tmp_path, hppc_csv, kinds):
    """A damaged pulse test through the whole fit: a result (the damage warned) or one error line."""
    cases = Cases("characterise")
    data = hppc_csv.read_bytes()
    df0 = original(hppc_csv)[0]
    spans = body_lines(data, len(df0))
    rng = np.random.default_rng(5)
    for k, m in enumerate(text_mutations(data, spans, rng, 17 if kinds else 34)):
        if kinds is not None and m.kind not in kinds:
            continue
        work = _case_dir(tmp_path, k)
        f = work / "hppc_25C.csv"
        f.write_bytes(m.data)
        out = _folder_with_previous_run(work)
        cases.run(["characterise", f, "--temperature", "25", "--no-plots", "-o", out, "-q"], names=[f.name],
                  work=work, out=out, what=m.kind)
    cases.check()


@needs_shared
def test_characterise_real_exports_fail_cleanly(tmp_path):
    """Exports without a pulse test (or mutated ones) end with one data error naming the file."""
    cases = Cases("characterise real exports")
    rng = np.random.default_rng(3)
    for k, rel in enumerate(TEXT_QUICK + BINARY_QUICK):
        src = shared(rel)
        work = _case_dir(tmp_path, k)
        f = work / src.name
        data = src.read_bytes()
        f.write_bytes(data if k % 2 else binary_mutations(data, rng, 2)[1].data)
        out = _folder_with_previous_run(work)
        cases.run(["characterise", f, "--no-plots", "-o", out], names=[f.name], work=work, out=out, what=rel)
    cases.check()


def test_characterise_refuses_the_same_test_twice(tmp_path, hppc_csv, capsys):
    from cyclerkit.cli import main
    copy = tmp_path / "copy_40C.csv"
    shutil.copy(hppc_csv, copy)
    link = tmp_path / "link_25C.csv"
    link.symlink_to(hppc_csv)
    for pair in ([hppc_csv, hppc_csv], [hppc_csv, copy], [link, hppc_csv]):
        rc = main(["characterise", *map(str, pair), "--temperature", "25", "40", "-o", str(tmp_path / "o")])
        err = capsys.readouterr().err.strip()
        assert rc == 1 and err.count("\n") == 0, err
        assert str(pair[0]) in err and str(pair[1]) in err and "same data" in err, err
    assert not (tmp_path / "o").exists()
    # the Python API says the same, for frames too
    df = original(hppc_csv)[0]
    with pytest.raises(cyclerkit.DataError, match="same data"):
        cyclerkit.characterise([df, df.copy()], temperatures_C=[25.0, 40.0])


# ------------------------------------------------------------------ configuration and intermediate files
@pytest.fixture(scope="module")
def base(tmp_path_factory, hppc_csv):
    """Outputs of a clean simulate -> procedure -> export run, the originals the config fuzz mutates."""
    root = tmp_path_factory.mktemp("base")
    sim, proc, exp = root / "sim", root / "proc", root / "exp"
    for argv in (["simulate", "--cycle", "udds", "-o", sim, "--no-plots", "-q"],
                 ["procedure", "--profile", sim / "profile.parquet", "-o", proc, "--no-plots", "-q"],
                 ["export", proc / "procedure.json", "--to", "maccor", "-o", exp, "--cell", CELL_JSON,
                  "--max-current-A", "150", "-q"]):
        o = run_cli(argv)
        assert o.rc == 0, (argv, o.err, o.exc)
    (root / "test.toml").write_text("[test]\nname = \"drive\"\nrepeat = 2\n\n[soc]\nstart = 0.8\n")
    (root / "limits.toml").write_text("[cell]\ncapacity_Ah = 50.0\nvoltage_min_V = 2.5\nvoltage_max_V = 3.65\n"
                                      "max_charge_current_A = 150.0\nmax_discharge_current_A = 150.0\n")
    (root / "map.toml").write_text("time = \"Test Time (s)\"\nvoltage = \"Voltage (V)\"\ncurrent = \"Current (A)\"\n")
    return {"sim": sim, "proc": proc, "exp": exp, "root": root, "hppc": hppc_csv}


def _text_or_binary_mutations(data: bytes, rng, n: int) -> list[Mutation]:
    try:
        data.decode("utf-8")
        return text_mutations(data, None, rng, n)
    except UnicodeDecodeError:
        return binary_mutations(data, rng, n)


_VOLATILE = {"written_utc", "source", "tool", "file", "files", "path", "cell_source"}


def _scrub(x):
    """A JSON document without the keys that name files or times (they differ between runs)."""
    if isinstance(x, dict):
        return {k: _scrub(v) for k, v in x.items() if k not in _VOLATILE}
    if isinstance(x, list):
        return [_scrub(v) for v in x]
    return x


def _same_output(out: Path, ref: Path, names: tuple[str, ...]):
    """A value check: the JSON files *names* in *out* equal those of the clean run in *ref*."""
    def check(o) -> list[str]:
        bad = []
        for n in names:
            a, b = _scrub(json.loads((ref / n).read_text())), _scrub(json.loads((out / n).read_text()))
            if a != b:
                diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k)) if isinstance(a, dict) else "?"
                bad.append(f"{n} differs from the clean run's ({diff}) although the input means the same")
        return bad
    return check


def fuzz_config(tmp_path: Path, cases: Cases, *, name: str, data: bytes, argv_for, n: int, seed: int,
                parse=None, check_same=None, prepare=None) -> None:
    """Mutate one input file and run *argv_for(file, out)*; where the mutated file still means the same
    (*parse* gives equal documents), the outputs must equal the clean run's (*check_same(out)*)."""
    rng = np.random.default_rng(seed)
    for k, m in enumerate(_text_or_binary_mutations(data, rng, n)):
        work = _case_dir(tmp_path, k)
        f = work / name
        f.write_bytes(m.data)
        out = work / "out"
        if prepare is not None:
            prepare(out)
        same = None
        if parse is not None and check_same is not None:
            try:
                same = parse(m.data) == parse(data)
            except Exception:  # noqa: BLE001 - unparseable: no value to compare
                same = False
        cases.run(argv_for(f, out), names=[f.name], work=work, out=out if prepare else None, what=m.kind,
                  on_success=check_same(out) if same else None)


def _prev_folder(ref: Path):
    def prepare(out: Path) -> None:
        shutil.copytree(ref, out)
        (out / "my_notes.txt").write_text("the user's own file")
    return prepare


def _toml(data: bytes):
    import tomllib
    return tomllib.loads(data.decode("utf-8"))


CELL_EDITS = [("capacity_Ah", "50"), ("tables", {}), ("voltage_limits_V", [3.65, 2.5]),
              ("coulombic_efficiency", 1.5), ("tables[0].r0_ohm[2]", -0.001), ("tables[0].soc", "reverse"),
              ("tables[0].ocv_V[3]", "3.2"), ("tables[0].temperature_C", 298.15)]


def _cell_edit(path: str, value) -> bytes:
    d = json.loads(CELL_JSON.read_text(encoding="utf-8"))
    obj, parts = d, path.replace("]", "").replace("[", ".").split(".")
    for p in parts[:-1]:
        obj = obj[int(p)] if p.isdigit() else obj[p]
    last = int(parts[-1]) if parts[-1].isdigit() else parts[-1]
    obj[last] = obj[last][::-1] if value == "reverse" else value
    return json.dumps(d).encode()


def test_parameters_json_mutated(tmp_path, base):
    cases = Cases("parameters.json")
    data = CELL_JSON.read_bytes()
    fuzz_config(tmp_path / "sim", cases, name="parameters.json", data=data, n=12, seed=2, parse=json.loads,
                argv_for=lambda f, out: ["simulate", "--cell", f, "--cycle", "udds", "-o", out, "--no-plots", "-q"],
                prepare=_prev_folder(base["sim"]), check_same=lambda out: _same_output(out, base["sim"],
                                                                                       ("stats.json",)))
    work = tmp_path / "edits"
    work.mkdir()
    for k, (path, value) in enumerate(CELL_EDITS):
        f = work / f"cell{k}.json"
        f.write_bytes(_cell_edit(path, value))
        key = path.split("[")[0].split(".")[0]
        cmd = [["simulate", "--cell", f, "--cycle", "udds", "-o", work / "s", "--no-plots"],
               ["procedure", "--profile", base["sim"] / "profile.parquet", "--cell", f, "-o", work / "p",
                "--no-plots"],
               ["export", base["proc"] / "procedure.json", "--to", "maccor", "--cell", f, "-o", work / "e",
                "--max-current-A", "150"]][k % 3]
        o = cases.run(cmd, names=[f.name], work=work, what=f"edit {path}")
        if o.rc != 1 or key not in o.err:
            cases.failures.append(f"[edit {path}] {cmd[0]}: exit {o.rc}, expected 1 naming {key!r}: {o.err[-300:]}")
    cases.check()


def test_vehicle_toml_and_cycle_csv_mutated(tmp_path, base):
    cases = Cases("vehicle TOML / cycle CSV")
    fuzz_config(tmp_path / "veh", cases, name="ev.toml", data=VEHICLE_TOML.read_bytes(), n=10, seed=3,
                parse=_toml, argv_for=lambda f, out: ["simulate", "--vehicle", f, "--cycle", "udds", "-o", out,
                                                     "--no-plots", "-q"],
                prepare=_prev_folder(base["sim"]), check_same=lambda out: _same_output(out, base["sim"],
                                                                                       ("stats.json",)))
    cyc = resources.files("cyclerkit").joinpath("data", "drive_cycles", "udds.csv").read_bytes()
    fuzz_config(tmp_path / "cyc", cases, name="mycycle.csv", data=cyc, n=8, seed=4,
                argv_for=lambda f, out: ["simulate", "--cycle", f, "-o", out, "--no-plots", "-q"],
                prepare=_prev_folder(base["sim"]))
    cases.check()


def test_profile_and_procedure_mutated(tmp_path, base):
    cases = Cases("profile.parquet / procedure.json")
    prof = (base["sim"] / "profile.parquet").read_bytes()
    fuzz_config(tmp_path / "prof", cases, name="profile.parquet", data=prof, n=10, seed=5,
                argv_for=lambda f, out: ["procedure", "--profile", f, "-o", out, "--no-plots", "-q"],
                prepare=_prev_folder(base["proc"]),
                parse=lambda b: b, check_same=lambda out: _same_output(out, base["proc"], ("procedure.json",)))
    for k, m in enumerate(binary_mutations(prof, np.random.default_rng(6), 5)):
        # a changed byte must not give a procedure that differs silently from the clean one
        work = _case_dir(tmp_path / "silent", k)
        f = work / "profile.parquet"
        f.write_bytes(m.data)
        out = work / "out"
        cases.run(["procedure", "--profile", f, "-o", out, "--no-plots", "-q"], names=[f.name], work=work,
                  what=f"silent {m.kind}", on_success=_same_output(out, base["proc"], ("procedure.json",)))
    pj = (base["proc"] / "procedure.json").read_bytes()
    fuzz_config(tmp_path / "pj", cases, name="procedure.json", data=pj, n=10, seed=7,
                argv_for=lambda f, out: ["export", f, "--to", "maccor", "-o", out, "--cell", CELL_JSON,
                                         "--max-current-A", "150", "-q"],
                prepare=_prev_folder(base["exp"]))
    cases.check()


def test_test_limits_and_map_toml_mutated(tmp_path, base):
    cases = Cases("test / limits / map TOML")
    pj = base["proc"] / "procedure.json"
    for name, opt in (("test.toml", "--test"), ("limits.toml", "--limits")):
        fuzz_config(tmp_path / name, cases, name=name, data=(base["root"] / name).read_bytes(), n=8, seed=8,
                    argv_for=lambda f, out, opt=opt: ["export", pj, "--to", "maccor", "-o", out, opt, f,
                                                      "--capacity-Ah", "50", "--v-min", "2.5", "--v-max", "3.65",
                                                      "--max-current-A", "150", "-q"],
                    prepare=_prev_folder(base["exp"]))
    arbin = REPO / "sample_data" / "exports" / "sample_data_arbin.csv"
    fuzz_config(tmp_path / "map", cases, name="map.toml", data=(base["root"] / "map.toml").read_bytes(), n=8,
                seed=9, argv_for=lambda f, out: ["convert", arbin, "--format", "generic_csv", "--map", f, "-o",
                                                 out.with_suffix(".bdf.parquet"), "-q"])
    cases.check()


# ------------------------------------------------------------------ options
BAD_NUMBERS = ["nan", "inf", "-inf", "NaN", "abc", "", "1e999", "-1e9", "1e9", "0", "-1", "1,5", "0x10"]


def _typed_options():
    """(command, option, type function) of every option that takes a number."""
    from cyclerkit.cli import build_parser
    sub = next(a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, p in sub.choices.items():
        for a in p._actions:
            if a.option_strings and a.type is not None and a.nargs != 0 and not a.choices:
                yield name, a.option_strings[-1], a.type


def _refuses(type_fn, text: str) -> bool:
    import argparse
    try:
        type_fn(text)
    except (argparse.ArgumentTypeError, ValueError, TypeError):
        return True
    return False


def test_every_numeric_option_refuses_nan_inf_and_words(tmp_path):
    """NaN, infinities and words are refused by every numeric option's type (so at parse time)."""
    accepted = [f"{cmd} {opt} {v}" for cmd, opt, t in _typed_options() for v in ("nan", "inf", "-inf", "abc", "")
                if not _refuses(t, v)]
    assert not accepted, f"numeric options accepting non-finite or non-numbers: {accepted}"


#: the smallest valid invocation of each command ({tmp}: the case folder; {...}: fixture files)
BASE_ARGV = {
    "info": ["{arbin}"], "convert": ["{arbin}", "-o", "{tmp}/o.bdf.parquet"],
    "characterise": ["{hppc}", "-o", "{tmp}/o", "--no-plots"],
    "simulate": ["--cycle", "udds", "-o", "{tmp}/o", "--no-plots"],
    "procedure": ["--profile", "{profile}", "-o", "{tmp}/o", "--no-plots"],
    "export": ["{procedure}", "--to", "maccor", "-o", "{tmp}/o", "--cell", "{cell}", "--max-current-A", "150"],
    "schedule": ["--cycle", "udds", "--cell", "{cell}", "--max-current-A", "150", "--to", "maccor", "-o",
                 "{tmp}/o"],
    "batch": ["{exports}", "-o", "{tmp}/cat", "-j", "1"],
    "query": ["{tmp}/cat", "select 1"],
    "report": ["{sim}"],
}


def _argv(cmd: str, tmp: Path, base: dict, extra: list[str]) -> list[str]:
    files = {"arbin": REPO / "sample_data" / "exports" / "sample_data_arbin.csv", "tmp": tmp, "hppc": base["hppc"],
             "profile": base["sim"] / "profile.parquet", "procedure": base["proc"] / "procedure.json",
             "cell": CELL_JSON, "exports": REPO / "sample_data" / "exports", "sim": base["sim"]}
    return [cmd] + [a.format(**files) for a in BASE_ARGV[cmd]] + extra


@pytest.mark.parametrize("every", [4, pytest.param(1, marks=pytest.mark.slow)], ids=["quick", "all"])
def test_out_of_range_option_values_are_usage_errors(tmp_path, base, every):
    """Every value a numeric option's type refuses gives exit 2 naming the option, before any work
    (quick: a quarter of the values, in turn per option)."""
    cases = Cases("option values")
    k = 0
    for j, (cmd, opt, t) in enumerate(_typed_options()):
        for i, v in enumerate(BAD_NUMBERS):
            if (i + j) % every or not _refuses(t, v):
                continue
            work = _case_dir(tmp_path, k)
            k += 1
            o = cases.run(_argv(cmd, work, base, [opt, v]), names=[opt], work=work, what=f"{cmd} {opt} {v!r}")
            if o.rc != 2 or list(work.iterdir()):
                cases.failures.append(f"[{cmd} {opt} {v!r}] exit {o.rc} (expected 2) or wrote {list(work.iterdir())}")
    assert k > 100 // every
    cases.check()


BAD_STRINGS = {
    "--tz": ["Mars/Olympus", "", "UTC+25"], "--format": ["no_such_format", ""], "--map": ["nokey", "time=", "a=b=c"],
    "--record": ["no/such/record"], "--sheet": ["NoSuchSheet", "99"], "--soc-grid": ["a,b", "0.5,2", ",", "nan"],
    "--to": ["", "excel", "maccor,,"], "--arbin": ["", "xyz"], "--name": ["../../escape", "a/b", " ", "." * 300],
    "--cell": ["{tmp}/missing.json", "{tmp}"], "--cycle": ["no_such_cycle", "{tmp}/missing.csv", "{tmp}"],
    "--vehicle": ["no_such_vehicle", "{tmp}/missing.toml", "{tmp}"], "--limits": ["{tmp}/missing.toml", "{tmp}"],
    "--test": ["{tmp}/missing.toml", "{tmp}"], "--profile": ["{tmp}/missing.parquet", "{tmp}"],
    "--include": ["[", "**/[!"], "--exclude": ["["], "--characterise": ["{tmp}/missing.toml", "nonsense"],
    "--scheduler": ["nonsense", "tcp://256.1.1.1:99999"],
}


@pytest.mark.parametrize("quick", [True, pytest.param(False, marks=pytest.mark.slow)], ids=["quick", "all"])
def test_bad_string_options(tmp_path, base, quick):
    """Unknown names, malformed lists and missing or wrong-kind files: one error line naming what was wrong
    (quick: each option's first value, on the commands that refuse it before the work)."""
    from cyclerkit.cli import build_parser
    sub = next(a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction")
    cases = Cases("string options")
    k = 0
    for cmd, p in sub.choices.items():
        opts = {s for a in p._actions for s in a.option_strings}
        for opt, values in BAD_STRINGS.items():
            if opt not in opts or (cmd, opt) in (("characterise", "--sheet"), ("characterise", "--record")):
                continue  # a CSV has no sheets or records: the fit runs (covered through info and convert)
            if quick and (cmd in ("characterise", "schedule") or opt in ("--name", "--include", "--exclude")):
                continue  # these run the whole command
            for v in values[:1] if quick else values:
                work = _case_dir(tmp_path, k)
                k += 1
                value = v.format(tmp=work)
                argv = _argv(cmd, work, base, [opt, value])
                if cmd == "query":
                    continue
                names = [opt, value.strip() or "''"] + ([Path(value).name] if "/" in value else [])
                o = cases.run(argv, names=names, work=work, what=f"{cmd} {opt} {v!r}")
                if opt == "--name" and o.rc == 0:
                    escaped = [q for q in tmp_path.rglob("*escape*") if q.parent.name != "o"]
                    if escaped:
                        cases.failures.append(f"[{cmd} --name {v!r}] wrote outside --out: {escaped}")
    cases.check()


def test_output_paths_that_cannot_be_written(tmp_path, base):
    """-o naming an existing file (for a folder), a folder (for a file), a path under a file."""
    cases = Cases("output paths")
    k = 0
    for cmd in ("convert", "characterise", "simulate", "procedure", "export", "schedule", "batch"):
        for kind in ("file", "folder", "under_file"):
            work = _case_dir(tmp_path, k)
            k += 1
            blocker = work / "blocker"
            if kind == "folder":
                blocker.mkdir()
                (blocker / "keep.txt").write_text("x")
            else:
                blocker.write_text("a file in the way")
            target = blocker / "x" if kind == "under_file" else blocker
            if cmd == "convert" and kind == "folder":
                target = blocker / "keep.txt.bdf.parquet"
                target.mkdir()
            argv = _argv(cmd, work, base, [])
            i = argv.index("-o") + 1
            argv[i] = str(target)
            o = cases.run(argv, names=[str(blocker)], work=work, out=blocker, what=f"{cmd} -o {kind}")
            if kind != "folder" and o.rc == 0:
                cases.failures.append(f"[{cmd} -o {kind}] exit 0 writing to {target}")
    cases.check()


# ------------------------------------------------------------------ batch and query
@needs_shared
def test_batch_of_mutated_exports_agrees_with_read(tmp_path):
    """A folder of damaged exports: batch catalogues each file as ok exactly when cyclerkit.read reads it
    (same row count), a failed row's error names its file, and query answers or fails on one line."""
    inp = tmp_path / "in"
    inp.mkdir()
    rng = np.random.default_rng(11)
    made = []
    for k, rel in enumerate(TEXT_QUICK + BINARY_QUICK):
        src = shared(rel)
        data = src.read_bytes()
        muts = binary_mutations(data, rng, 3) if rel in BINARY_QUICK else text_mutations(data, None, rng, 3)
        for j, m in enumerate(muts[:2]):
            f = inp / f"{k:02d}_{j}_{src.name}"
            f.write_bytes(m.data)
            made.append(f)
    cases = Cases("batch / query")
    cat = tmp_path / "cat"
    o = cases.run(["batch", inp, "-o", cat, "-j", "1", "-q"], names=[str(inp)], work=tmp_path, what="batch")
    assert o.rc in (0, 1), (o.rc, o.err)
    from cyclerkit.archive import query
    rows = {r["path"]: r for r in query(cat, "select path, status, error, n_rows from files").to_dict("records")}
    for f in made:
        try:
            want = len(cyclerkit.read(f)[0])
        except cyclerkit.CyclerkitError:
            want = None
        r = rows.get(str(f))
        if r is None:
            continue  # not taken for an export (sniffed as binary junk): skipped like convert does
        if (r["status"] == "ok") != (want is not None) or (want is not None and r["n_rows"] != want):
            cases.failures.append(f"[batch] {f.name}: catalogued {r['status']} ({r['n_rows']} rows) but read "
                                  f"gives {want}")
        if r["status"] != "ok" and f.name not in str(r["error"]):
            cases.failures.append(f"[batch] {f.name}: error does not name the file: {r['error']}")
    for sql in ("select * from nosuchtable", "selec 1", "select path from files; drop table files", ""):
        cases.run(["query", cat, sql], names=["SQL", "sql", "query"], work=tmp_path, what=f"query {sql!r}")
    cases.run(["query", inp, "select 1"], names=[str(inp)], work=tmp_path, what="query not a catalogue")
    cases.run(["query", cat, "select 1", "-o", tmp_path / "x.xlsx"], names=["x.xlsx"], work=tmp_path,
              what="query -o xlsx")
    # a damaged catalogue: query and a further batch say which file, or repair it
    damaged = tmp_path / "damaged"
    shutil.copytree(cat, damaged)
    for name in ("files.parquet", "catalogue.json", "catalogue.duckdb"):
        p = damaged / name
        b = bytearray(p.read_bytes())
        b[len(b) // 2: len(b) // 2 + 64] = bytes(64)
        p.write_bytes(bytes(b[: len(b) * 3 // 4]))
        cases.run(["query", damaged, "select count(*) from files"], names=[str(damaged), name], work=tmp_path,
                  what=f"query damaged {name}")
        cases.run(["batch", inp, "-o", damaged, "-j", "1", "-q"], names=[str(damaged), name], work=tmp_path,
                  what=f"batch damaged {name}")
    cases.check()


# ------------------------------------------------------------------ kills and size limits
def _popen(argv: list, **kw) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.Popen([sys.executable, "-m", "cyclerkit", *map(str, argv)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, env=env, **kw)


def _kill_and_rerun(tmp_path: Path, argv_for, sig: int, delay_s: float | None, *, after: float = 0.0) -> list[str]:
    """Start the command, send *sig* after *delay_s* (None: *after* s once its temporary output folder
    appears, i.e. during the write), then run it again to completion: the second run must succeed and
    leave exactly what an uninterrupted run leaves (no trace of the killed one)."""
    out = tmp_path / "out"
    p = _popen(argv_for(out))
    if delay_s is None:
        deadline = time.monotonic() + 300
        while p.poll() is None and time.monotonic() < deadline and not list(tmp_path.glob(".out.*.tmp")):
            time.sleep(0.002)
        time.sleep(after)
    else:
        time.sleep(delay_s)
    if p.poll() is not None:
        return [f"the run ended (exit {p.returncode}) before the signal"]
    p.send_signal(sig)
    try:
        _, err = p.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        p.kill()
        return [f"did not stop within 120 s of signal {sig}"]
    bad = []
    if sig == signal.SIGTERM and p.returncode not in (0, 130):
        bad.append(f"SIGTERM: exit {p.returncode}: {err.decode()[-300:]}")
    if sig == signal.SIGTERM and any(q.name.startswith(".") for q in tmp_path.iterdir()):
        bad.append(f"SIGTERM left {[q.name for q in tmp_path.iterdir() if q.name.startswith('.')]}")
    from cyclerkit._io import read_manifest

    def complete() -> list[str]:
        listed = set(read_manifest(out))
        on_disk = {str(q.relative_to(out)) for q in out.rglob("*") if q.is_file() and q.name != "manifest.json"}
        return [] if listed == on_disk and listed else [f"output folder holds {sorted(on_disk ^ listed)} beyond "
                                                        "or short of its manifest"]
    if out.exists():  # the kill came after the folder was moved into place: it must be whole
        bad += [f"after the kill: {b}" for b in complete()]
    r = subprocess.run([sys.executable, "-m", "cyclerkit", *map(str, argv_for(out))], capture_output=True,
                       text=True, env=dict(os.environ, PYTHONPATH=str(REPO)), timeout=600)
    if r.returncode != 0:
        bad.append(f"rerun exit {r.returncode}: {r.stderr[-300:]}")
    left = [q.name for q in tmp_path.rglob(".*")]
    if left:
        bad.append(f"after the rerun, temporaries left: {left}")
    return bad + complete()


def _characterise_argv(src: Path):
    return lambda out: ["characterise", src, "--temperature", "25", "--no-plots", "-o", out, "-q"]


@pytest.mark.parametrize("sig", [signal.SIGKILL, pytest.param(signal.SIGTERM, marks=pytest.mark.slow)])
def test_characterise_killed_while_writing_leaves_no_trace(tmp_path, hppc_csv, sig):
    """The signal lands while the outputs are being written (the temporary output folder exists)."""
    bad = _kill_and_rerun(tmp_path, _characterise_argv(hppc_csv), sig, None, after=0.01)
    assert not bad, bad


@pytest.mark.slow
def test_characterise_killed_at_random_points(tmp_path, hppc_csv):
    """Twelve SIGTERM / SIGKILL at seeded random points over a whole run (read, fits, write)."""
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "cyclerkit", *map(str, _characterise_argv(hppc_csv)(tmp_path / "ref"))],
                       capture_output=True, env=dict(os.environ, PYTHONPATH=str(REPO)), timeout=600)
    assert r.returncode == 0, r.stderr
    whole_s = time.perf_counter() - t0
    shutil.rmtree(tmp_path / "ref")
    rng = np.random.default_rng(12)
    bad = []
    for k in range(12):
        work = _case_dir(tmp_path, k)
        sig = (signal.SIGTERM, signal.SIGKILL)[k % 2]
        f = float(rng.uniform(0.1, 0.98))
        bad += [f"kill {k} ({sig.name} at {f:.2f} of {whole_s:.1f} s): {b}"
                for b in _kill_and_rerun(work, _characterise_argv(hppc_csv), sig, f * whole_s)
                if not b.startswith("the run ended")]
    assert not bad, "\n".join(bad)


def _limited(max_bytes: int):
    import resource

    def pre():
        resource.setrlimit(resource.RLIMIT_FSIZE, (max_bytes, max_bytes))
    return pre


@pytest.mark.parametrize("cmd", ["convert", "simulate", pytest.param("characterise", marks=pytest.mark.slow)])
def test_file_size_limit_is_one_error_and_leaves_the_folder(tmp_path, base, cmd):
    """Under a file-size limit (ulimit -f: writes fail with EFBIG) a command exits 1 naming the output and
    leaves its output folder as it was."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("the user's own file")
    argv = {"convert": [REPO / "sample_data" / "nissan_leaf" / "NissanLeaf-cell-Low-Current-HPPC-25C-2.csv",
                        "-o", out / "big.bdf.parquet"],
            "characterise": [base["hppc"], "--temperature", "25", "-o", out, "--no-plots"],
            "simulate": ["--cycle", "udds", "-o", out, "--no-plots"]}[cmd]
    p = _popen([cmd, *argv], preexec_fn=_limited(4096))
    _, err = p.communicate(timeout=600)
    err = err.decode()
    lines = [ln for ln in err.splitlines() if ln.startswith("cyclerkit: error:")]
    assert p.returncode == 1 and len(lines) == 1, err
    assert str(out) in lines[0] and ("size limit" in lines[0] or "too large" in lines[0].lower()), lines[0]
    assert sorted(q.name for q in out.iterdir()) == ["keep.txt"]
    assert not [q.name for q in tmp_path.rglob(".*")]


# ------------------------------------------------------------------ report (once the command exists)
def _has_command(name: str) -> bool:
    import importlib.util
    return importlib.util.find_spec(f"cyclerkit.commands.{name}") is not None


@pytest.mark.skipif(not _has_command("report"), reason="cyclerkit report not on this branch yet")
def test_report_of_damaged_folders(tmp_path, base):
    """Each file of a simulate + procedure folder damaged in turn: the report is written (the damaged file
    listed, a warning) or refused on one line; never a traceback, no temporary left."""
    cases = Cases("report")
    src = tmp_path / "src"
    shutil.copytree(base["sim"], src)
    for f in (base["proc"]).iterdir():
        if f.name != "manifest.json":
            shutil.copy(f, src / f.name)
    rng = np.random.default_rng(13)
    k = 0
    for f in sorted(p for p in src.iterdir() if p.is_file()):
        for m in _text_or_binary_mutations(f.read_bytes(), rng, 2):
            work = _case_dir(tmp_path / "cases", k)
            k += 1
            folder = work / "results"
            shutil.copytree(src, folder)
            (folder / f.name).write_bytes(m.data)
            cases.run(["report", folder, "--format", "html", "-o", work / "rep"], names=[f.name, str(folder)],
                      work=work, what=f"{f.name} {m.kind}")
    cases.check()
