"""``--characterise``: group catalogued files into cells and characterise each.

Grouping
--------
``"auto"``
    Files whose metadata names a cell (``cell_id``: Maccor barcode, BaSyTec
    cell name, ...) are one cell per name; :func:`cyclerkit.characterise`
    then groups them by their measured temperature.
A TOML table::

    [cells.A1]
    files = ["2023/A1/*_HPPC_*.txt", "2024/A1/*.res"]   # globs on the file paths
    temperatures_C = [25, 40]                            # optional: one per matched file, or one for all
    capacity_Ah = 3.0                                    # optional

A CSV table (one row per file; ``temperature_C`` and ``capacity_Ah`` optional)::

    file,cell_id,temperature_C
    2023/A1/run_25C.txt,A1,25
    2023/A1/run_40C.txt,A1,40

A glob or file name matches a catalogued path if it matches the whole
absolute path or its end (``2023/A1/*.txt`` matches ``/data/lab/2023/A1/x.txt``).

Each cell is characterised from the BDF Parquet records (not the originals:
they re-read ten times faster), as one task on the batch's executor; its
outputs go to ``cells/<cell id>/`` and its row to the ``cells`` table.  A
cell whose files (by hash) and options did not change since the last run is
not characterised again.
"""
from __future__ import annotations

import csv
import fnmatch
import hashlib
import json
import logging
import re
from pathlib import Path
from typing import Any

import pyarrow as pa

from .._progress import report
from ..errors import ConfigError
from .executors import make_executor

_log = logging.getLogger("cyclerkit")

CELL_FIELDS = [("cell_id", pa.string()), ("status", pa.string()), ("error", pa.string()),
               ("n_files", pa.int32()), ("paths", pa.list_(pa.string())), ("hashes", pa.list_(pa.string())),
               ("temperatures_C", pa.list_(pa.float64())), ("capacity_Ah", pa.float64()),
               ("parameters_json", pa.string()), ("n_flags", pa.int32()), ("input_key", pa.string())]


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "cell"


def _matches(path: str, pattern: str) -> bool:
    return fnmatch.fnmatch(path, pattern) or fnmatch.fnmatch(path, "*/" + pattern.lstrip("./"))


