"""Vehicle files and the pack around the cell: unknown keys, encodings, the
auxiliary load, pack sizing, interconnect resistance, thermal parameters
and where they came from, and warnings outside the fitted range."""
from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cyclerkit.cell.model import CellModel
from cyclerkit.cell.reference import reference_cell
from cyclerkit.errors import ConfigError, UsageError
from cyclerkit.vehicle.config import AuxiliaryLoad, PackConfig, load_vehicle
from cyclerkit.vehicle.drive import simulate_drive
from cyclerkit.vehicle.drivecycles import load_cycle
from cyclerkit.vehicle.pack import (THERMAL_DEFAULTS, cell_energy_Wh, fitted_ranges, layout_for_targets,
                                    nominal_voltage_V, pack_summary, parse_layout, prepare_cell)

PAPER = (Path(__file__).resolve().parents[1] / "cyclerkit/data/vehicles/paper-ev.toml").read_text()


def _write(tmp_path, text: str, name: str = "v.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("edit, words", [
    (("accessory_W = 300.0", "accesory_W = 3000.0"), "[vehicle] accesory_W: unknown key; did you mean 'accessory_W'?"),
    (("[vehicle]", "[vehicel]"), "unknown section [vehicel]; did you mean [vehicle]?"),
    (("n_parallel = 1", "n_paralel = 1"), "[pack] n_paralel: unknown key; did you mean 'n_parallel'?"),
    (("voltage_V = 180.0", "voltage_V = 180.0\nvoltage = 3"), "[motor] voltage: unknown key; did you mean 'voltage_V'?"),
    (("[dcdc]", "[dcdc]\nefficency = 0.9"), "[dcdc] efficency: unknown key; did you mean 'efficiency'?"),
    (("name = ", "nmae = 'x'\nname = "), "unknown key 'nmae'; did you mean 'name'?"),
])
def test_unknown_keys_are_errors_with_the_closest_name(tmp_path, edit, words):
    """Issue 9: a typo ``accesory_W = 3000`` used to leave the load at 0."""
    p = _write(tmp_path, PAPER.replace(*edit, 1))
    with pytest.raises(ConfigError) as ei:
        load_vehicle(p)
    assert str(p) in str(ei.value) and words in str(ei.value)


def test_unknown_key_far_from_any_lists_the_valid_ones(tmp_path):
    p = _write(tmp_path, PAPER.replace("[dcdc]", "[dcdc]\nzzz = 1", 1))
    with pytest.raises(ConfigError, match=r"\[dcdc\] zzz: unknown key; valid keys: efficiency"):
        load_vehicle(p)


@pytest.mark.parametrize("raw", [b"\xff\xfe[\x00v\x00", b"name = \"caf\xe9\"\n", b"[vehicle]\nmass_kg = 1\x80\n"])
def test_non_utf8_vehicle_file_is_a_clean_error(tmp_path, raw):
    p = tmp_path / "latin1.toml"
    p.write_bytes(raw)
    with pytest.raises(ConfigError) as ei:
        load_vehicle(p)
    msg = str(ei.value)
    assert msg.startswith(str(p)) and "not UTF-8" in msg and "line" in msg


def test_folder_as_vehicle_file(tmp_path):
    with pytest.raises(ConfigError, match="no such vehicle file"):
        load_vehicle(tmp_path)


def test_preset_typo_suggests():
    with pytest.raises(ConfigError, match="did you mean 'leaf'"):
        load_vehicle("leef")


def test_auxiliary_table(tmp_path):
    text = PAPER.replace("accessory_W = 300.0\n", "", 1) + \
        "\n[auxiliary]\nambient_C = [-10.0, 0.0, 20.0, 35.0]\npower_W = [3000.0, 1500.0, 300.0, 1200.0]\n"
    veh = load_vehicle(_write(tmp_path, text))
    assert veh.accessory_W_at(-20) == 3000.0 and veh.accessory_W_at(10) == pytest.approx(900.0)
    cell = reference_cell("lfp", capacity_Ah=50.0)
    res = simulate_drive(load_cycle("udds"), veh, cell, ambient_C=-5.0)
    np.testing.assert_allclose(res.profile["accessory_power_W"], 2250.0)
    assert "linear in the ambient" in res.config.summary()["auxiliary"]
    with pytest.raises(ConfigError, match="not both"):
        load_vehicle(_write(tmp_path, PAPER + "\n[auxiliary]\npower_W = 100.0\n", "both.toml"))
    with pytest.raises(ConfigError, match="ascending"):
        AuxiliaryLoad((1.0, 2.0), (5.0, 0.0))


