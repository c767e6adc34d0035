"""Parse-speed benchmark (issue 2).

Writes a synthetic Arbin CSV and a Maccor MIMS text export of N rows
(default 2,000,000), then times, in the same process:

* ``pyarrow.csv.read_csv`` of the raw file (all columns; the practical floor),
* ``cyclerkit.read`` to the canonical DataFrame,
* re-reading the converted Parquet file,

and prints rows/s and the ratios.  Peak memory of each read is measured in
a fresh child process (``ru_maxrss`` above the post-import baseline) and
compared with the size of the final DataFrame.

Targets: Arbin <= 1.5x and Maccor <= 2x the raw pyarrow read; peak memory
< 3x the final frame; Parquet re-read >= 10x faster than parsing.

Usage: ``python benchmarks/parse_speed.py [--rows N] [--repeat K]``
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd


def synthetic_frame(n: int, seed: int = 0) -> pd.DataFrame:
    """A pulse/rest-like record: steps of 500 rows alternating rest,
    discharge, rest, charge; 1 s sampling."""
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype="float64")
    step = (np.arange(n) // 500) % 4
    current = np.select([step == 1, step == 3], [-2.5, 1.5], 0.0)
    voltage = 3.7 + 0.05 * np.sin(t / 5000.0) + current * 0.02 + rng.normal(0, 2e-4, n)
    return pd.DataFrame({"test_time_second": t, "voltage_volt": voltage, "current_ampere": current,
                         "step_id": (np.arange(n) // 500) % 4 + 1, "cycle_count": np.arange(n) // 2000 + 1})


def _raw_read(path: Path, kind: str):
    import pyarrow.csv as pacsv
    if kind == "arbin":
        return pacsv.read_csv(path)
    return pacsv.read_csv(path, read_options=pacsv.ReadOptions(skip_rows=1),
                          parse_options=pacsv.ParseOptions(delimiter="\t"))


def _status_kb(key: str) -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    return 0


def _child(kind: str, path: str) -> None:
    """Child process: peak memory of one read, against the final frame size.

    Two figures: the heap peak (Python/numpy allocations seen by tracemalloc
    plus the peak of pyarrow's memory pool) and the growth of the peak RSS,
    which also counts the memory-mapped pages of the input file (page cache,
    not allocations)."""
    import tracemalloc

    import pyarrow as pa
    import cyclerkit.parsers as parsers
    import pyarrow.csv  # noqa: F401
    # ru_maxrss survives exec (it would report the parent's peak): use the
    # kernel's per-process high-water mark, reset after the imports
    with open("/proc/self/clear_refs", "w") as fh:
        fh.write("5")
    base_rss = _status_kb("VmRSS") * 1024
    pool = pa.default_memory_pool()
    tracemalloc.start()
    df, _ = parsers.read(path)
    _, py_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    peak_rss = _status_kb("VmHWM") * 1024
    print(json.dumps({"heap_peak_bytes": py_peak + pool.max_memory(), "rss_growth_bytes": peak_rss - base_rss,
                      "frame_bytes": int(df.memory_usage(deep=True).sum())}))


def _timeit(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=2_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--child", nargs=2, metavar=("KIND", "PATH"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        _child(*args.child)
        return

    from cyclerkit.parsers import read
    from cyclerkit.parsers.writers import write_arbin_csv, write_maccor_txt, write_parquet

    work = Path(tempfile.mkdtemp(prefix="cyclerkit-bench-"))
    df = synthetic_frame(args.rows)
    files = {"arbin": work / "bench_arbin.csv", "maccor": work / "bench_maccor.txt"}
    t0 = time.perf_counter()
    write_arbin_csv(df, files["arbin"])
    write_maccor_txt(df, files["maccor"])
    print(f"wrote {args.rows:,} rows per file in {time.perf_counter() - t0:.1f} s to {work}")
    targets = {"arbin": 1.5, "maccor": 2.0}
    print(f"{'file':8s} {'MB':>7s} {'raw pyarrow s':>14s} {'cyclerkit s':>12s} {'ratio':>6s} {'target':>7s} "
          f"{'rows/s':>12s} {'parquet s':>10s} {'speed-up':>9s} {'heap/frame':>11s} {'rss/frame':>10s}")
    for kind, path in files.items():
        # interleaved repeats, best of each: both see the same machine load
        raw_s, ck_s = np.inf, np.inf
        for _ in range(args.repeat):
            raw_s = min(raw_s, _timeit(lambda: _raw_read(path, kind), 1))
            ck_s = min(ck_s, _timeit(lambda: read(path), 1))
        frame, meta = read(path)
        assert len(frame) == args.rows, (len(frame), args.rows)
        pq_path = work / f"{kind}.parquet"
        write_parquet(frame, meta, pq_path)
        pq_s = _timeit(lambda: read(pq_path), args.repeat)
        child = subprocess.run([sys.executable, __file__, "--child", kind, str(path)], capture_output=True,
                               text=True, check=True, env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])})
        mem = json.loads(child.stdout.strip().splitlines()[-1])
        ratio_mem = mem["heap_peak_bytes"] / mem["frame_bytes"]
        ratio_rss = mem["rss_growth_bytes"] / mem["frame_bytes"]
        print(f"{kind:8s} {path.stat().st_size / 1e6:7.1f} {raw_s:14.3f} {ck_s:12.3f} {ck_s / raw_s:6.2f} "
              f"{targets[kind]:7.1f} {args.rows / ck_s:12,.0f} {pq_s:10.3f} {ck_s / pq_s:8.1f}x {ratio_mem:11.2f} "
              f"{ratio_rss:10.2f}")
    for p in list(files.values()) + [work / "arbin.parquet", work / "maccor.parquet"]:
        p.unlink(missing_ok=True)
    work.rmdir()


if __name__ == "__main__":
    main()
