"""cyclerkit batch: discovery, catalogue contents, incremental reruns,
duplicates and bad input inside an archive."""
from __future__ import annotations

import builtins
import functools
import os
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cyclerkit.archive import batch, iter_exports, query, sniff

ARBIN_HEADER = ("Data Point,Date Time,Test Time (s),Step Time (s),Cycle Index,Step Index,Current (A),Voltage (V),"
                "Power (W),Charge Capacity (Ah),Discharge Capacity (Ah)")


# ----------------------------------------------------------------------------- a small archive

@functools.lru_cache(maxsize=None)
def cycling_frame(n_cycles: int = 3, seed: int = 0) -> pd.DataFrame:
    """CC-CV charge / rest / CC discharge / rest cycles; cycle k discharges
    exactly 2.7 - 0.1 k Ah (known fade), 3 Ah NMC cell, coarse logging."""
    from cyclerkit.cell import synthetic as sy
    cell = sy.reference_cell("nmc", capacity_Ah=3.0, thermal=False)
    log = sy.LoggingConfig(rest_dt_s=60.0, active_dt_s=20.0, fast_dt_s=2.0, fast_window_s=4.0, seed=seed)
    run = sy.CyclerRun(cell, 25.0, soc0=0.3, logging=log)
    for k in range(1, n_cycles + 1):
        run.cycle = k
        run.cccv_charge(1.5, step_id=1, cutoff_A=0.3)
        run.rest(300.0, step_id=3)
        run.cc(-1.5, step_id=4, capacity_Ah=programmed_discharge_Ah(k), v_limit_V=2.5)
        run.rest(300.0, step_id=5)
    return run.frame()


def programmed_discharge_Ah(k: int) -> float:
    return 2.7 - 0.1 * k


