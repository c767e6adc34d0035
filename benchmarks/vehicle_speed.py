"""Speed of the vehicle simulation and of the cell simulators (issue 11, "Speed").

Times, in one process:

* the yardstick: the vehicle mechanics alone on one UDDS (road load, motor
  map lookups, DC/DC, accessory; no battery), the "0.72 ms" of issue 11;
* one UDDS through :func:`simulate_drive` (paper-ev and leaf presets): the
  drive, the pack solve with its SOC window, the reconciliation of the
  drivetrain with the pack, the trip / energy / limit summaries; the profile
  DataFrame is built on first access of ``DriveResult.profile`` and timed
  apart ("+ DataFrame");
* 100 back-to-back UDDS, with the pack x16 in parallel (it does not run
  empty, paper-ev still hits its power limits) and with the preset pack
  (it runs empty: voltage limit, then the empty cut-off);
* :func:`cyclerkit.cell.simulate` on 1,000,000 samples (reference NMC cell,
  2-RC, SOC and temperature lookup, thermal model on), and
  :func:`cyclerkit.cell.simulate_power` on the same samples;
* the first-call cost of the compiled kernel in a fresh interpreter, with an
  empty kernel cache (compilation) and with the cache filled (loading), and
  that of the first long record (>= ``_kernel.SPECIALISE_FROM`` samples),
  which runs a loop compiled for its configuration.

The machine is shared, so absolute times vary by a factor of several between
runs.  Times are therefore CPU time of this process (``time.process_time``,
unaffected by waiting for a core; the same as wall time on an idle machine)
and every target is scaled by the yardstick measured in the same run: issue
11 set them on a machine where the mechanics pass took 0.72 ms, so
``scale = yardstick / 0.72 ms`` and e.g. the one-UDDS target is
``2 ms x scale``.  Each figure is printed with its target and OK/ABOVE.

If FASTSim is importable it is timed on the same cycle with its 2016 Nissan
Leaf in the same run; otherwise that it was not available.

Run: ``python benchmarks/vehicle_speed.py [--repeats N] [--no-compile]``.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from cyclerkit.cell import CellModel, simulate, simulate_power
from cyclerkit.cell.reference import reference_cell
from cyclerkit.vehicle.config import load_vehicle
from cyclerkit.vehicle.drive import simulate_drive
from cyclerkit.vehicle.drivecycles import load_cycle
from cyclerkit.vehicle.road_load import battery_power_demand, drivetrain, road_load

ROOT = Path(__file__).resolve().parents[1]
CELL = ROOT / "cyclerkit" / "data" / "cells" / "paper_lfp_50ah.json"
#: issue 11's machine: mechanics-only pass on one UDDS, s
REF_MECHANICS_S = 0.72e-3
#: issue 11's targets on that machine
TARGET_1UDDS_S = 2e-3
TARGET_100UDDS_S = 150e-3
TARGET_SIM_SAMPLES_PER_S = 20e6


def _cpu(fn) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def _time(fn, repeats: int, yardstick=None) -> tuple[float, float, float]:
    """(median, min) CPU time of *fn* over *repeats* calls, s (after one
    warm-up), and the median of the *yardstick* timed between those calls
    (so that both see the same load), s (nan without one)."""
    fn()
    ts, ys = [], []
    for _ in range(repeats):
        if yardstick is not None:
            ys.append(min(_cpu(yardstick) for _ in range(3)))
        ts.append(_cpu(fn))
    return statistics.median(ts), min(ts), statistics.median(ys) if ys else float("nan")


def _verdict(value: float, target: float, *, higher_is_better: bool = False) -> str:
    ok = value >= target if higher_is_better else value <= target
    return "OK" if ok else "ABOVE TARGET" if not higher_is_better else "BELOW TARGET"


_FIRST_CALL = """
import time
t0 = time.perf_counter()
import numpy as np
from cyclerkit.cell import simulate, simulate_power, simulate_voltage
from cyclerkit.cell.reference import reference_cell
cell = reference_cell("nmc")
t1 = time.perf_counter()
t = np.arange(100.0)
simulate(cell, t, -1.0, soc0=0.5)
simulate_power(cell, t, -3.0, soc0=0.5)
simulate_voltage(cell, t, 4.0, soc0=0.5)
t2 = time.perf_counter()
from cyclerkit.cell import _kernel
t = np.arange(float(_kernel.SPECIALISE_FROM))
simulate(cell, t, -1.0, soc0=0.5)
t3 = time.perf_counter()
print(f"{t1 - t0:.4f} {t2 - t1:.4f} {t3 - t2:.4f}")
"""


def _first_call(cache_dir: str) -> tuple[float, float, float]:
    """(import s, first calls s, first call on a long record s) in a fresh
    interpreter using *cache_dir* as the kernel cache."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", _FIRST_CALL], env=env, capture_output=True, text=True,
                         check=True).stdout.split()
    return float(out[0]), float(out[1]), float(out[2])


