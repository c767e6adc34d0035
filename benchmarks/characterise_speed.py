"""Speed of ``cyclerkit characterise`` and of the ECM simulator.

1. Builds a ~1,000,000-row pulse/rest test (the paper's test on the synthetic
   reference NMC cell, logged at 0.1 s throughout), and times the full
   characterisation (segmentation, capacity, SOC, OCV, R0, lmfit RC fits, ARX,
   spectra, tables, thermal, validation simulation, with the pulse-set fits) --
   target < 5 s on the 2-core machine.  Wall time and CPU time
   (``time.process_time``) are printed: on a shared machine the CPU time is the
   steadier figure.
2. Times ``ecm.simulate`` (2-RC, SOC/temperature lookup, thermal) on 1,000,000
   samples -- target well over 1e6 samples/s.

The figure is the best of ``--repeat`` runs (default 2): the first run in a
fresh environment also compiles the numba simulation kernels (cached on disk
afterwards; ``vehicle_speed.py`` prints that first-call cost), which is not the
characterisation's speed.  The first run's time is printed too.

Run: ``python benchmarks/characterise_speed.py [--rows N]``.  Prints the figures.
"""
from __future__ import annotations

import argparse
import time
import warnings

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1_000_000, help="target rows of the pulse test")
    ap.add_argument("--repeat", type=int, default=2, help="runs; the best is the figure (default 2)")
    args = ap.parse_args(argv)

    from cyclerkit.cell import ecm, synthetic as syn
    from cyclerkit.characterisation import characterise

    cell = syn.reference_cell("nmc")
    # the paper test at 0.1 s logging is ~0.9 M rows; scale the interval to hit --rows
    probe = syn.paper_pulse_rest_test(cell, 25.0, logging=syn.LoggingConfig(active_dt_s=1.0, rest_dt_s=1.0))
    span = float(probe["test_time_second"].iloc[-1])
    dt = max(span / args.rows, 0.01)
    t0 = time.perf_counter()
    df = syn.paper_pulse_rest_test(cell, 25.0, logging=syn.LoggingConfig(active_dt_s=dt, rest_dt_s=dt,
                                                                          fast_dt_s=min(0.1, dt)))
    t_gen = time.perf_counter() - t0
    print(f"pulse/rest test: {len(df):,} rows over {span / 3600:.1f} h at {dt:.3f} s logging "
          f"(generated in {t_gen:.2f} s)")

    best = best_cpu = np.inf
    first = None
    stages: list[tuple[str, float]] = []
    for _ in range(args.repeat):
        marks: list[tuple[str, float]] = []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t0, c0 = time.perf_counter(), time.process_time()
            # the progress callback doubles as a stage timer (it is called after each stage)
            res = characterise([df], temperatures_C=25.0,
                               progress=lambda label, done, total: marks.append(
                                   (label, time.perf_counter(), time.process_time())))
            el, cpu = time.perf_counter() - t0, time.process_time() - c0
        best_cpu = min(best_cpu, cpu)
        first = el if first is None else first
        if el < best:
            best = el
            stages = [(lab, t1 - t_prev, c1 - c_prev) for (_, t_prev, c_prev), (lab, t1, c1) in zip(marks, marks[1:])]
    tab = res.table()
    print(f"full characterisation: {best:.2f} s wall, {best_cpu:.2f} s CPU  ({len(df) / best / 1e6:.2f} M rows/s; "
          f"target < 5 s) -> "
          f"{len(res.tests[0].rc_fits)} RC fits, {len(res.tests[0].r0_points)} R0 edges, "
          f"validation RMSE {res.validation['rmse_mV'].iloc[0]:.2f} mV")
    print("  stages (wall / CPU): " + ", ".join(f"{lab} {dt:.2f} / {dc:.2f} s" for lab, dt, dc in stages))
    if args.repeat > 1:
        print(f"  first of {args.repeat} runs: {first:.2f} s wall (with any numba kernel compilation an empty "
              "cache needs)")
    j = int(np.argmin(np.abs(tab["soc"] - 0.5)))
    print(f"  at SOC 0.5: R0 {tab['r0_ohm'][j] * 1e3:.2f} mOhm, R1 {tab['r1_ohm'][j] * 1e3:.2f} mOhm, "
          f"tau1 {tab['tau1_s'][j]:.1f} s, R2 {tab['r2_ohm'][j] * 1e3:.2f} mOhm, tau2 {tab['tau2_s'][j]:.0f} s")

    # ECM simulator: 1e6 samples, 2-RC, SOC/T lookup, thermal
    n = 1_000_000
    t = np.cumsum(np.full(n, 0.1))
    rng = np.random.default_rng(1)
    cur = np.repeat(rng.choice([-3.0, -1.5, 0.0, 1.5, 3.0], n // 100), 100)   # zero-mean, SOC stays in range
    model = res.model if res.model is not None else cell
    for name, m in (("reference cell", cell), ("fitted model", model)):
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            ecm.simulate(m, t, cur, soc0=0.8, ambient_C=25.0, thermal=not m.isothermal)
            best = min(best, time.perf_counter() - t0)
        print(f"ecm.simulate ({name}, {m.n_rc}-RC, SOC/T lookup, thermal={not m.isothermal}): "
              f"{n / best / 1e6:.2f} M samples/s ({best * 1e3:.0f} ms for 1e6)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
