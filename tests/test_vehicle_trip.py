"""What a drive delivered: energy per km over the distance actually driven,
range to the lower SOC or voltage limit, unmet demand reported apart,
refused regeneration sent to the friction brakes, the SOC window, and an
energy balance that closes on every interval driven, limits included."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cyclerkit.cell.model import CellModel
from cyclerkit.cell.reference import reference_cell
from cyclerkit.vehicle.config import PackConfig, load_vehicle
from cyclerkit.vehicle.drive import simulate_drive
from cyclerkit.vehicle.drivecycles import DriveCycle, load_cycle
from cyclerkit.vehicle.trip import achieved_speed

CELL_JSON = Path(__file__).resolve().parents[1] / "cyclerkit/data/cells/paper_lfp_50ah.json"


@pytest.fixture(scope="module")
def lfp():
    return CellModel.from_parameters(CELL_JSON)


@pytest.fixture(scope="module")
def nmc33():
    """A 33.1 Ah NMC cell of known parameters, the 2013 Leaf cell's capacity."""
    return reference_cell("nmc", capacity_Ah=33.1)


def balance_residual(res) -> float:
    """Battery energy minus (road energy the drive delivered + friction brakes +
    gear, motor and DC/DC losses + auxiliaries) over the intervals driven,
    relative to the battery throughput."""
    p = res.profile
    veh = res.config
    drv = p["driven"].to_numpy()
    d = p["duration_s"].to_numpy() * drv
    v = p["speed_m_s"].to_numpy()
    eta_g, eta_dc = veh.body.gear_efficiency, veh.dcdc_efficiency
    ft = p["tractive_force_N"].to_numpy()
    f_motor = ft - p["force_shortfall_N"].to_numpy() + p["friction_brake_force_N"].to_numpy()
    pm = p["motor_mech_power_W"].to_numpy()
    pe = p["motor_electrical_power_W"].to_numpy()
    gear = np.where(pm > 0, pm * (1 - eta_g), -f_motor * v * (1 - eta_g))
    dcdc = np.where(pe > 0, pe * (1 / eta_dc - 1), -pe * (1 - eta_dc))
    road = np.sum((ft - p["force_shortfall_N"].to_numpy()) * v * d)
    friction = np.sum(p["friction_brake_force_N"].to_numpy() * v * d)
    losses = np.sum((gear + (pe - pm) + dcdc) * d)
    acc = np.sum(p["accessory_power_W"].to_numpy() * d)
    battery = np.sum(-p["battery_power_W"].to_numpy() * d)
    # the motor's wheel force and shaft power agree (gear loss) on every interval
    np.testing.assert_allclose((pm - gear)[drv], (f_motor * v)[drv], rtol=1e-9, atol=1e-6)
    assert (pe - pm >= -1e-6).all()     # no motor makes energy
    return (battery - road - friction - losses - acc) / np.sum(np.abs(p["battery_power_W"].to_numpy()) * d)


def test_wh_per_km_counts_only_the_distance_driven(lfp):
    """Issue 11: 10 x UDDS with paper-ev runs the pack empty; energy per km is
    still that of the distance driven (one UDDS's figure), not diluted by the
    time not driven."""
    one = simulate_drive(load_cycle("udds"), load_vehicle("paper-ev"), lfp)
    ten = simulate_drive(load_cycle("udds", repeat=10), load_vehicle("paper-ev"), lfp)
    t = ten.trip
    assert t["not_driven_s"] > 1000 and t["distance_driven_km"] < 0.9 * t["cycle_distance_km"]
    assert t["consumption_Wh_per_km"] == pytest.approx(ten.energy["battery_net_discharge_Wh"]
                                                       / t["distance_driven_km"], rel=1e-12)
    assert t["consumption_Wh_per_km"] == pytest.approx(one.trip["consumption_Wh_per_km"], rel=0.03)
    # the range ends where the pack first failed the cycle, before the cycle distance
    assert t["range_end"] in ("soc_min", "lower voltage limit")
    assert 0 < t["range_km"] <= t["distance_driven_km"] * (1 + 1e-12)
    # nothing after the cut-off counts: no distance, no battery energy
    p = ten.profile
    off = ~p["driven"].to_numpy()
    assert off.any() and (p["distance_m"].to_numpy()[off] == 0).all()
    assert (p["battery_power_W"].to_numpy()[off] == 0).all()
    assert abs(balance_residual(ten)) < 1e-9


