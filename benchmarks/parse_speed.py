"""Parse-speed benchmark (issue 13): ``cyclerkit convert`` against the floors.

Writes synthetic exports of N rows (default 2,000,000) in three vendor
layouts - Arbin MITS Pro CSV, Maccor MIMS text, Neware flat record CSV - and
measures, as whole processes interleaved in one run (best of ``--repeat``):

* the **polars floor**: ``polars.read_csv`` of the whole file plus an
  uncompressed Parquet write;
* the **pyarrow floor**: ``pyarrow.csv.read_csv`` plus an uncompressed
  Parquet write;
* **PyProBE** (when installed): ``pyprobe.Cell.import_from_cycler`` into its
  Parquet cache;
* **cyclerkit**: ``python -m cyclerkit convert FILE -o OUT.parquet``.

For each it prints the wall time and the peak resident memory of the
process (its ``VmHWM``, which counts the pages of a memory-mapped input) and
the ratios of cyclerkit to the floors.  cyclerkit runs from compiled
bytecode (``__pycache__``, as an installed package does; the floors' polars
and pyarrow do too), whatever ``PYTHONDONTWRITEBYTECODE`` says.  Targets: cyclerkit within
1.3x of the polars floor in time and 1.2x in memory.  The machine is shared:
figures are only comparable within one run.

Usage: ``python benchmarks/parse_speed.py [--rows N] [--repeat K] [--layouts arbin,maccor,neware]``
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]

#: layout -> (writer name, rows before the header, separator)
LAYOUTS = {"arbin": ("write_arbin_csv", 0, ","), "maccor": ("write_maccor_txt", 1, "\t"),
           "neware": ("write_neware_csv", 0, ",")}

POLARS = """
import sys, polars as pl
df = pl.read_csv(sys.argv[1], skip_rows=int(sys.argv[2]), separator=sys.argv[3], infer_schema_length=10000)
df.write_parquet(sys.argv[4], compression="uncompressed")
"""

PYARROW = """
import sys, pyarrow.csv as pacsv, pyarrow.parquet as pq
t = pacsv.read_csv(sys.argv[1], read_options=pacsv.ReadOptions(skip_rows=int(sys.argv[2])),
                   parse_options=pacsv.ParseOptions(delimiter=sys.argv[3]))
pq.write_table(t, sys.argv[4], compression="none")
"""

PYPROBE = """
import sys, pyprobe
cyclers = {"arbin": "arbin", "maccor": "maccor", "neware": "neware"}
cell = pyprobe.Cell(info={})
cell.add_procedure("bench", folder_path=sys.argv[2], filename=sys.argv[1], cycler=cyclers[sys.argv[3]])
"""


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


#: Run a script or module, then print the process's peak RSS.  VmHWM belongs
#: to the process's own memory map (``ru_maxrss`` would carry the parent's
#: peak over ``exec``), so it measures the command alone.
WRAP = """
import atexit, os, runpy, sys
def _peak():
    with open("/proc/self/status") as fh:
        kb = next(int(l.split()[1]) for l in fh if l.startswith("VmHWM:"))
    t = os.times()
    sys.stderr.write(f"\\nPEAK_KB {kb} CPU_S {t.user + t.system}\\n")
atexit.register(_peak)
mode, target = sys.argv[1], sys.argv[2]
sys.argv = sys.argv[2:]
if mode == "-m":
    runpy.run_module(target, run_name="__main__", alter_sys=True)
else:
    exec(compile(target, "<bench>", "exec"), {"__name__": "__main__"})
