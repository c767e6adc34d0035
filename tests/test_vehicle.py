"""Vehicle model: hand-checked constant speed, energy conservation, motor
limits and regen bound, pack current vs the ECM, configuration errors."""
from __future__ import annotations

import copy
import json
import math
import sys
from dataclasses import replace

import numpy as np
import pytest

from cyclerkit.cell.model import CellModel
from cyclerkit.cell.simulate import simulate
from cyclerkit.vehicle.drivecycles import DriveCycle, load_cycle
from cyclerkit.errors import ConfigError
from cyclerkit.vehicle.motor import (RPM, MotorMap, loss_model_map, read_map_csv, torque_envelope,
                             write_map_csv)
from cyclerkit.vehicle.config import PackConfig, VehicleBody, VehicleConfig, load_vehicle, vehicle_from_dict
from cyclerkit.vehicle.drive import simulate_drive

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

CELL_JSON = "cyclerkit/data/cells/paper_lfp_50ah.json"


@pytest.fixture(scope="module")
def cell():
    from pathlib import Path
    return CellModel.from_parameters(Path(__file__).resolve().parents[1] / CELL_JSON)


def flat_motor(eta=0.9, t_max=200.0, n_max=12000.0, gen_fraction=1.0, **kw) -> MotorMap:
    s = np.linspace(0, n_max, 13)
    t = np.linspace(0, t_max, 11)
    e = np.full((13, 11), eta)
    env = np.full(13, t_max)
    return MotorMap(s, t, e, e.copy(), env, env * gen_fraction, **kw)


BODY = VehicleBody(mass_kg=1500.0, drag_coefficient=0.3, frontal_area_m2=2.2, rolling_f1=0.01,
                   rolling_f2_s_per_m=1e-4, wheel_radius_m=0.3, gear_ratio=8.0, gear_efficiency=0.96,
                   accessory_W=400.0)


def make_vehicle(motor=None, body=BODY, pack=PackConfig(n_series=100, n_parallel=2, soc0=0.8),
                 dcdc=0.95) -> VehicleConfig:
    return VehicleConfig("test", body, motor or flat_motor(), pack, dcdc)


def test_constant_speed_by_hand(cell):
    v = 20.0
    n = 61
    cyc = DriveCycle("const", np.arange(n, dtype=float), np.full(n, v))
    res = simulate_drive(cyc, make_vehicle(), cell)
    p = res.profile
    f_aero = 0.5 * 1.2 * 0.3 * 2.2 * v**2                # 158.4 N
    f_roll = 1500 * 9.81 * (0.01 + 1e-4 * v)              # 176.58 N
    f = f_aero + f_roll
    np.testing.assert_allclose(p["tractive_force_N"], f, rtol=1e-12)
    t_motor = f * 0.3 / (8.0 * 0.96)
    w_motor = v / 0.3 * 8.0
    np.testing.assert_allclose(p["motor_torque_Nm"], t_motor, rtol=1e-12)
    np.testing.assert_allclose(p["motor_speed_rpm"], w_motor / RPM, rtol=1e-12)
    p_elec = t_motor * w_motor / 0.9
    np.testing.assert_allclose(p["motor_electrical_power_W"], p_elec, rtol=1e-12)
    p_batt = -(p_elec / 0.95 + 400.0)                      # + = charging
    np.testing.assert_allclose(p["battery_power_demand_W"], p_batt, rtol=1e-12)
    np.testing.assert_allclose(p["battery_power_W"], p_batt, rtol=1e-9)
    assert (p["pack_current_A"] < 0).all()                 # driving discharges
    np.testing.assert_allclose(p["cell_current_A"] * 2, p["pack_current_A"], rtol=1e-12)
    assert p["soc"].iloc[-1] < 0.8
    assert res.followed