def test_pack_keys_and_window(tmp_path):
    text = PAPER.replace("soc0 = 0.9\n", "soc_min = 0.1\nsoc_max = 0.8\ninterconnect_resistance_ohm = 0.0002\n", 1)
    veh = load_vehicle(_write(tmp_path, text))
    assert (veh.pack.soc_min, veh.pack.soc_max, veh.pack.soc0) == (0.1, 0.8, 0.8)   # starts at the top
    assert veh.pack.cell_format == "prismatic" and veh.pack.interconnect_resistance_ohm == 0.0002
    with pytest.raises(ConfigError, match="cell_format: expected one of cylindrical, pouch, prismatic"):
        load_vehicle(_write(tmp_path, text.replace('"prismatic"', '"prismatc"'), "b.toml"))
    with pytest.raises(ConfigError, match="soc_min .* must be below soc_max"):
        PackConfig(n_series=1, soc_min=0.5, soc_max=0.4, soc0=0.45)
    with pytest.raises(ConfigError, match="SOC window"):
        PackConfig(n_series=1, soc_min=0.1, soc_max=0.8, soc0=0.9)


def test_layout_parse_and_targets():
    assert parse_layout("96s2p") == (96, 2) and parse_layout(" 12S3P ") == (12, 3)
    for bad in ("96s", "0s2p", "s2p", "96x2"):
        with pytest.raises(UsageError):
            parse_layout(bad)
    cell = reference_cell("nmc", capacity_Ah=33.1)
    v = nominal_voltage_V(cell)
    assert 3.6 < v < 3.9
    ns, npar, how = layout_for_targets(cell, energy_kWh=24.0, voltage_V=360.0)
    assert ns == round(360 / v) and npar == round(24000 / (ns * 33.1 * v))
    assert "n_series" in how and "n_parallel" in how
    s = pack_summary(cell, PackConfig(n_series=ns, n_parallel=npar, soc_min=0.1, soc_max=0.9, soc0=0.9))
    assert s["energy_kWh"] == pytest.approx(24.0, rel=0.5 / npar)
    assert s["usable_energy_kWh"] == pytest.approx(0.8 * s["energy_kWh"])
    with pytest.raises(UsageError, match="--pack-V"):
        layout_for_targets(cell, energy_kWh=24.0)


def test_interconnect_resistance_adds_to_every_cell():
    cell = reference_cell("lfp", capacity_Ah=50.0)
    ev = load_vehicle("paper-ev")
    base = simulate_drive(load_cycle("udds"), ev, cell)
    r_ic = 0.5e-3
    res = simulate_drive(load_cycle("udds"), replace(ev, pack=replace(ev.pack, interconnect_resistance_ohm=r_ic)),
                         cell)
    p, q = res.profile, base.profile
    # at the first driving interval the states are the same: the extra drop is I x R_ic per cell
    k = int(np.flatnonzero(p["cell_current_A"].to_numpy() != 0)[0])
    i = p["cell_current_A"].to_numpy()[k]
    assert p["cell_voltage_V"].to_numpy()[k] < q["cell_voltage_V"].to_numpy()[k]
    assert q["cell_voltage_V"].to_numpy()[k] - p["cell_voltage_V"].to_numpy()[k] == pytest.approx(-i * r_ic, rel=0.05)
    # the terminal power is the demand either way: the interconnects' I^2 R is drawn as extra charge
    d = p["duration_s"].to_numpy()
    joule_Wh = np.sum(p["cell_current_A"].to_numpy() ** 2 * r_ic * d) / 3600.0      # per cell
    extra_Ah = -(np.sum(p["cell_current_A"].to_numpy() * d) - np.sum(q["cell_current_A"].to_numpy() * d)) / 3600
    assert extra_Ah * nominal_voltage_V(cell) == pytest.approx(joule_Wh, rel=0.15)
    assert res.energy["battery_net_discharge_Wh"] == pytest.approx(base.energy["battery_net_discharge_Wh"], rel=1e-9)


