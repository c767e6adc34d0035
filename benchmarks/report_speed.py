"""Speed of the characterisation report on a 1,000,000-row record.

1. Builds the paper's pulse/rest test on the synthetic reference NMC cell, logged so that it has
   ``--rows`` rows (default 1,000,000), and characterises it (not timed against the target).
2. Times ``result.write`` (of which the report data: the decimated record, relaxations, spectra
   and validation trace) and ``render_report`` (every figure drawn once, report.html and
   report.pdf) -- target: the report renders in < 15 s.
3. Times a baseline in the same process (one 1000-point line figure drawn and saved as PNG),
   so the figures can be compared across machines as a ratio.

Wall and CPU time (this process and the forked figure helper, :mod:`cyclerkit.reports.pool`,
which draws next to it where a CPU is idle) are printed; ``--workers 1`` / ``2`` forces one or
the other, and the other is then timed back-to-back too (``--compare``).

Run: ``python benchmarks/report_speed.py [--rows N] [--workers N] [--compare]``.  Prints the figures.
"""
from __future__ import annotations

import argparse
import resource
import tempfile
import time
import warnings
from pathlib import Path


def _baseline_s(repeat: int = 5) -> float:
    import io

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.plot(np.sin(np.arange(1000) / 50))
        ax.set_xlabel("x")
        fig.savefig(io.BytesIO(), format="png", dpi=170)
        plt.close(fig)
        best = min(best, time.perf_counter() - t0)
    return best


def _cpu_s() -> tuple[float, float]:
    """CPU seconds of this process and of its (finished) children."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime, kids.ru_utime + kids.ru_stime


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1_000_000, help="target rows of the pulse test")
    ap.add_argument("--workers", type=int, choices=(1, 2), default=None,
                    help="processes drawing the figures (default: 2 where a CPU is idle)")
    ap.add_argument("--compare", action="store_true",
                    help="also render with the other number of drawing processes, back-to-back")
    args = ap.parse_args(argv)

    from cyclerkit.cell import synthetic as syn
    from cyclerkit.characterisation import characterise
    from cyclerkit.reports import render_report

    cell = syn.reference_cell("nmc")
    probe = syn.paper_pulse_rest_test(cell, 25.0, logging=syn.LoggingConfig(active_dt_s=1.0, rest_dt_s=1.0))
    span = float(probe["test_time_second"].iloc[-1])
    dt = max(2 * span / args.rows, 0.01)   # two tests share the rows
    frames = [syn.paper_pulse_rest_test(cell, T, logging=syn.LoggingConfig(active_dt_s=dt, rest_dt_s=dt,
                                                                           fast_dt_s=min(0.1, dt)))
              for T in (10.0, 25.0)]
    rows = sum(len(f) for f in frames)
    print(f"two pulse/rest tests (10 and 25 °C): {rows:,} rows at {dt:.3f} s logging")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        res = characterise(frames, temperatures_C=[10.0, 25.0])
        print(f"characterisation (not part of the target): {time.perf_counter() - t0:.1f} s")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "char"
        from cyclerkit.characterisation.report_data import write_report_data
        t0 = time.perf_counter()
        res.write(out)
        t_write = time.perf_counter() - t0
        t0 = time.perf_counter()
        write_report_data(res, Path(tmp) / "again")
        t_data = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in (out / "report_data").iterdir())
        marks: list[tuple[str, float]] = []
        c0 = _cpu_s()
        t0 = time.perf_counter()
        done = render_report(out, progress=lambda label, k, n: marks.append((label, time.perf_counter())),
                             workers=args.workers)
        t_render = time.perf_counter() - t0
        cpu = [b - a for a, b in zip(c0, _cpu_s())]
        other = None
        if args.compare:
            w = 1 if done.workers == 2 else 2
            c1 = _cpu_s()
            t1 = time.perf_counter()
            render_report(out, Path(tmp) / "again", workers=w)
            other = (w, time.perf_counter() - t1, [b - a for a, b in zip(c1, _cpu_s())])
        steps = [(lab, t1 - tp) for (lab, t1), tp in zip(marks, [t0] + [m[1] for m in marks[:-1]])]
        sizes = ", ".join(f"{p.name} {p.stat().st_size / 1e6:.2f} MB" for p in done.paths)
    base = _baseline_s()
    slow = sorted(steps, key=lambda x: -x[1])[:6]
    print("slowest steps: " + ", ".join(f"{lab} {s:.2f} s" for lab, s in slow))
    print(f"result.write: {t_write:.2f} s, of which report data {t_data:.2f} s ({size / 1e3:.0f} kB)")
    print(f"report (html + pdf): {t_render:.2f} s  (target < 15 s) -> {sizes}; "
          f"{'OK' if t_render < 15 else 'OVER TARGET'}")
    print(f"  figures drawn by {done.workers} process{'es' if done.workers > 1 else ''}; CPU {cpu[0]:.2f} s here"
          + (f" + {cpu[1]:.2f} s in the helper" if done.workers > 1 else ""))
    if other is not None:
        w, t, c = other
        print(f"  back-to-back with {w} process{'es' if w > 1 else ''}: {t:.2f} s, CPU {c[0]:.2f} s here"
              + (f" + {c[1]:.2f} s in the helper" if w > 1 else ""))
    print(f"baseline (one 1000-point PNG figure): {base * 1e3:.0f} ms; report / baseline = {t_render / base:.0f}")
    if done.failed or done.missing:
        print(f"not drawn: {done.failed}; missing: {done.missing}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