def test_pack_current_consistent_with_ecm_voltage(cell):
    res = simulate_drive(load_cycle("udds"), load_vehicle("paper-ev"), cell)
    p = res.profile
    i = p["pack_current_A"].to_numpy()
    v = p["pack_voltage_V"].to_numpy()
    ok = ~p["limit_battery_power"].to_numpy() & ~p["limit_battery_current"].to_numpy() \
        & ~p["limit_battery_voltage"].to_numpy()
    assert ok.all()
    np.testing.assert_allclose(i * v, p["battery_power_demand_W"], rtol=1e-9, atol=1e-6)
    # the voltage is the ECM's: replay the cell current through simulate()
    t = np.append(p["time_s"].to_numpy(), p["time_s"].iloc[-1] + 1.0)
    ic = np.append(p["cell_current_A"].to_numpy(), 0.0)
    sim = simulate(cell, t, ic, soc0=0.9, ambient_C=25.0)
    np.testing.assert_allclose(sim.voltage_V[:-1] * 92, v, atol=2e-3)
    np.testing.assert_allclose(sim.soc[1:], p["soc"], atol=1e-7)
    # SOC change = charge / capacity (eta on charge)
    d = p["duration_s"].to_numpy()
    ic = p["cell_current_A"].to_numpy()
    dq = np.sum(np.where(ic > 0, cell.coulombic_efficiency, 1.0) * ic * d) / 3600 / cell.capacity_Ah
    assert p["soc"].iloc[-1] - 0.9 == pytest.approx(dq, rel=1e-9)


def test_energy_conservation(cell):
    res = simulate_drive(load_cycle("udds"), load_vehicle("paper-ev"), cell)
    p = res.profile
    veh = res.config
    d = p["duration_s"].to_numpy()
    v = p["speed_m_s"].to_numpy()
    eta_g, eta_dc = veh.body.gear_efficiency, veh.dcdc_efficiency
    # wheel power actually exchanged with the road by the drive (motor share)
    f_motor = p["tractive_force_N"].to_numpy() - p["force_shortfall_N"].to_numpy() \
        + p["friction_brake_force_N"].to_numpy()
    p_wheel = f_motor * v
    p_shaft = p["motor_mech_power_W"].to_numpy()
    p_elec = p["motor_electrical_power_W"].to_numpy()
    gear_loss = np.where(p_shaft > 0, p_shaft * (1 - eta_g), -p_wheel * (1 - eta_g))
    np.testing.assert_allclose(p_shaft - gear_loss, p_wheel, rtol=1e-9, atol=1e-6)
    motor_loss = p_elec - p_shaft
    assert (motor_loss >= -1e-9).all()
    dcdc_loss = np.where(p_elec > 0, p_elec * (1 / eta_dc - 1), -p_elec * (1 - eta_dc))
    p_bat_dis = -p["battery_power_W"].to_numpy()
    road = np.sum((p["force_aero_N"] + p["force_rolling_N"] + p["force_inertia_N"] + p["force_grade_N"]
                   - p["force_shortfall_N"]).to_numpy() * v * d)
    friction = np.sum(p["friction_brake_force_N"].to_numpy() * v * d)
    losses = np.sum((gear_loss + motor_loss + dcdc_loss) * d)
    acc = np.sum(p["accessory_power_W"].to_numpy() * d)
    battery = np.sum(p_bat_dis * d)
    assert battery == pytest.approx(road + friction + losses + acc, rel=1e-9)
    # the road energy itself: kinetic energy returns to zero over a full cycle,
    # so the net road energy is the drag + rolling dissipation
    diss = np.sum((p["force_aero_N"] + p["force_rolling_N"]).to_numpy() * v * d)
    assert np.sum(p["force_inertia_N"].to_numpy() * v * d) == pytest.approx(0.0, abs=1e-6 * diss)
    # plausibility of the total: 110-170 Wh/km for this small EV on UDDS
    e = res.energy
    assert 110 < e["battery_net_discharge_Wh"] / e["distance_km"] < 170


def test_regen_bounded_by_generating_curve(cell):
    motor = loss_model_map(rated_power_W=30e3, base_speed_rpm=3000, max_speed_rpm=12000,
                           generating_torque_fraction=0.3, voltage_V=300)
    res = simulate_drive(load_cycle("us06"), make_vehicle(motor=motor), cell)
    p = res.profile
    w = p["motor_speed_rpm"].to_numpy() * RPM
    tq = p["motor_torque_Nm"].to_numpy()
    bound = motor.max_generating_torque(w)
    assert (tq >= -bound - 1e-9).all()
    lim = p["regen_limited"].to_numpy()
    assert lim.sum() > 10
    # at the envelope, unless that point returns no electrical power (losses >= shaft power: friction only)
    returns = p["motor_electrical_power_W"].to_numpy() < 0
    assert (lim & returns).sum() > 10
    np.testing.assert_allclose(tq[lim & returns], -bound[lim & returns], rtol=1e-9)
    assert (tq[lim & ~returns] == 0).all()
    # what the motor could not take went to the friction brakes
    assert (p["friction_brake_force_N"].to_numpy()[lim] > 0).all()
    braking = p["tractive_force_N"].to_numpy() < 0
    f_motor = np.where(tq < 0, tq * 8.0 / (0.96 * 0.3), 0.0)
    np.testing.assert_allclose((f_motor - p["friction_brake_force_N"].to_numpy())[braking],
                               p["tractive_force_N"].to_numpy()[braking], rtol=1e-9, atol=1e-9)
    # regen never exceeds what the wheel offers
    assert (p["motor_electrical_power_W"].to_numpy() >= np.minimum(p["tractive_force_N"] * p["speed_m_s"], 0)
            - 1e-9).all()