def test_unmet_traction_is_reported_apart_and_shortens_the_distance(lfp):
    """paper-ev's 20 kW motor cannot drive US06: about a quarter of the
    traction asked is not delivered; the vehicle falls behind the trace and
    the energy per km is over what it drove."""
    res = simulate_drive(load_cycle("us06"), load_vehicle("paper-ev"), lfp)
    t, p = res.trip, res.profile
    assert 0.15 < t["unmet"]["traction_fraction"] < 0.30
    assert t["unmet"]["seconds"] == pytest.approx(res.limits["cannot_follow_s"])
    assert t["unmet"]["traction_energy_Wh"] == pytest.approx(res.energy["traction_unmet_Wh"])
    assert 0.8 * t["cycle_distance_km"] < t["distance_driven_km"] < 0.97 * t["cycle_distance_km"]
    assert t["consumption_Wh_per_km"] == pytest.approx(res.energy["battery_net_discharge_Wh"]
                                                       / t["distance_driven_km"], rel=1e-12)
    v_ach = p["speed_achieved_m_s"].to_numpy()
    assert (v_ach <= p["speed_m_s"].to_numpy() + 1e-12).all()
    # before the first shortfall the vehicle is on the trace
    k = int(np.flatnonzero(p["force_shortfall_N"].to_numpy() > 0)[0])
    np.testing.assert_allclose(v_ach[:k], p["speed_m_s"].to_numpy()[:k], rtol=0, atol=1e-12)
    assert abs(balance_residual(res)) < 1e-9


def test_speed_deficit_recursion_by_hand():
    """A 500 N shortfall for 10 s on a 1000 kg car at 20 m/s: the speed falls
    behind by 5 m/s; with 1000 N of spare force it catches up in 5 s."""
    n = 30
    v = np.full(n, 20.0)
    short = np.zeros(n)
    spare = np.zeros(n)
    short[5:15] = 500.0
    spare[15:] = 1000.0
    v_end, dist = achieved_speed(v, v, np.ones(n), short, spare, 1000.0, np.ones(n, bool))
    deficit = np.append(v, 20.0) - v_end
    np.testing.assert_allclose(deficit[:6], 0.0)
    np.testing.assert_allclose(deficit[15], 5.0)
    np.testing.assert_allclose(deficit[16:21], [4, 3, 2, 1, 0])
    np.testing.assert_allclose(deficit[21:], 0.0)
    lost = 20.0 * n - dist.sum()
    # triangles: 10 s falling behind to 5 m/s, 5 s catching up
    assert lost == pytest.approx(0.5 * 10 * 5 + 0.5 * 5 * 5, rel=1e-12)


def test_refused_regeneration_goes_to_the_friction_brakes(nmc33):
    """Issue 11: at soc0 = 1 on US06 the full pack refuses regeneration; that
    braking must reach the friction brakes, and it is not "cannot follow"."""
    leaf = load_vehicle("leaf")
    full = replace(leaf, pack=replace(leaf.pack, soc_max=1.0, soc0=1.0))
    mid = replace(leaf, pack=replace(leaf.pack, soc_max=1.0, soc0=0.8))
    rf = simulate_drive(load_cycle("us06"), full, nmc33)
    rm = simulate_drive(load_cycle("us06"), mid, nmc33)
    p = rf.profile
    refused = p["regen_refused_W"].to_numpy() > 0
    assert rf.limits["regen_refused"]["energy_Wh"] > 20 and refused.sum() > 5
    assert (p["friction_brake_force_N"].to_numpy()[refused] > 0).all()
    # the motor generated only what the pack took (plus the auxiliaries)
    np.testing.assert_allclose(p["battery_power_W"].to_numpy()[refused],
                               -(p["motor_electrical_power_W"] + p["accessory_power_W"]).to_numpy()[refused],
                               rtol=1e-9, atol=1e-6)
    # the wheel energy the motor did not take exceeds what the pack refused (motor, gear losses on the way)
    extra = rf.energy["friction_brake_Wh"] - rm.energy["friction_brake_Wh"]
    assert extra >= rf.limits["regen_refused"]["energy_Wh"] - 1e-9
    assert rf.limits["cannot_follow_s"] == pytest.approx(rm.limits["cannot_follow_s"])
    assert (p["soc"] <= 1.0 + 1e-9).all()
    assert abs(balance_residual(rf)) < 1e-9


