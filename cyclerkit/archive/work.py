"""What a worker does with one file: hash it, read it, summarise its cycles,
write its BDF Parquet record, and return one catalogue row.

:func:`process_file` runs in a process-pool worker or on a Dask worker; it
takes and returns plain picklable values, holds one record at a time and
never raises for a bad file: the error becomes the row's ``error``.
"""
from __future__ import annotations

import hashlib
import math
import os
import resource
import time
from pathlib import Path
from typing import Any

import numpy as np

#: Hash of the content: BLAKE2b (stdlib, about twice SHA-256's speed here), 128-bit digest.
HASH_NAME = "blake2b-128"
_CHUNK = 1 << 20

#: Canonical temperature columns, for the catalogue's temperature range (cell first).
_TEMPERATURES = ("surface_temperature_celsius", "temperature_t1_celsius", "temperature_t2_celsius",
                 "temperature_t3_celsius", "temperature_t4_celsius", "ambient_temperature_celsius")

#: Vendor of each format family (prefix of the format name).
_VENDORS = {"arbin": "Arbin", "maccor": "Maccor", "neware": "Neware", "biologic": "BioLogic",
            "basytec": "BaSyTec", "novonix": "Novonix", "bitrode": "Bitrode", "bdf": "BDF",
            "parquet": None, "matlab": None, "generic": None}


def hash_file(path: str | os.PathLike) -> tuple[str, int]:
    """(hex digest, size in bytes) of *path*'s content (:data:`HASH_NAME`)."""
    h = hashlib.blake2b(digest_size=16)
    size = 0
    with open(path, "rb") as fh:
        while True:
            block = fh.read(_CHUNK)
            if not block:
                break
            size += len(block)
            h.update(block)
    return h.hexdigest(), size


def _peak_rss_MB() -> float:
    # ru_maxrss is in kilobytes on Linux (bytes on macOS)
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / 1024.0 if os.uname().sysname != "Darwin" else r / 2**20


def _finite(x) -> float | None:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def vendor_of(fmt: str | None) -> str | None:
    """Cycler vendor of a format name (``"maccor_txt"`` -> ``"Maccor"``)."""
    if not fmt:
        return None
    return _VENDORS.get(fmt.split("_")[0], fmt.split("_")[0].capitalize())


def summarise(df, meta) -> dict[str, Any]:
    """The per-file catalogue fields of one read record."""
    t = df["test_time_second"].to_numpy(dtype="float64")
    dt = np.diff(t)
    dt = dt[np.isfinite(dt) & (dt > 0)]
    tmin = tmax = None
    for c in _TEMPERATURES:
        if c in df:
            v = df[c].to_numpy(dtype="float64")
            if np.isfinite(v).any():
                tmin, tmax = _finite(np.nanmin(v)), _finite(np.nanmax(v))
                break
    start = meta.start_time_utc
    if start is None and "unix_time_second" in df and len(df) and np.isfinite(df["unix_time_second"].iloc[0]):
        import datetime as _dt
        start = _dt.datetime.fromtimestamp(float(df["unix_time_second"].iloc[0]), tz=_dt.timezone.utc)
    return {
        "format": meta.format,
        "cycler": vendor_of(meta.format),
        "software_version": meta.software_version,
        "channel": None if meta.channel is None else str(meta.channel),
        "cell_id": None if meta.cell_id is None else str(meta.cell_id),
        "start_time_utc": None if start is None else start.isoformat(),
        "duration_s": _finite(t[-1] - t[0]) if len(t) else None,
        "n_rows": int(len(df)),
        "sampling_median_s": _finite(np.median(dt)) if dt.size else None,
        "temperature_min_C": tmin,
        "temperature_max_C": tmax,
        "warnings": list(meta.warnings),
    }