def test_thermal_parameters_and_their_source():
    fit = reference_cell("nmc", capacity_Ah=33.1)
    iso = reference_cell("nmc", capacity_Ah=33.1, thermal=False)
    pack = PackConfig(n_series=96, n_parallel=2)
    m, info = prepare_cell(fit, pack)
    assert info["thermal"]["source"] == "cell fit" and m.heat_capacity_J_per_K == fit.heat_capacity_J_per_K
    m, info = prepare_cell(iso, replace(pack, heat_capacity_J_per_K=900.0, thermal_resistance_K_per_W=3.0,
                                        cell_format="pouch"))
    assert info["thermal"]["source"] == "vehicle file"
    assert (m.heat_capacity_J_per_K, m.thermal_resistance_K_per_W) == (900.0, 3.0)
    m, info = prepare_cell(iso, replace(pack, cell_format="pouch"))
    cp, whkg, tau = THERMAL_DEFAULTS["pouch"]
    c_t = cp * cell_energy_Wh(iso) / whkg
    assert info["thermal"]["source"].startswith("default for pouch cells")
    assert m.heat_capacity_J_per_K == pytest.approx(c_t) and 700 < c_t < 900      # a ~0.78 kg pouch cell
    assert m.heat_capacity_J_per_K * m.thermal_resistance_K_per_W == pytest.approx(tau)
    m, info = prepare_cell(iso, pack)
    assert info["thermal"]["source"].startswith("none (isothermal")
    assert m.isothermal
    # the drive with a default thermal model warms the cell
    leaf = load_vehicle("leaf")
    res = simulate_drive(load_cycle("us06", repeat=2), leaf, iso)
    assert res.cell["thermal"]["source"].startswith("default for pouch")
    assert res.profile["temperature_C"].max() > 25.05


class _Records(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


def test_warnings_outside_the_fitted_range():
    """Issue 11: -10 degC on a cell fitted at 25-40 degC ran silently."""
    cell = reference_cell("nmc", capacity_Ah=33.1, temperatures_C=(25.0, 40.0))
    log = logging.getLogger("cyclerkit")
    seen = _Records()
    log.addHandler(seen)
    try:
        res = simulate_drive(load_cycle("udds"), load_vehicle("leaf"), cell, ambient_C=-10.0)
    finally:
        log.removeHandler(seen)
    w = [x for x in res.warnings if x.startswith("cell temperature")]
    assert len(w) == 1 and "fitted range 25.0..40.0 degC" in w[0] and "below by up to 3" in w[0]
    assert "Arrhenius" in w[0] and any("cell temperature" in m for m in seen.messages)
    ok = simulate_drive(load_cycle("udds"), load_vehicle("leaf"), cell, ambient_C=30.0)
    assert not ok.warnings


def test_soc_range_from_the_measured_tables():
    """A parameters.json whose OCV / R0 were only measured above SOC 0.2: a
    drive below 0.2 warns, with how far."""
    cell = reference_cell("nmc", capacity_Ah=33.1)
    doc = cell.to_parameters()
    for tab in doc["tables"]:
        for key in ("ocv_V", "r0_ohm"):
            tab[key] = [None if s < 0.2 else v for s, v in zip(tab["soc"], tab[key])]
    rng = fitted_ranges(doc)
    assert rng["soc"][0] == pytest.approx(0.2) and rng["soc"][1] == pytest.approx(1.0)
    leaf = load_vehicle("leaf")
    cfg = replace(leaf, pack=replace(leaf.pack, n_parallel=1, soc_min=0.05, soc0=0.3, soc_max=0.95))
    res = simulate_drive(load_cycle("udds", repeat=2), cfg, doc)
    w = [x for x in res.warnings if x.startswith("SOC")]
    assert len(w) == 1 and "below by up to" in w[0] and "0.200..1.000" in w[0]
    assert fitted_ranges(CellModel.constant(5.0)) == {"soc": (0.0, 1.0), "temperature_C": (25.0, 25.0)}