def test_soc_max_is_never_exceeded_downhill(lfp):
    """A 5 % descent at 15 m/s charges the pack: at soc_max = 0.8 the rest of
    the regeneration is refused (friction brakes), the SOC stays at 0.8."""
    n = 1200
    cyc = DriveCycle("descent", np.arange(n, dtype=float), np.full(n, 15.0), np.full(n, -0.05))
    ev = load_vehicle("paper-ev")
    capped = replace(ev, pack=replace(ev.pack, soc0=0.78, soc_max=0.8))
    open_ = replace(ev, pack=replace(ev.pack, soc0=0.78, soc_max=1.0))
    rc = simulate_drive(cyc, capped, lfp)
    ro = simulate_drive(cyc, open_, lfp)
    assert ro.profile["soc"].max() > 0.805
    soc = rc.profile["soc"].to_numpy()
    assert soc.max() <= 0.8 + 1e-6 and soc.max() > 0.8 - 1e-4
    cut = rc.profile["limit_soc_max"].to_numpy()
    assert cut.any() and rc.limits["soc_max"]["refused_energy_Wh"] > 0
    assert rc.energy["friction_brake_Wh"] > ro.energy["friction_brake_Wh"]
    assert rc.followed
    assert abs(balance_residual(rc)) < 1e-9


def test_soc_min_sets_the_range(lfp):
    """The range test stops at soc_min: a window twice as deep drives about
    twice as far on the same cycle."""
    ev = load_vehicle("paper-ev")
    runs = {}
    for lo in (0.5, 0.1):
        cfg = replace(ev, pack=replace(ev.pack, soc0=0.9, soc_max=0.9, soc_min=lo))
        r = simulate_drive(load_cycle("udds", repeat=12), cfg, lfp)
        assert r.trip["range_end"] in ("soc_min", "lower voltage limit")
        assert r.profile["soc"].min() >= lo - 1e-12
        runs[lo] = r.trip["range_km"]
    assert runs[0.1] / runs[0.5] == pytest.approx(2.0, rel=0.15)


def test_voltage_limit_cuts_traction_and_ends_the_range(lfp):
    """With the lower pack voltage limit just under the OCV, the hard
    accelerations are cut: the motor delivers what the pack gives, the
    missing traction is a force shortfall, and the range ends there."""
    ev = load_vehicle("paper-ev")
    cfg = replace(ev, pack=replace(ev.pack, v_min_V=92 * 3.22))
    res = simulate_drive(load_cycle("udds"), cfg, lfp)
    p = res.profile
    cut = p["limit_battery_voltage"].to_numpy() & (p["unmet_power_W"].to_numpy() > 0)
    assert cut.any()
    assert (p["force_shortfall_N"].to_numpy()[cut] > 0).all()
    assert (p["pack_voltage_V"].to_numpy()[cut] >= 92 * 3.22 - 1e-6).all()
    assert res.trip["range_end"] == "lower voltage limit"
    assert res.trip["range_end_time_s"] == p["time_s"].to_numpy()[cut][0]
    assert abs(balance_residual(res)) < 1e-9


def test_battery_current_limit_balance(lfp):
    ev = load_vehicle("paper-ev")
    cfg = replace(ev, pack=PackConfig(n_series=92, n_parallel=1, soc0=0.9, current_limit_A=40.0))
    res = simulate_drive(load_cycle("us06"), cfg, lfp)
    assert (res.profile["pack_current_A"].abs() <= 40.0 + 1e-9).all()
    assert res.limits["battery_current"]["traction_s"] > 0
    assert abs(balance_residual(res)) < 1e-9