def test_torque_and_controller_limits_reported(cell):
    heavy = replace(BODY, mass_kg=3500.0)
    motor = flat_motor(t_max=120.0, voltage_V=300.0, current_limit_A=150.0)
    res = simulate_drive(load_cycle("us06"), make_vehicle(motor=motor, body=heavy), cell)
    lim = res.limits
    assert lim["torque"]["seconds"] > 0 and lim["torque"]["max_shortfall_N"] > 0
    assert lim["controller"]["seconds"] > 0
    assert lim["cannot_follow_s"] >= lim["torque"]["seconds"]
    assert not res.followed
    p = res.profile
    assert (p["motor_torque_Nm"] <= 120.0 + 1e-9).all()
    assert (p["motor_electrical_power_W"] <= 300 * 150 * (1 + 1e-6)).all()
    # the shortfall is exactly the undelivered force
    tl = p["limit_torque"].to_numpy() & ~p["limit_controller"].to_numpy()
    f_del = 120.0 * 8.0 * 0.96 / 0.3
    np.testing.assert_allclose(p["force_shortfall_N"].to_numpy()[tl],
                               p["tractive_force_N"].to_numpy()[tl] - f_del, rtol=1e-9)


def test_power_limit_above_base_speed(cell):
    motor = loss_model_map(rated_power_W=15e3, base_speed_rpm=2000, max_speed_rpm=12000, peak_torque_Nm=150.0)
    res = simulate_drive(load_cycle("us06"), make_vehicle(motor=motor), cell)
    p = res.profile
    pw = p["limit_power"].to_numpy()
    assert res.limits["power"]["seconds"] > 0
    w = p["motor_speed_rpm"].to_numpy()[pw] * RPM
    # clipped to the constant-power envelope: shaft power = rated power
    np.testing.assert_allclose(p["motor_mech_power_W"].to_numpy()[pw], 15e3, rtol=1e-9)
    assert (w > 15e3 / 150.0).all()                     # corner of the envelope, rad/s
    tq = p["limit_torque"].to_numpy()
    np.testing.assert_allclose(p["motor_torque_Nm"].to_numpy()[tq], 150.0, rtol=1e-12)


def test_battery_current_limit(cell):
    pack = PackConfig(n_series=100, n_parallel=1, soc0=0.8, current_limit_A=60.0)
    res = simulate_drive(load_cycle("us06"), make_vehicle(pack=pack), cell)
    p = res.profile
    assert (p["pack_current_A"].abs() <= 60.0 + 1e-9).all()
    assert res.limits["battery_current"]["seconds"] > 0
    assert res.limits["battery_current"]["unmet_energy_Wh"] > 0
    f = p["limit_battery_current"].to_numpy()
    dis = p["battery_power_demand_W"].to_numpy() < 0
    # a clipped discharge is traction not delivered, a clipped charge regeneration refused
    assert (p["unmet_power_W"].to_numpy()[f & dis] > 0).all()
    assert (p["regen_refused_W"].to_numpy()[f & ~dis] > 0).all()
    assert (f & dis).any() and (f & ~dis).any()


def test_presets():
    ev = load_vehicle("paper-ev")
    assert ev.pack.n_series == 92 and ev.pack.n_parallel == 1
    assert ev.motor.voltage_V == 180.0 and ev.motor.rated_power_W == 20000.0
    leaf = load_vehicle("leaf")
    assert leaf.body.mass_kg == 1613.0 and leaf.motor.rated_power_W == 80000.0
    assert leaf.pack.n_series * leaf.pack.n_parallel == 192