def process_file(path: str, output: str, *, tz: str = "UTC", compression: str = "zstd",
                 threads: int | None = 1) -> dict[str, Any]:
    """Hash, read, summarise and convert one file.

    Parameters
    ----------
    path
        The export.
    output
        Where its BDF Parquet record goes (``<name>.bdf.parquet``), written atomically.
    tz
        Time zone of naive timestamps in the file.
    compression
        Parquet codec of the record.
    threads
        Threads of pyarrow's pool while this file is read (restored after; None
        leaves it alone).  One: the batch's parallelism is its workers, and a
        worker that also ran pyarrow's multi-threaded CSV reader would compete
        with the others for the same cores.

    Returns
    -------
    dict
        ``key`` (the content hash; ``unreadable:<path>`` if the file cannot be
        read), ``hash``, ``path``, ``size_bytes``, ``mtime_ns``, ``status``
        (``ok`` / ``failed``), ``error``, ``output`` (None when failed), the fields
        of :func:`summarise`, ``cycles`` (column -> list of per-cycle values), ``cycle_source``,
        ``n_cycles``, and ``seconds`` / ``peak_rss_MB`` (worker figures, not catalogued).
    """
    import pyarrow as pa
    previous = pa.cpu_count()
    if threads and threads != previous:
        pa.set_cpu_count(threads)
    try:
        return _process(path, output, tz=tz, compression=compression)
    finally:
        if threads and threads != previous:
            pa.set_cpu_count(previous)


def _process(path: str, output: str, *, tz: str, compression: str) -> dict[str, Any]:
    t0 = time.perf_counter()
    row: dict[str, Any] = {"path": path, "output": None, "status": "failed", "error": None, "cycles": {},
                           "warnings": [], "cycle_source": None, "n_cycles": 0}
    try:
        st = os.stat(path)
        row["mtime_ns"] = int(st.st_mtime_ns)
        digest, size = hash_file(path)
    except OSError as exc:
        row.update(key=f"unreadable:{path}", hash=None, size_bytes=None, mtime_ns=row.get("mtime_ns"),
                   error=f"{path}: cannot be read: {exc.strerror or exc}")
        return _done(row, t0)
    row.update(key=digest, hash=digest, size_bytes=size)
    try:
        from ..characterisation.cycles import cycles
        from ..errors import CyclerkitError
        from ..parsers import read
        from ..parsers.parquet import write_parquet
        try:
            df, meta = read(path, tz=tz)
            row.update(summarise(df, meta))
            cyc = cycles(df)
            write_parquet(df, meta, output, compression=compression)
            del df
            row["output"] = output
            row["cycles"] = {c: cyc[c].tolist() for c in cyc.columns}  # columnar: small to pickle
            row["cycle_source"] = cyc.attrs.get("cycle_source")
            row["n_cycles"] = int(len(cyc))
            row["status"] = "ok"
        except CyclerkitError as exc:
            row["error"] = str(exc)
    except (KeyboardInterrupt, SystemExit):
        raise
    except Exception as exc:  # noqa: BLE001 - failure isolation: a bad file never stops the batch
        row["error"] = f"{path}: internal error ({type(exc).__name__}: {exc}); please report it with the file"
    return _done(row, t0)


def _done(row: dict[str, Any], t0: float) -> dict[str, Any]:
    row["seconds"] = time.perf_counter() - t0
    row["peak_rss_MB"] = _peak_rss_MB()
    row["pid"] = os.getpid()
    return row


def output_name(relative: str) -> str:
    """Record path (relative to the catalogue's ``records/``) of a file found
    at *relative* under its root: the folder tree mirrored, the whole source
    name kept (Maccor numbers files by extension: ``run.001``, ``run.002``)
    and ``.bdf.parquet`` appended, the extension BDF's validator accepts."""
    rel = Path(relative)
    return str(rel.with_name(rel.name + ".bdf.parquet").as_posix())


__all__ = ["process_file", "hash_file", "summarise", "output_name", "vendor_of", "HASH_NAME"]
