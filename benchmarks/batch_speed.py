"""Batch-speed benchmark (issue 10).

Generates an archive of at least 500 files and 2 GB in mixed vendor layouts
(Arbin CSV, Maccor MIMS text, BDF CSV; nested folders) from synthetic
cycling records (:mod:`cyclerkit.cell.synthetic`, written with
:mod:`cyclerkit.parsers.writers`) in a temporary folder, then times in this
process:

* a first ``batch`` with ``jobs=1`` and with ``jobs=2`` (files/s, MB/s, their ratio),
* the peak resident memory of each worker process,
* a rerun with nothing new (target: under 5 % of the first run's time).

Everything is deleted afterwards (``--keep`` keeps it).  Figures taken on a
machine shared with other work are noisy: compare ratios from one run.

Usage: ``python benchmarks/batch_speed.py [--files N] [--gb G] [--jobs 1,2] [--dir TMP] [--keep]``
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def base_runs(hours_of_cycling: float = 30.0):
    """Two long cycling records (CC-CV charge, rest, 1C discharge, rest;
    1 s logging under current): the shapes every file is cut from."""
    from cyclerkit.cell import synthetic as sy
    runs = []
    for chem, cap in (("nmc", 3.0), ("lfp", 2.5)):
        cell = sy.reference_cell(chem, capacity_Ah=cap, thermal=True)
        log = sy.LoggingConfig(active_dt_s=1.0, rest_dt_s=5.0, fast_dt_s=0.1, fast_window_s=2.0, seed=0)
        run = sy.CyclerRun(cell, 25.0, soc0=0.5, logging=log)
        k = 0
        while run.t < hours_of_cycling * 3600.0:
            k += 1
            run.cycle = k
            run.cccv_charge(0.5 * cap, step_id=1, cutoff_A=0.05 * cap)
            run.rest(600.0, step_id=3)
            run.cc(-1.0 * cap, step_id=4, v_limit_V=cell.v_min_V)
            run.rest(600.0, step_id=5)
        runs.append(run)
    return runs


def make_archive(root: Path, n_files: int, target_bytes: float, progress=print) -> tuple[int, int]:
    """Write *n_files* exports totalling about *target_bytes* under *root*;
    returns (files, bytes)."""
    from cyclerkit.parsers.writers import write_arbin_csv, write_bdf_csv, write_maccor_txt
    frames = [r.frame() for r in base_runs()]
    # bytes per row of each layout, measured on a sample
    probe = root / ".probe"
    probe.mkdir(parents=True, exist_ok=True)
    writers = {"arbin": (write_arbin_csv, "csv"), "maccor": (write_maccor_txt, "{:03d}"),
               "bdf": (write_bdf_csv, "bdf.csv")}
    per_row = {}
    for name, (fn, _) in writers.items():
        p = probe / name
        fn(frames[0].iloc[:20000], p)
        per_row[name] = p.stat().st_size / 20000
    shutil.rmtree(probe)
    rows_per_file = int(target_bytes / n_files / np.mean(list(per_row.values())))
    total = 0
    rng = np.random.default_rng(1)
    t0 = time.perf_counter()
    for k in range(n_files):
        kind = ("arbin", "maccor", "bdf")[k % 3]
        # a window of a base record with fresh voltage noise: every file has its own content
        df = frames[k % 2]
        start = int(rng.integers(0, max(len(df) - rows_per_file, 1)))
        df = df.iloc[start:start + rows_per_file].copy()
        df["voltage_volt"] = np.round(df["voltage_volt"] + rng.normal(0, 2e-4, len(df)), 5)
        df["test_time_second"] = df["test_time_second"] - df["test_time_second"].iloc[0]
        fn, ext = writers[kind]
        folder = root / f"{2020 + k % 5}" / kind / f"cell_{k % 37:02d}"
        folder.mkdir(parents=True, exist_ok=True)
        name = f"test.{ext.format(k % 1000)}" if kind == "maccor" else f"run_{k // 37}.{ext}"
        p = folder / name
        fn(df.reset_index(drop=True), p)
        total += p.stat().st_size
        if (k + 1) % 50 == 0:
            progress(f"  wrote {k + 1}/{n_files} files, {total / 1e9:.2f} GB ({time.perf_counter() - t0:.0f} s)")
    return n_files, total


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--files", type=int, default=520)
    ap.add_argument("--gb", type=float, default=2.1, help="archive size to generate (GB)")
    ap.add_argument("--jobs", default="1,2", help="comma list of worker counts to time")
    ap.add_argument("--dir", default=None, help="where to make the temporary folder (default: system temp)")
    ap.add_argument("--keep", action="store_true", help="keep the archive and catalogues")
    args = ap.parse_args(argv)
    jobs = [int(j) for j in args.jobs.split(",")]
    base = Path(args.dir or tempfile.gettempdir())
    free = shutil.disk_usage(base).free
    need = args.gb * 1e9 * (1 + 0.5 * len(jobs))
    if free < need:
        print(f"not enough free disk in {base}: {free / 1e9:.1f} GB free, {need / 1e9:.1f} GB needed", file=sys.stderr)
        return 1
    from cyclerkit.archive import batch
    work = Path(tempfile.mkdtemp(prefix="cyclerkit_batch_bench_", dir=base))
    try:
        print(f"generating {args.files} files, {args.gb} GB under {work} ...")
        t = time.perf_counter()
        n, size = make_archive(work / "archive", args.files, args.gb * 1e9)
        print(f"archive: {n} files, {size / 1e9:.2f} GB in {time.perf_counter() - t:.0f} s")
        results = {}
        for j in jobs:
            out = work / f"catalogue_j{j}"
            cat = batch([work / "archive"], out, jobs=j)
            assert cat.done == n and cat.failed == 0, cat.summary_line()
            peak = max(cat.worker_peak_rss_MB.values())
            results[j] = {"seconds": cat.seconds, "files_per_s": n / cat.seconds, "MB_per_s": size / 1e6 / cat.seconds,
                          "peak_rss_MB_per_worker": round(peak, 1), "workers_seen": len(cat.worker_peak_rss_MB)}
            print(f"jobs={j}: {cat.seconds:.1f} s, {n / cat.seconds:.2f} files/s, {size / 1e6 / cat.seconds:.1f} MB/s, "
                  f"peak RSS per worker {peak:.0f} MB ({len(cat.worker_peak_rss_MB)} worker(s))")
        j = jobs[-1]
        again = batch([work / "archive"], work / f"catalogue_j{j}", jobs=j)
        assert again.done == 0 and again.skipped == n, again.summary_line()
        results["rerun"] = {"jobs": j, "seconds": again.seconds,
                            "fraction_of_first_run": again.seconds / results[j]["seconds"]}
        print(f"rerun (nothing new, jobs={j}): {again.seconds:.2f} s = "
              f"{100 * again.seconds / results[j]['seconds']:.2f} % of the first run (target < 5 %)")
        if 1 in results and 2 in results:
            ratio = results[2]["files_per_s"] / results[1]["files_per_s"]
            results["speedup_2_over_1"] = ratio
            print(f"speed-up jobs=2 / jobs=1: {ratio:.2f} (target close to 2 on two free cores)")
        results.update(files=n, bytes=size)
        print(json.dumps(results, indent=1, default=float))
    finally:
        if args.keep:
            print(f"kept {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