def test_default_maps_look_like_motors():
    ind = load_vehicle("paper-ev").motor
    S, T = np.meshgrid(ind.speed_rpm, ind.torque_Nm, indexing="ij")
    inside = (T <= ind.max_torque_Nm[:, None]) & (S > 0) & (T > 0)
    e = ind.efficiency_motoring[inside]
    # ~80 % over most of the map, an interior island, lower at low speed / torque
    assert 0.85 < e.max() < 0.92
    assert 0.75 <= np.median(e) <= 0.85
    i, j = np.unravel_index(np.argmax(np.where(inside, ind.efficiency_motoring, 0)), S.shape)
    assert 0 < i < S.shape[0] - 1 and 0 < j < S.shape[1] - 1
    w = np.array([500, 3000]) * RPM
    assert ind.efficiency(w[:1], [5.0])[0] < ind.efficiency(w[1:], [40.0])[0] - 0.2
    pm = load_vehicle("leaf").motor
    assert 0.94 < pm.efficiency_motoring.max() < 0.97
    # envelope: constant torque to the base speed then constant power
    env = torque_envelope(np.array([0, 1000, 2000, 4000]), 95.5, 20000.0)
    np.testing.assert_allclose(env, [95.5, 95.5, min(95.5, 20000 / (2000 * RPM)), 20000 / (4000 * RPM)])


def test_map_csv_roundtrip(tmp_path):
    m = loss_model_map(rated_power_W=50e3, base_speed_rpm=3000, max_speed_rpm=9000, voltage_V=350,
                       n_speed=10, n_torque=8)
    write_map_csv(m, tmp_path / "map.csv", tmp_path / "tq.csv")
    r = read_map_csv(tmp_path / "map.csv", tmp_path / "tq.csv", voltage_V=350)
    np.testing.assert_allclose(r.efficiency_motoring, m.efficiency_motoring, atol=1e-5)
    np.testing.assert_allclose(r.max_torque_Nm, m.max_torque_Nm, rtol=1e-5)
    w = np.array([1000.0, 4567.0]) * RPM
    t = np.array([50.0, -30.0])
    np.testing.assert_allclose(r.efficiency(w, t), m.efficiency(w, t), atol=1e-5)
    # the LOSS is bilinear: exact midway between grid nodes
    wm = 0.5 * (m.speed_rpm[3] + m.speed_rpm[4]) * RPM
    tm = 0.5 * (m.torque_Nm[2] + m.torque_Nm[3])
    expect = m.loss_motoring_W[3:5, 2:4].mean()
    assert m.loss(np.array([wm]), np.array([tm]))[0] == pytest.approx(expect, rel=1e-12)
    assert m.electrical_power(np.array([wm]), np.array([tm]))[0] == pytest.approx(wm * tm + expect, rel=1e-12)
    # a vehicle TOML can point at the CSV map
    doc = _paper_doc()
    doc["motor"] = {"type": "csv", "map_csv": "map.csv", "torque_curve_csv": "tq.csv", "voltage_V": 350.0}
    cfg = vehicle_from_dict(doc, source=str(tmp_path / "v.toml"), base_dir=tmp_path)
    np.testing.assert_allclose(cfg.motor.efficiency_motoring, r.efficiency_motoring)


def _paper_doc() -> dict:
    from importlib import resources
    return tomllib.loads(resources.files("cyclerkit").joinpath("data", "vehicles", "paper-ev.toml").read_text())


@pytest.mark.parametrize("section, key, value, words", [
    ("vehicle", "mass_kg", None, "missing"),
    ("vehicle", "mass_kg", -5.0, "unphysical"),
    ("vehicle", "gear_efficiency", 1.5, "unphysical"),
    ("vehicle", "drag_coefficient", "high", "expected a number"),
    ("vehicle", "wheel_radius_m", 0.0, "unphysical"),
    ("motor", "rated_power_W", None, "missing"),
    ("motor", "max_speed_rpm", 1000.0, "must exceed"),
    ("motor", "type", "steam", "type"),
    ("pack", "n_series", 0, "unphysical"),
    ("pack", "n_series", 2.5, "integer"),
    ("pack", "soc0", 1.2, "unphysical"),
    ("dcdc", "efficiency", 0.0, "unphysical"),
])
def test_bad_vehicle_file_names_field(tmp_path, section, key, value, words):
    doc = copy.deepcopy(_paper_doc())
    if value is None:
        del doc[section][key]
    else:
        doc[section][key] = value
    val = lambda v: json.dumps(v) if isinstance(v, str) else repr(v)  # noqa: E731
    lines = [f"{k} = {val(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for sec, tab in doc.items():
        if isinstance(tab, dict):
            lines.append(f"[{sec}]")
            lines += [f"{k} = {val(v)}" for k, v in tab.items()]
    path = tmp_path / "bad.toml"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ConfigError) as ei:
        load_vehicle(path)
    msg = str(ei.value)
    assert str(path) in msg and key in msg and f"[{section}]" in msg
    assert words in msg