def load_groups(spec: str | Path, state: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Cell id -> ``{"keys": [...], "temperatures_C": [...] or None, "capacity_Ah": ...}``."""
    ok = {k: r for k, r in state.items() if r.get("status") == "ok" and r.get("output")}
    groups: dict[str, dict[str, Any]] = {}
    if str(spec) == "auto":
        for k, r in sorted(ok.items(), key=lambda kv: kv[1]["path"]):
            if r.get("cell_id"):
                groups.setdefault(str(r["cell_id"]), {"keys": [], "temperatures_C": None,
                                                      "capacity_Ah": None})["keys"].append(k)
        return groups
    p = Path(spec)
    if not p.exists():
        raise ConfigError(f"--characterise {p}: no such file (give 'auto' or a TOML / CSV table of cells)")

    def match(pattern: str) -> list[str]:
        return [k for k, r in sorted(ok.items(), key=lambda kv: kv[1]["path"])
                if any(_matches(path, pattern) for path in r["path_stats"])]

    if p.suffix.lower() == ".toml":
        try:
            import tomllib
        except ImportError:  # Python 3.10
            import tomli as tomllib
        try:
            doc = tomllib.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{p}: not a readable TOML file: {exc}") from None
        cells = doc.get("cells")
        if not isinstance(cells, dict) or not cells:
            raise ConfigError(f"{p}: expected [cells.<id>] tables with a 'files' list of globs")
        for cid, spec_c in cells.items():
            files = spec_c.get("files") if isinstance(spec_c, dict) else None
            if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
                raise ConfigError(f"{p}: [cells.{cid}] needs files = [\"glob\", ...]")
            keys = list(dict.fromkeys(k for f in files for k in match(f)))
            temps = spec_c.get("temperatures_C")
            if temps is not None:
                temps = [float(temps)] if isinstance(temps, (int, float)) else [float(t) for t in temps]
                if len(temps) not in (1, len(keys)):
                    raise ConfigError(f"{p}: [cells.{cid}] temperatures_C has {len(temps)} values for "
                                      f"{len(keys)} matched files (give one, or one per file)")
            cap = spec_c.get("capacity_Ah")
            groups[str(cid)] = {"keys": keys, "temperatures_C": temps,
                                "capacity_Ah": None if cap is None else float(cap)}
        return groups
    try:
        with open(p, newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, csv.Error, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: not a readable CSV table: {exc}") from None
    if not rows or not {"file", "cell_id"} <= set(rows[0]):
        raise ConfigError(f"{p}: expected a CSV header with columns file, cell_id (and optional "
                          "temperature_C, capacity_Ah)")
    for n, row in enumerate(rows, start=2):
        cid = (row.get("cell_id") or "").strip()
        if not cid:
            raise ConfigError(f"{p} line {n}: empty cell_id")
        g = groups.setdefault(cid, {"keys": [], "temperatures_C": [], "capacity_Ah": None})
        for k in match((row.get("file") or "").strip()):
            if k in g["keys"]:
                continue
            g["keys"].append(k)
            try:
                t = row.get("temperature_C")
                g["temperatures_C"].append(float(t) if t not in (None, "") else None)
                if row.get("capacity_Ah") not in (None, ""):
                    g["capacity_Ah"] = float(row["capacity_Ah"])
            except ValueError:
                raise ConfigError(f"{p} line {n}: temperature_C / capacity_Ah must be numbers") from None
    for g in groups.values():
        if not g["temperatures_C"] or any(t is None for t in g["temperatures_C"]):
            g["temperatures_C"] = None
    return groups


def characterise_cell(inputs: list[str], out_dir: str, *, temperatures_C=None, capacity_Ah=None) -> dict[str, Any]:
    """Task: characterise one cell from its records; returns the ``cells`` row fields."""
    from ..characterisation import characterise
    from ..errors import CyclerkitError
    try:
        result = characterise(inputs, temperatures_C=temperatures_C, capacity_Ah=capacity_Ah)
        result.write(out_dir)
        return {"status": "ok", "error": None, "temperatures_C": [float(t) for t in result.temperatures_C],
                "capacity_Ah": float(result.capacity_Ah), "n_flags": len(result.flags)}
    except CyclerkitError as exc:
        return {"status": "failed", "error": str(exc), "temperatures_C": None, "capacity_Ah": capacity_Ah,
                "n_flags": None}
    except (KeyboardInterrupt, SystemExit):
        raise
    except Exception as exc:  # noqa: BLE001 - one cell's failure never stops the batch
        return {"status": "failed", "error": f"internal error ({type(exc).__name__}: {exc})",
                "temperatures_C": None, "capacity_Ah": capacity_Ah, "n_flags": None}


def characterise_cells(folder: Path, state: dict[str, dict[str, Any]], spec, *, jobs=None, scheduler=None,
                       result=None, progress=None) -> pa.Table:
    """Characterise every cell of *spec* whose inputs changed; the ``cells`` table."""
    groups = load_groups(spec, state)
    previous: dict[str, dict[str, Any]] = {}
    if (folder / "cells.parquet").exists():
        import pyarrow.parquet as pq
        previous = {r["cell_id"]: r for r in pq.read_table(folder / "cells.parquet").to_pylist()}
    rows: dict[str, dict[str, Any]] = {}
    todo = []
    used: set[str] = set()
    for cid, g in sorted(groups.items()):
        keys = g["keys"]
        hashes = [state[k]["hash"] for k in keys]
        ikey = hashlib.blake2b(json.dumps([sorted(hashes), g["temperatures_C"], g["capacity_Ah"]]).encode(),
                               digest_size=16).hexdigest()
        name = _safe(cid)
        if name in used:  # two ids that differ only in characters a folder name cannot hold
            name += "-" + hashlib.blake2b(cid.encode(), digest_size=4).hexdigest()
        used.add(name)
        rel = f"cells/{name}"
        row = {"cell_id": cid, "n_files": len(keys), "paths": [state[k]["path"] for k in keys], "hashes": hashes,
               "parameters_json": None, "input_key": ikey, "temperatures_C": g["temperatures_C"],
               "capacity_Ah": g["capacity_Ah"], "n_flags": None}
        old = previous.get(cid)
        if old and old.get("input_key") == ikey and (old.get("status") != "ok" or (
                old.get("parameters_json") and (folder / old["parameters_json"]).exists())):
            rows[cid] = old
            continue
        if not keys:
            row.update(status="failed", error=f"cell {cid}: no catalogued file matches its entries")
            rows[cid] = row
            continue
        rows[cid] = row
        todo.append((cid, [str(folder / state[k]["output"]) for k in keys], rel, g))
    if todo:
        ex = make_executor(jobs, scheduler)
        try:
            futs = {ex.submit(characterise_cell, inputs, str(folder / rel), temperatures_C=g["temperatures_C"],
                              capacity_Ah=g["capacity_Ah"]): (cid, rel) for cid, inputs, rel, g in todo}
            pending, n = set(futs), 0
            while pending:
                done, pending = ex.wait_first(pending)
                for f in done:
                    cid, rel = futs[f]
                    try:
                        out = f.result()
                    except Exception as exc:  # noqa: BLE001
                        out = {"status": "failed", "error": f"the worker failed ({type(exc).__name__}: {exc})"}
                    rows[cid].update(out)
                    if out.get("status") == "ok":
                        rows[cid]["parameters_json"] = f"{rel}/parameters.json"
                    if result is not None:
                        if out.get("status") == "ok":
                            result.cells_done += 1
                        else:
                            result.cells_failed += 1
                            _log.info(f"batch: cell {cid} not characterised: {out.get('error')}")
                    n += 1
                    report(progress, f"cell {cid}", n, len(todo))
        finally:
            ex.close()
    ordered = [rows[c] for c in sorted(rows)]
    return pa.Table.from_pylist([{name: r.get(name) for name, _ in CELL_FIELDS} for r in ordered],
                                schema=pa.schema(CELL_FIELDS))


__all__ = ["load_groups", "characterise_cells", "characterise_cell"]