"""


def run(cmd: list[str], env: dict | None = None) -> tuple[float, float, float]:
    """Wall seconds, peak RSS (MiB) and CPU seconds (user + system, every
    thread) of one child process (*cmd* starts with ``-m module`` or ``-c code``)."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", WRAP] + cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          env=env)
    wall = time.perf_counter() - t0
    err = proc.stderr.decode(errors="replace")
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd[:3]} failed: {err[-800:]}")
    fields = err.rsplit("PEAK_KB", 1)[1].split()
    return wall, int(fields[0]) / 1024.0, float(fields[2])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=2_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--layouts", default="arbin,maccor,neware")
    ap.add_argument("--keep", action="store_true", help="keep the generated files")
    args = ap.parse_args()
    from cyclerkit.parsers import writers

    work = Path(tempfile.mkdtemp(prefix="cyclerkit-bench-"))
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    # an installed cyclerkit runs from compiled bytecode, as polars and pyarrow do here: a shell that
    # sets PYTHONDONTWRITEBYTECODE would make every cyclerkit run compile its modules again (~0.1 s)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    subprocess.run([sys.executable, "-m", "compileall", "-q", str(REPO / "cyclerkit")], stdout=subprocess.DEVNULL,
                   env=env, check=True)
    frame = synthetic_frame(args.rows)
    kinds = [k.strip() for k in args.layouts.split(",") if k.strip()]
    have_pyprobe = importlib.util.find_spec("pyprobe") is not None
    print(f"{args.rows:,} rows per file; best of {args.repeat} interleaved runs; work folder {work}")
    print("(shared machine: compare figures within this run only)")
    header = (f"{'layout':8s} {'MB':>6s} | {'polars s':>8s} {'MiB':>6s} | {'pyarrow s':>9s} {'MiB':>6s} | "
              f"{'cyclerkit s':>11s} {'MiB':>6s} | {'t/polars':>8s} {'m/polars':>8s} {'t/pyarrow':>9s} | "
              f"{'cpu pl s':>8s} {'cpu ck s':>8s} {'cpu/pl':>7s}"
              + (f" | {'pyprobe s':>9s} {'t/pyprobe':>9s}" if have_pyprobe else ""))
    print(header)
    for kind in kinds:
        writer, skip, sep = LAYOUTS[kind]
        src = work / f"bench_{kind}.{'txt' if kind == 'maccor' else 'csv'}"
        getattr(writers, writer)(frame, src)
        best = {k: (np.inf, np.inf, np.inf) for k in ("polars", "pyarrow", "cyclerkit", "pyprobe")}
        for _ in range(args.repeat):
            jobs = {
                "polars": ["-c", POLARS, str(src), str(skip), sep, str(work / "pl.parquet")],
                "pyarrow": ["-c", PYARROW, str(src), str(skip), sep, str(work / "pa.parquet")],
                "cyclerkit": ["-m", "cyclerkit", "convert", str(src), "-o", str(work / "ck.parquet")],
            }
            if have_pyprobe:
                jobs["pyprobe"] = ["-c", PYPROBE, src.name, str(work), kind]
            for name, cmd in jobs.items():
                try:
                    wall, mem, cpu = run(cmd, env)
                except RuntimeError as exc:
                    if name != "pyprobe":
                        raise
                    print(f"  pyprobe failed: {exc}")
                    have_pyprobe = False
                    continue
                best[name] = (min(best[name][0], wall), min(best[name][1], mem), min(best[name][2], cpu))
        pl_s, pl_m, pl_c = best["polars"]
        pa_s, pa_m, _ = best["pyarrow"]
        ck_s, ck_m, ck_c = best["cyclerkit"]
        line = (f"{kind:8s} {src.stat().st_size / 1e6:6.0f} | {pl_s:8.2f} {pl_m:6.0f} | {pa_s:9.2f} {pa_m:6.0f} | "
                f"{ck_s:11.2f} {ck_m:6.0f} | {ck_s / pl_s:8.2f} {ck_m / pl_m:8.2f} {ck_s / pa_s:9.2f} | "
                f"{pl_c:8.2f} {ck_c:8.2f} {ck_c / pl_c:7.2f}")
        if have_pyprobe and np.isfinite(best["pyprobe"][0]):
            line += f" | {best['pyprobe'][0]:9.2f} {ck_s / best['pyprobe'][0]:9.2f}"
        print(line, flush=True)
        if not args.keep:
            src.unlink(missing_ok=True)
    print("targets: t/polars <= 1.3, m/polars <= 1.2 (wall time; the CPU seconds, every thread, are less\n"
          "disturbed by other work on a shared machine)")
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