def test_missing_section_and_bad_toml(tmp_path):
    p = tmp_path / "v.toml"
    p.write_text("[vehicle]\nmass_kg = 1000\n")
    with pytest.raises(ConfigError, match=r"missing section \[motor\]"):
        load_vehicle(p)
    p.write_text("[vehicle\nmass_kg = ")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_vehicle(p)
    with pytest.raises(ConfigError, match="preset"):
        load_vehicle(tmp_path / "none.toml")


def test_grade_adds_potential_energy(cell):
    n = 101
    v = np.full(n, 10.0)
    flat = DriveCycle("flat", np.arange(n, dtype=float), v)
    hill = DriveCycle("hill", np.arange(n, dtype=float), v, np.full(n, 0.05))
    veh = make_vehicle()
    pf = simulate_drive(flat, veh, cell).profile
    ph = simulate_drive(hill, veh, cell).profile
    alpha = math.atan(0.05)
    extra = 1500 * 9.81 * math.sin(alpha) + 1500 * 9.81 * (math.cos(alpha) - 1) * (0.01 + 1e-3)
    np.testing.assert_allclose(ph["tractive_force_N"] - pf["tractive_force_N"], extra, rtol=1e-9)


def test_empty_pack_stops_the_trip(cell):
    pack = PackConfig(n_series=100, n_parallel=1, soc0=0.12, soc_min=0.05)
    res = simulate_drive(load_cycle("udds", repeat=3), make_vehicle(pack=pack), cell)
    p = res.profile
    empty = p["limit_battery_empty"].to_numpy()
    assert empty.any() and not empty[0]
    k = int(np.flatnonzero(empty)[0])
    assert empty[k:].all()
    assert p["soc"].min() >= 0.05 - 1e-12
    assert (p["pack_current_A"].to_numpy()[k:] == 0).all()
    dem = p["battery_power_demand_W"].to_numpy()[k:]
    np.testing.assert_allclose(p["unmet_power_W"].to_numpy()[k:], np.maximum(-dem, 0.0))
    assert not p["driven"].to_numpy()[k:].any() and p["driven"].to_numpy()[:k].all()
    # nothing is driven after the cut-off: no distance, no traction, no friction braking
    assert (p["distance_m"].to_numpy()[k:] == 0).all() and (p["motor_torque_Nm"].to_numpy()[k:] == 0).all()
    assert res.trip["range_end"] == "soc_min"
    assert res.trip["range_km"] == pytest.approx(p["distance_m"].to_numpy()[:k].sum() / 1000, rel=1e-12)
    assert res.energy["distance_km"] == pytest.approx(res.trip["range_km"], rel=1e-12)
    assert res.limits["battery_empty"]["seconds"] == p["duration_s"].to_numpy()[k:].sum()
    assert res.limits["cannot_follow_s"] >= res.limits["battery_empty"]["seconds"] - 1e-9
    assert not res.followed


def test_standstill_on_a_grade_draws_no_traction(cell):
    n = 30
    cyc = DriveCycle("hold", np.arange(n, dtype=float), np.zeros(n), np.full(n, 0.1))
    res = simulate_drive(cyc, make_vehicle(), cell)
    p = res.profile
    assert (p["tractive_force_N"] > 0).all()          # the brakes hold the car
    assert (p["motor_torque_Nm"] == 0).all() and (p["motor_electrical_power_W"] == 0).all()
    np.testing.assert_allclose(p["battery_power_W"], -400.0 / 1.0, rtol=1e-9)  # accessory only
    assert res.followed


def test_paper_ev_braking_time_plausible(cell):
    """'Braking' (net charging) depends on the vehicle and accessory load, which
    the paper does not give: only a plausibility band around its 271 s."""
    res = simulate_drive(load_cycle("udds"), load_vehicle("paper-ev"), cell)
    p = res.profile
    braking = p["duration_s"][p["pack_current_A"] > 0].sum()
    assert braking == pytest.approx(271, rel=0.20)
    # never more than the seconds with negative tractive force (337 s on UDDS)
    assert braking <= (p["tractive_force_N"] < 0).sum() == 337