def _fastsim(cycle, repeats: int) -> tuple[str, float | None, float | None]:
    try:
        import fastsim as fsim
    except ImportError:
        return "FASTSim not available (pip install fastsim to compare)", None, None
    veh = fsim.Vehicle.from_resource("2016 Nissan Leaf 30 kWh thrml.yaml")
    veh.set_save_interval(None)
    base = fsim.Cycle.from_resource("udds.csv").to_dict()
    n = cycle.time_s.size
    d = {k: v for k, v in base.items()}
    for key, val in d.items():
        if isinstance(val, list) and len(val) == len(base["time_seconds"]):
            d[key] = (val * (n // len(val) + 1))[:n]
    d["time_seconds"] = cycle.time_s.tolist()
    d["speed_meters_per_second"] = cycle.speed_m_s.tolist()
    d["dist_meters"] = np.concatenate([[0.0], np.cumsum(0.5 * (cycle.speed_m_s[1:] + cycle.speed_m_s[:-1])
                                                        * np.diff(cycle.time_s))]).tolist()
    cyc = fsim.Cycle.from_dict(d) if hasattr(fsim.Cycle, "from_dict") else fsim.Cycle.from_pydict(d)

    def run():
        sd = fsim.SimDrive(veh, cyc)
        (sd.run if hasattr(sd, "run") else sd.walk)()
        return sd

    med, best = _time(run, repeats)
    sd = run()
    st = sd.to_dict()["veh"]["pt_type"]["BEV"]["res"]["state"]
    km = cycle.distance_m / 1000
    info = (f"FASTSim {getattr(fsim, '__version__', '?')} (2016 Leaf 30 kWh thrml, save_interval None): "
            f"{st['energy_out_electrical_joules'] / 3600 / km:.1f} Wh/km battery")
    return info, med, best


def _fastsim_road_check(cycle) -> str:
    """Our road load with FASTSim's Leaf chassis against FASTSim's own
    tractive power on the same cycle (physics cross-check, not timing)."""
    import fastsim as fsim

    from cyclerkit.vehicle.config import VehicleBody

    veh = fsim.Vehicle.from_resource("2016 Nissan Leaf 30 kWh thrml.yaml")
    veh.set_save_interval(1)
    sd = fsim.SimDrive(veh, fsim.Cycle.from_resource("udds.csv"))
    (sd.run if hasattr(sd, "run") else sd.walk)()
    out = sd.to_dict()["veh"]
    h, ch = out["history"], out["chassis"]
    m = float(out["mass_kilograms"])
    # FASTSim's wheel-inertia power is an equivalent mass n I / r^2 on m a
    inert = ch["num_wheels"] * ch["wheel_inertia_kilogram_square_meters"] / ch["wheel_radius_meters"] ** 2
    body = VehicleBody(mass_kg=m, drag_coefficient=ch["drag_coef"], frontal_area_m2=ch["frontal_area_square_meters"],
                       rolling_f1=ch["wheel_rr_coef"], wheel_radius_m=ch["wheel_radius_meters"], gear_ratio=1.0,
                       rotating_mass_factor=1 + inert / m,
                       air_density_kg_m3=float(np.mean(h["air_density_kilograms_per_cubic_meter"])))
    load = road_load(cycle, body)
    ours = load.tractive_force_N * load.speed_m_s
    theirs = np.asarray(h["pwr_tractive_for_cyc_watts"], float)[1:]
    e_o, e_t = np.maximum(ours, 0).sum() / 3.6e6, np.maximum(theirs, 0).sum() / 3.6e6
    return (f"road-load cross-check on UDDS with FASTSim's Leaf chassis: positive tractive energy "
            f"{e_o:.4f} kWh (cyclerkit) vs {e_t:.4f} kWh (FASTSim), {100 * (e_o / e_t - 1):+.2f} %; "
            f"max per-step difference {np.abs(ours - theirs).max():.0f} W")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--no-compile", action="store_true", help="skip the fresh-interpreter first-call timing")
    args = ap.parse_args()

    if not args.no_compile:
        with tempfile.TemporaryDirectory() as cache:
            imp_cold, first_cold, long_cold = _first_call(cache)
            imp_warm, first_warm, long_warm = _first_call(cache)
        print(f"first call in a fresh interpreter (simulate + simulate_power + simulate_voltage, 100 samples): "
              f"{first_cold:.2f} s with an empty kernel cache (compilation), {first_warm:.3f} s with the cache "
              f"filled; import {imp_warm:.2f} s; then simulate on a long record (the loop specialised for its "
              f"configuration): {long_cold:.2f} s / {long_warm:.3f} s\n")

    cell = CellModel.from_parameters(CELL)
    udds = load_cycle("udds")
    udds100 = load_cycle("udds", repeat=100)
    veh0 = load_vehicle("paper-ev")

    def mechanics():
        battery_power_demand(drivetrain(road_load(udds, veh0.body), veh0.body, veh0.motor).motor_electrical_power_W,
                             veh0.dcdc_efficiency, veh0.body.accessory_W)

    _, _, mech = _time(lambda: None, max(args.repeats, 20), mechanics)
    print(f"yardstick: paper-ev mechanics + motor maps on one UDDS {mech * 1e3:.3f} ms = "
          f"{mech / REF_MECHANICS_S:.2f} x issue 11's 0.72 ms; each target below is scaled by the yardstick "
          f"timed between that item's own runs")
    print(f"cell: {CELL.name}; UDDS {udds.duration_s:.0f} s; CPU time, median (min) of {args.repeats} runs\n")

    def report(label: str, med: float, best: float, yard: float, target_s: float) -> str:
        target = target_s * yard / REF_MECHANICS_S
        return (f"{label}: {med * 1e3:8.2f} ms ({best * 1e3:.2f}) = {med / yard:6.1f} x yardstick "
                f"[target {target_s / REF_MECHANICS_S:.1f} x = {target * 1e3:.1f} ms: {_verdict(med, target)}]")

    results = {}
    for vname in ("paper-ev", "leaf"):
        veh = load_vehicle(vname)
        med, best, yard = _time(lambda: simulate_drive(udds, veh, cell), args.repeats, mechanics)
        results[vname] = med
        r1 = simulate_drive(udds, veh, cell)
        wh_km = r1.trip["consumption_Wh_per_km"]
        print(report(f"{vname:9s} 1 x UDDS", med, best, yard, TARGET_1UDDS_S) + f"; {wh_km:.1f} Wh/km")
        medp, bestp, yardp = _time(lambda: simulate_drive(udds, veh, cell).profile, args.repeats, mechanics)
        print(report(f"{vname:9s} 1 x UDDS + DataFrame", medp, bestp, yardp, TARGET_1UDDS_S))
        rep = max(3, args.repeats // 3)
        # 100 UDDS are 1200 km: x16 parallel strings keep the pack from running empty
        for label, pack in (("pack x16", replace(veh.pack, n_parallel=veh.pack.n_parallel * 16)),
                            ("preset pack", veh.pack)):
            cfg = replace(veh, pack=pack)
            med100, best100, yard = _time(lambda: simulate_drive(udds100, cfg, cell), rep, mechanics)
            r100 = simulate_drive(udds100, cfg, cell)
            lim = r100.limits
            hit = [k for k, v in lim.items() if isinstance(v, dict) and v.get("seconds", 0) > 0]
            print(report(f"{vname:9s} 100 x UDDS, {label:11s}", med100, best100, yard, TARGET_100UDDS_S)
                  + f"; final SOC {r100.columns['soc'][-1]:.3f}, cannot follow "
                  f"{lim['cannot_follow_s']:.0f} s, limits: {', '.join(hit) or 'none'}")

    n = 1_000_000
    t = np.cumsum(np.full(n, 0.1))
    rng = np.random.default_rng(1)
    cur = np.repeat(rng.choice([-3.0, -1.5, 0.0, 1.5, 3.0], n // 100), 100)   # zero mean: SOC stays in range
    ref = reference_cell("nmc")
    print()
    med, _, yard = _time(lambda: simulate(ref, t, cur, soc0=0.8, ambient_C=25.0), 5, mechanics)
    target_rate = TARGET_SIM_SAMPLES_PER_S * REF_MECHANICS_S / yard
    print(f"simulate (reference NMC, 2-RC, SOC/T lookup, thermal): {n / med / 1e6:6.2f} M samples/s "
          f"(median {med * 1e3:.0f} ms for 1e6; {n / med * yard / REF_MECHANICS_S / 1e6:.1f} M/s at issue 11's "
          f"yardstick) [target {target_rate / 1e6:.2f} M/s: {_verdict(n / med, target_rate, higher_is_better=True)}]")
    r = simulate(ref, t, cur, soc0=0.8, ambient_C=25.0)
    p = r.current_A * r.voltage_V
    med, _, yard = _time(lambda: simulate_power(ref, t, p, soc0=0.8, ambient_C=25.0), 5, mechanics)
    print(f"simulate_power (same cell and samples, P = I V of that run): {n / med / 1e6:6.2f} M samples/s "
          f"(median {med * 1e3:.0f} ms for 1e6; {n / med * yard / REF_MECHANICS_S / 1e6:.1f} M/s at issue 11's "
          f"yardstick)")

    info, fmed, fbest = _fastsim(udds, args.repeats)
    print()
    print(info)
    if fmed is not None:
        print(_fastsim_road_check(udds))
        print(f"FASTSim   1 x UDDS:   {fmed * 1e3:7.2f} ms ({fbest * 1e3:.2f}); cyclerkit leaf / FASTSim time "
              f"ratio = {results['leaf'] / fmed:.2f} (< 1: cyclerkit faster; FASTSim also runs its thermal and "
              f"HVAC models)")


if __name__ == "__main__":
    main()