def make_archive(root: Path, *, n_arbin: int = 3, n_maccor: int = 3, extras: bool = True) -> dict[str, Path]:
    """A lab folder: Arbin CSVs and Maccor texts in nested folders (same names
    in different folders), a BDF Parquet, and (with *extras*) the things an
    archive also holds.  Returns name -> path of the notable files."""
    from cyclerkit.parsers.writers import write_arbin_csv, write_maccor_txt, write_parquet
    from cyclerkit.schema import RecordMetadata
    out: dict[str, Path] = {}
    for k in range(n_arbin):
        p = root / "arbin" / f"2023-{k % 2}" / f"cell_{k}" / "run.csv"
        p.parent.mkdir(parents=True, exist_ok=True)
        write_arbin_csv(cycling_frame(2 + k % 2, seed=k), p)
        out[f"arbin{k}"] = p
    for k in range(n_maccor):
        p = root / "maccor" / f"chan{k}" / f"test.{k + 1:03d}"
        p.parent.mkdir(parents=True, exist_ok=True)
        write_maccor_txt(cycling_frame(2 + k % 2, seed=10 + k), p)
        out[f"maccor{k}"] = p
    p = root / "bdf" / "cell_A.bdf.parquet"
    p.parent.mkdir(parents=True, exist_ok=True)
    write_parquet(cycling_frame(3, seed=99), RecordMetadata(source_path="x", format="bdf", cell_id="A"), p)
    out["bdf"] = p
    if not extras:
        return out
    (root / "README.md").write_text("# Lab archive\n\nColumns:\n" + ARBIN_HEADER + "\n")
    (root / "docs").mkdir()
    (root / "docs" / "SOURCES.md").write_text("Arbin files start with\n```\n" + ARBIN_HEADER + "\n```\n")
    (root / "docs" / "notes.txt").write_text("Cell A1 was moved to chamber 3 on Monday, then back.\n")
    (root / "docs" / "photo.png").write_bytes(b"\x89PNG\r\n\x1a\n" + os.urandom(200))
    with zipfile.ZipFile(root / "docs" / "plan.docx", "w") as zf:
        zf.writestr("word/document.xml", "<w:document>test plan</w:document>")
    with zipfile.ZipFile(root / "docs" / "inventory.xlsx", "w") as zf:
        zf.writestr("xl/workbook.xml", "<workbook><sheets><sheet name='Cells'/></sheets></workbook>")
        zf.writestr("xl/sharedStrings.xml", "<sst><si><t>Cell</t></si><si><t>Owner</t></si></sst>")
    (root / ".hidden").mkdir()
    write_arbin_csv(cycling_frame(2, seed=0), root / ".hidden" / "run.csv")
    bad = root / "bad"
    bad.mkdir()
    (bad / "empty.csv").write_bytes(b"")
    (bad / "junk.csv").write_bytes(bytes(np.random.default_rng(1).integers(0, 256, 4096, dtype=np.uint8)))
    src = out["arbin0"].read_bytes()
    (bad / "truncated.csv").write_bytes(src[: len(src) // 2])  # cut mid-row
    (bad / "header_only.csv").write_bytes(src[: src.index(b"\n") + 1])
    out.update(empty=bad / "empty.csv", junk=bad / "junk.csv", truncated=bad / "truncated.csv",
               header_only=bad / "header_only.csv")
    dup = root / "copies" / "run_copy.csv"
    dup.parent.mkdir()
    shutil.copy(out["arbin1"], dup)
    out["dup"] = dup
    # a link back to the archive's root (a loop), a second link into it, a file link loop, a broken link
    os.symlink(root, root / "copies" / "loop")
    os.symlink(root / "maccor", root / "copies" / "maccor_link")
    os.symlink(root / "copies" / "b.csv", root / "copies" / "a.csv")
    os.symlink(root / "copies" / "a.csv", root / "copies" / "b.csv")
    os.symlink(root / "nowhere.csv", root / "copies" / "broken.csv")
    return out


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    root = tmp_path_factory.mktemp("lab")
    return root, make_archive(root)


@pytest.fixture(scope="module")
def catalogue(archive, tmp_path_factory):
    root, files = archive
    out = tmp_path_factory.mktemp("cat") / "catalogue"
    return batch([root], out, jobs=1), out


# ----------------------------------------------------------------------------- discovery

def test_discovery_keeps_exports_and_skips_the_rest(archive):
    root, files = archive
    found = {f.relative for f in iter_exports([root])}
    for key in ("arbin0", "arbin1", "arbin2", "maccor0", "maccor1", "maccor2", "bdf", "dup",
                "empty", "junk", "truncated", "header_only"):
        assert files[key].relative_to(root).as_posix() in found, key
    # the loop is not followed (each file once through it at most), the second link to maccor/ is skipped
    assert not any(f.startswith("copies/loop/") for f in found)
    assert not any(f.startswith("copies/maccor_link/") for f in found)
    for skipped in ("README.md", "docs/SOURCES.md", "docs/notes.txt", "docs/photo.png", "docs/plan.docx",
                    "docs/inventory.xlsx", ".hidden/run.csv", "copies/a.csv", "copies/b.csv", "copies/broken.csv"):
        assert skipped not in found, skipped
    assert sniff(root / "README.md") and sniff(root / "docs" / "inventory.xlsx")


def test_include_exclude_and_real_exports(archive, tmp_path):
    root, files = archive
    only = {f.relative for f in iter_exports([root], include=["*.csv"], exclude=["bad/*", "copies"])}
    assert only == {files[f"arbin{k}"].relative_to(root).as_posix() for k in range(3)}
    flat = {f.relative for f in iter_exports([root / "arbin" / "2023-0" / "cell_0"], recursive=False)}
    assert flat == {"run.csv"}


def test_sniff_takes_every_real_export(shared_data):
    """Every file of the real corpus that the parsers read is kept; its
    SOURCES.md (which quotes header lines) and the per-cycle summary are not."""
    from cyclerkit.parsers import read
    real = shared_data / "real_exports"
    for p in sorted(x for x in real.rglob("*") if x.is_file()):
        try:
            read(p)
            readable = True
        except Exception:  # noqa: BLE001
            readable = False
        if readable:
            assert sniff(p) is None, p
    assert sniff(real / "SOURCES.md") is not None


# ----------------------------------------------------------------------------- the catalogue

def test_catalogue_rows_and_records(archive, catalogue):
    root, files = archive
    cat, out = catalogue
    f = cat.files.set_index("path")
    ok = f[f["status"] == "ok"]
    # 3 Arbin + 3 Maccor + 1 BDF + the truncated Arbin (read with its damaged line dropped)
    assert len(ok) == 8
    assert cat.done == 9 and cat.failed == 3  # 8 contents + the duplicate path; empty, junk, header-only
    # the duplicate is one row listing both paths
    row = f.loc[str(min(files["arbin1"], files["dup"]))]
    assert sorted(row["paths"]) == sorted([str(files["arbin1"]), str(files["dup"])]) and row["n_paths"] == 2
    # same-named files in different folders keep their own records (tree mirrored, full name kept)
    outs = ok["output"].tolist()
    assert len(set(outs)) == len(outs)
    assert f"records/{root.name}/arbin/2023-0/cell_0/run.csv.bdf.parquet" in outs
    assert f"records/{root.name}/maccor/chan0/test.001.bdf.parquet" in outs
    assert all((out / o).exists() and o.endswith(".bdf.parquet") for o in outs)
    assert sorted(p.relative_to(out).as_posix() for p in (out / "records").rglob("*.bdf.parquet")) == sorted(outs)
    assert ok.loc[str(files["arbin0"]), "format"] == "arbin_csv"
    assert ok.loc[str(files["arbin0"]), "cycler"] == "Arbin"
    assert ok.loc[str(files["maccor0"]), "cycler"] == "Maccor"
    assert ok.loc[str(files["bdf"]), "cell_id"] == "A"
    # figures against the generated records
    df = cycling_frame(2, seed=0)
    r = ok.loc[str(files["arbin0"])]
    assert r["n_rows"] == len(df)
    assert r["duration_s"] == pytest.approx(df["test_time_second"].iloc[-1] - df["test_time_second"].iloc[0],
                                            abs=1e-3)
    assert r["size_bytes"] == files["arbin0"].stat().st_size and len(r["hash"]) == 32
    assert ok.loc[str(files["truncated"]), "n_warnings"] >= 1


def test_records_read_back_equal_to_the_source(archive, catalogue):
    from cyclerkit.parsers import read
    root, files = archive
    cat, out = catalogue
    f = cat.files.set_index("path")
    for key in ("arbin2", "maccor1"):
        src, _ = read(files[key])
        rec, meta = read(out / f.loc[str(files[key]), "output"])
        assert meta.format == f.loc[str(files[key]), "format"]
        for c in ("test_time_second", "voltage_volt", "current_ampere"):
            np.testing.assert_array_equal(rec[c].to_numpy(), src[c].to_numpy())


def test_cycles_table_recovers_the_programmed_discharge(archive, catalogue):
    root, files = archive
    cat, out = catalogue
    cyc = cat.cycles
    for key in ("arbin0", "arbin1", "maccor0", "maccor1", "bdf"):
        rows = cyc[cyc["path"] == str(min(files[key], files["dup"]) if key == "arbin1" else files[key])]
        rows = rows[rows["discharge_capacity_Ah"] > 0.5]
        assert len(rows) >= 2, key
        want = [programmed_discharge_Ah(int(k)) for k in rows["cycle"]] if key != "maccor0" else \
            [programmed_discharge_Ah(int(k)) for k in rows["cycle"]]
        np.testing.assert_allclose(rows["discharge_capacity_Ah"], want, rtol=5e-3, err_msg=key)
        np.testing.assert_allclose(rows["capacity_retention"], np.array(want) / want[0], rtol=5e-3)


def test_failed_files_are_rows_with_their_error(archive, catalogue):
    root, files = archive
    cat, out = catalogue
    f = cat.files.set_index("path")
    assert "empty" in f.loc[str(files["empty"]), "error"]
    assert "binary" in f.loc[str(files["junk"]), "error"]
    assert f.loc[str(files["header_only"]), "status"] == "failed"
    for key in ("empty", "junk", "header_only"):
        assert pd.isna(f.loc[str(files[key]), "output"])
        assert str(files[key]) in f.loc[str(files[key]), "error"]


def test_duckdb_and_query(archive, catalogue):
    root, files = archive
    cat, out = catalogue
    import duckdb
    con = duckdb.connect(str(out / "catalogue.duckdb"), read_only=True)
    n = con.execute("select count(*) from files where status = 'ok'").fetchone()[0]
    per = con.execute("select path, max(cycle) from cycles group by path order by path").fetchall()
    con.close()
    assert n == 8
    assert dict(per)[str(files["arbin0"])] == 2 and dict(per)[str(files["arbin1"])] == 3
    got = query(out, "select count(*) as n from paths")
    assert got["n"].item() == cat.files["n_paths"].sum()
    assert cat.query("select cycler, count(*) as n from files where status='ok' group by cycler "
                     "order by cycler")["n"].tolist() == [4, 1, 3]  # Arbin (3 + truncated; the copy is no row), BDF, Maccor


# ----------------------------------------------------------------------------- reruns

def _tables(out: Path) -> dict[str, pd.DataFrame]:
    return {t: pd.read_parquet(out / f"{t}.parquet") for t in ("files", "cycles", "paths")}


def assert_same_catalogue(a: Path, b: Path) -> None:
    ta, tb = _tables(a), _tables(b)
    for name in ta:
        pd.testing.assert_frame_equal(ta[name], tb[name], check_like=False, obj=name)
    ra = sorted(p.relative_to(a).as_posix() for p in (a / "records").rglob("*") if p.is_file())
    rb = sorted(p.relative_to(b).as_posix() for p in (b / "records").rglob("*") if p.is_file())
    assert ra == rb


def test_rerun_skips_everything_and_changes_nothing(archive, catalogue):
    root, files = archive
    cat, out = catalogue
    before = _tables(out)
    again = batch([root], out, jobs=1)
    assert (again.done, again.failed) == (0, 0)
    assert again.skipped == cat.done + cat.failed  # every catalogued path, the duplicate too
    after = _tables(out)
    for name in before:
        pd.testing.assert_frame_equal(before[name], after[name])


def test_incremental_new_changed_and_duplicate_files(tmp_path):
    root = tmp_path / "lab"
    files = make_archive(root, n_arbin=2, n_maccor=1, extras=False)
    out = tmp_path / "cat"
    first = batch([root], out, jobs=1)
    assert first.done == 4
    from cyclerkit.parsers.writers import write_arbin_csv
    new = root / "arbin" / "2024" / "run.csv"
    new.parent.mkdir()
    write_arbin_csv(cycling_frame(3, seed=7), new)
    write_arbin_csv(cycling_frame(3, seed=8), files["arbin0"])    # changed content at a known path
    shutil.copy(files["maccor0"], root / "maccor" / "again.001")  # a new path of known content
    second = batch([root], out, jobs=1)
    assert (second.done, second.skipped) == (3, 3)
    f = second.files.set_index("path")
    assert len(f) == 5  # 2 Arbin + new + Maccor (2 paths) + BDF; the old content of arbin0 is gone
    # the row (and its record) is named after the smallest of its paths, whatever the order of discovery
    m = f.loc[str(root / "maccor" / "again.001")]
    assert m["n_paths"] == 2 and str(files["maccor0"]) in m["paths"]
    assert m["output"] == "records/lab/maccor/again.001.bdf.parquet" and (out / m["output"]).exists()
    assert not (out / "records/lab/maccor/chan0/test.001.bdf.parquet").exists()
    assert f.loc[str(files["arbin0"]), "n_cycles"] == 3
    # a fresh catalogue of the same archive is the same catalogue
    fresh = tmp_path / "fresh"
    batch([root], fresh, jobs=2)
    assert_same_catalogue(out, fresh)


def test_unreadable_file_is_a_row_and_is_retried(tmp_path, monkeypatch):
    """Tests run as root, who can read anything: a PermissionError is emulated
    by a patched open() for one file (the batch runs in this process)."""
    root = tmp_path / "lab"
    files = make_archive(root, n_arbin=2, n_maccor=0, extras=False)
    target = str(files["arbin1"])
    real_open = builtins.open

    def guarded(file, *args, **kwargs):
        if str(file) == target:
            raise PermissionError(13, "Permission denied", target)
        return real_open(file, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", guarded)
    out = tmp_path / "cat"
    cat = batch([root], out, jobs=1)
    f = cat.files.set_index("path")
    assert cat.failed == 1 and f.loc[target, "status"] == "failed"
    assert "Permission denied" in f.loc[target, "error"] and pd.isna(f.loc[target, "hash"])
    monkeypatch.setattr(builtins, "open", real_open)
    again = batch([root], out, jobs=1)
    assert (again.done, again.failed) == (1, 0)
    f = again.files.set_index("path")
    assert f.loc[target, "status"] == "ok" and len(f) == 3


def test_characterise_groups_cells(tmp_path):
    """Two pulse tests of one synthetic cell at 10 and 40 degC, named in a CSV
    table; the cell's parameters.json is listed in the cells table, fitted
    from the two records at the table's temperatures."""
    from cyclerkit.cell import synthetic as sy
    from cyclerkit.parsers.writers import write_parquet
    from cyclerkit.schema import RecordMetadata
    cell = sy.reference_cell("nmc", capacity_Ah=3.0, thermal=False)
    root = tmp_path / "lab"
    root.mkdir()
    for t in (10.0, 40.0):
        df = sy.hppc_test(cell, t, logging=sy.LoggingConfig(seed=int(t)))
        write_parquet(df, RecordMetadata(source_path="x", format="bdf"), root / f"hppc_{t:.0f}C.bdf.parquet")
    table = tmp_path / "cells.csv"
    table.write_text("file,cell_id,temperature_C\nhppc_10C.bdf.parquet,N1,10\nhppc_40C.bdf.parquet,N1,40\n")
    out = tmp_path / "cat"
    cat = batch([root], out, jobs=1, characterise=table)
    cells = cat.cells
    assert cat.cells_done == 1 and list(cells["cell_id"]) == ["N1"]
    row = cells.iloc[0]
    assert row["status"] == "ok" and row["n_files"] == 2
    import json
    params = json.loads((out / row["parameters_json"]).read_text())
    # the cell was fitted from its two records at the two table temperatures
    assert sorted(t["temperature_C"] for t in params["tables"]) == [10.0, 40.0]
    assert params["capacity_Ah"] == pytest.approx(3.0, rel=0.05)
    assert "arrhenius" in params and params["arrhenius"]["ea_J_per_mol"] > 0
    assert sorted(Path(f).name for f in params["source_files"]) == ["hppc_10C.bdf.parquet.bdf.parquet",
                                                                  "hppc_40C.bdf.parquet.bdf.parquet"]
    assert query(out, "select count(*) as n from cells where status = 'ok'")["n"].item() == 1
    again = batch([root], out, jobs=1, characterise=table)
    assert again.cells_done == 0 and again.cells.equals(cells)  # unchanged inputs: not redone


def test_usage_errors(tmp_path):
    import cyclerkit
    from cyclerkit.errors import UsageError
    # cyclerkit.batch is the function (the wing is cyclerkit.archive)
    with pytest.raises(UsageError, match="no such file"):
        cyclerkit.batch([tmp_path / "nope"], tmp_path / "cat")
    assert cyclerkit.cycles is __import__("cyclerkit.characterisation.cycles", fromlist=["cycles"]).cycles
    with pytest.raises(UsageError, match="--jobs"):
        batch([tmp_path], tmp_path / "cat", jobs=0)
    with pytest.raises(UsageError, match="not a catalogue"):
        query(tmp_path, "select 1")
    with pytest.raises(UsageError, match="IANA"):
        batch([tmp_path], tmp_path / "cat", tz="Mars/Olympus")


def test_one_batch_per_catalogue_and_stale_temporaries(tmp_path):
    """A second batch on a locked catalogue is refused; temporaries a killed
    run left (records, journal, DuckDB's) are removed by the next run."""
    import fcntl

    from cyclerkit.errors import OutputError
    root = tmp_path / "lab"
    make_archive(root, n_arbin=1, n_maccor=0, extras=False)
    out = tmp_path / "cat"
    batch([root], out, jobs=1)
    stale = [out / "journal" / ".00000009-chunk.parquet.abc.tmp", out / ".catalogue.duckdb.x1.tmp.wal",
             out / "records" / "lab" / "arbin" / ".run.csv.bdf.parquet.zz.tmp"]
    for p in stale:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"PAR1 half")
    with open(out / ".lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        with pytest.raises(OutputError, match="another cyclerkit batch"):
            batch([root], out, jobs=1)
    again = batch([root], out, jobs=1)
    assert again.skipped == 2 and not any(p.exists() for p in stale)


def test_command_line(archive, tmp_path, capsys):
    import json

    from cyclerkit.cli import main
    root, files = archive
    out = tmp_path / "cat"
    assert main(["batch", str(root), "-o", str(out), "--jobs", "1", "--exclude", "bad/*"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("batch: 8 done, 0 skipped, 0 failed")  # 7 contents, one of them twice
    assert main(["batch", str(root), "-o", str(out), "-j", "1", "--exclude", "bad/*", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["done"], summary["skipped"], summary["failed"]) == (0, 8, 0)
    assert main(["query", str(out), "select count(*) as n from files", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["rows"] == [{"n": 7}]
    assert main(["query", str(out), "select path, n_cycles from files order by path", "--max-rows", "2"]) == 0
    text = capsys.readouterr().out
    assert "n_cycles" in text and "5 more rows" in text
    assert main(["query", str(out), "select nope from files"]) == 2
    with pytest.raises(SystemExit) as e:
        main(["batch", str(root), "-o", str(out), "--jobs", "0"])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        main(["batch", str(root), "-o", str(out), "--scheduler", "127.0.0.1:8786"])
    assert e.value.code == 2


def test_journal_commit_order(tmp_path):
    """A chunk is its cycles part then its file-rows part (the commit): a cycles
    part left without its chunk by a kill is ignored, later parts win, tombstones
    remove, a snapshot supersedes everything before it."""
    import pyarrow.parquet as pq

    from cyclerkit.archive.store import Journal, cycles_table
    from cyclerkit.characterisation.cycles import CYCLE_COLUMNS

    def cyc(n, q):
        return {c: ([*range(1, n + 1)] if c in ("cycle", "n_rows") else [q] * n) for c in CYCLE_COLUMNS}

    def row(key, path):
        return {"key": key, "hash": key, "path": path, "status": "ok",
                "path_stats": {path: {"size_bytes": 1, "mtime_ns": 2, "output": None}}}

    j = Journal(tmp_path)
    j.append([row("a", "/x/a"), row("b", "/x/b")], cycles_table([("a", cyc(2, 1.0)), ("b", cyc(3, 2.0))]))
    # a killed run: cycles part 2 written, its chunk never
    pq.write_table(cycles_table([("a", cyc(5, 9.0))]), tmp_path / "journal" / "00000002-cycles.parquet")
    j = Journal(tmp_path)
    assert j.seq == 2
    j.append([row("b", "/x/b2") | {"path_stats": {"/x/b": {}, "/x/b2": {}}}, {"key": "a", "deleted": True}])
    state = j.load()
    assert sorted(state) == ["b"] and sorted(state["b"]["path_stats"]) == ["/x/b", "/x/b2"]
    assert "cycles" not in state["b"]  # per-cycle rows stay on disk
    c = j.cycles(state)
    assert c["key"].to_pylist() == ["b"] * 3 and c["discharge_capacity_Ah"].to_pylist() == [2.0] * 3
    # the uncommitted part's cycles of "a" (5 of 9.0) are not seen; the committed ones are
    assert j.cycles(["a"])["discharge_capacity_Ah"].to_pylist() == [1.0, 1.0]
    j.compact(state)
    names = sorted(p.name for p in (tmp_path / "journal").iterdir())
    assert names == ["00000004-cycles.parquet", "00000004-snapshot.parquet"]
    j = Journal(tmp_path)
    assert sorted(j.load()) == ["b"] and j.cycles(["b"]).num_rows == 3
