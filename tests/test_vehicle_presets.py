"""Vehicle presets against public figures, and the motor maps' loss
interpolation against the loss model they are built from."""
from __future__ import annotations

import sys
from importlib import resources

import numpy as np
import pytest

from cyclerkit.cell.model import CellModel
from cyclerkit.cell.reference import reference_cell
from cyclerkit.vehicle.config import PRESETS, load_vehicle
from cyclerkit.vehicle.drive import simulate_drive
from cyclerkit.vehicle.drivecycles import load_cycle
from cyclerkit.vehicle.motor import INDUCTION_LOSSES, PMSM_LOSSES, RPM, _bilinear, loss_model_W
from cyclerkit.vehicle.road_load import drivetrain, road_load

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

# ---------------------------------------------------------------------------
# The 2013 Nissan Leaf's public figures, converted to battery DC energy per km
# ---------------------------------------------------------------------------
#: EPA label (fueleconomy.gov, 2013 Nissan Leaf): 129 MPGe city, 102 MPGe highway.
LABEL_MPGE = {"udds": 129.0, "hwfet": 102.0}
#: EPA's MPGe: 33.705 kWh of electricity = 1 US gallon of gasoline.
WH_PER_GALLON = 33705.0
#: EPA's derived 5-cycle adjustment for electric vehicles: label = 0.7 x unadjusted dynamometer result,
#: so the unadjusted (UDDS / HWFET dynamometer) MPGe = label / 0.7.
LABEL_ADJUSTMENT = 0.7
#: The label energy is AC from the wall, after recharging; the battery DC discharge energy is
#: AC x (charger efficiency x battery charging efficiency), 0.87 +- 0.03 for a 2013 Leaf on a
#: 240 V charger (on-board charger ~0.90-0.93, battery charging ~0.95).  This is the least
#: certain link: +-0.03 moves the target by +-3.5 %.
AC_TO_DC = 0.87
KM_PER_MILE = 1.609344


def leaf_dc_Wh_per_km(cycle: str) -> float:
    """Battery DC energy per km of the 2013 Leaf on *cycle* from its label."""
    unadjusted_mpge = LABEL_MPGE[cycle] / LABEL_ADJUSTMENT
    ac_wh_per_km = WH_PER_GALLON / unadjusted_mpge / KM_PER_MILE
    return ac_wh_per_km * AC_TO_DC


def test_conversion_numbers():
    # city: 33705 / (129 / 0.7) = 182.9 Wh/mi AC = 113.7 Wh/km AC -> 98.9 Wh/km DC; highway 125.0
    assert leaf_dc_Wh_per_km("udds") == pytest.approx(98.9, abs=0.05)
    assert leaf_dc_Wh_per_km("hwfet") == pytest.approx(125.0, abs=0.05)


@pytest.mark.parametrize("cycle", ["udds", "hwfet"])
def test_leaf_within_8_percent_of_epa(cycle):
    """The leaf preset with a 33.1 Ah NMC cell of known parameters (the 2013
    Leaf's cell capacity; the real cell is laminated LMO/NMC, R0 ~1.6 mOhm
    fitted from the bundled HPPC data, this one ~1.8 mOhm), from full
    (soc_max), at 25 degC."""
    res = simulate_drive(load_cycle(cycle), load_vehicle("leaf"), reference_cell("nmc", capacity_Ah=33.1))
    assert res.followed
    wh_km = res.trip["consumption_Wh_per_km"]
    assert wh_km == pytest.approx(leaf_dc_Wh_per_km(cycle), rel=0.08)


@pytest.mark.slow
def test_leaf_with_the_fitted_nissan_cell(tmp_path):
    """The same with the cell characterised from the bundled 2013 Leaf HPPC
    exports (sample_data/nissan_leaf), as a user would do it."""
    from pathlib import Path

    from cyclerkit.cli import main

    data = Path(__file__).resolve().parents[1] / "sample_data" / "nissan_leaf"
    files = sorted(str(p) for p in data.glob("NissanLeaf-cell-*HPPC-*.csv"))
    if len(files) < 2:
        pytest.skip("sample_data/nissan_leaf not present")
    assert main(["characterise", *files, "--temperature", "25", "40", "-o", str(tmp_path / "cell"), "-q"]) == 0
    cell = tmp_path / "cell" / "parameters.json"
    for cycle in ("udds", "hwfet"):
        res = simulate_drive(load_cycle(cycle), load_vehicle("leaf"), cell)
        assert res.trip["consumption_Wh_per_km"] == pytest.approx(leaf_dc_Wh_per_km(cycle), rel=0.08)
        # the fit has no thermal parameters: the pouch default was used, and said so
        assert res.cell["thermal"]["source"].startswith("default for pouch cells")


def _preset_doc(name: str) -> tuple[dict, str]:
    text = resources.files("cyclerkit").joinpath("data", "vehicles", f"{name}.toml").read_text()
    return tomllib.loads(text), text


@pytest.mark.parametrize("name", PRESETS)
def test_presets_are_documented_and_plausible(name):
    doc, text = _preset_doc(name)
    veh = load_vehicle(name)
    assert veh.name == name and veh.description
    if name != "paper-ev":      # the paper's vehicle has no public body data (METHOD.md)
        assert len(veh.references) >= 2
        # every body and motor value is named in the header that gives its source
        header = "\n".join(ln for ln in text.splitlines() if ln.startswith("#"))
        for key in ("mass_kg", "drag_coefficient", "frontal_area_m2", "rolling_f1", "wheel_radius_m",
                    "gear_ratio"):
            assert key.split("_")[0] in header, (name, key)
        assert veh.pack.cell_format is not None
    cell = reference_cell("nmc", capacity_Ah=50.0)
    res = simulate_drive(load_cycle("udds"), veh, cell)
    assert 80 < res.trip["consumption_Wh_per_km"] < 260, name


def test_presets_rank_by_size():
    cell = reference_cell("nmc", capacity_Ah=50.0)
    wh = {n: simulate_drive(load_cycle("wltc_class3b"), load_vehicle(n), cell).trip["consumption_Wh_per_km"]
          for n in ("leaf", "compact-ev", "van-ev", "suv-ev")}
    assert wh["leaf"] < wh["compact-ev"] < wh["van-ev"] < wh["suv-ev"]


# ---------------------------------------------------------------------------
# loss interpolation
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("preset, losses", [("paper-ev", INDUCTION_LOSSES), ("leaf", PMSM_LOSSES)])
def test_loss_interpolation_matches_the_loss_model(preset, losses):
    """Motoring energy on UDDS from the map equals the loss model at the
    operating points to 0.3 %; interpolating the efficiency instead (the old
    lookup) overstates it."""
    veh = load_vehicle(preset)
    doc, _ = _preset_doc(preset)
    lsec = doc["motor"].get("losses", {})
    from cyclerkit.vehicle.motor import LossCoefficients
    coeffs = LossCoefficients(**{k: lsec.get(k, getattr(losses, k)) for k in ("constant", "copper", "iron",
                                                                               "windage")})
    m = veh.motor
    dt = drivetrain(road_load(load_cycle("udds"), veh.body), veh.body, m)
    w, tq = dt.motor_speed_rad_s, dt.motor_torque_Nm
    mot = tq > 0
    exact = w[mot] * tq[mot] + loss_model_W(w[mot], tq[mot], rated_power_W=m.rated_power_W,
                                            base_speed_rpm=float(doc["motor"]["base_speed_rpm"]), losses=coeffs)
    from_map = m.electrical_power(w[mot], tq[mot])
    assert from_map.sum() == pytest.approx(exact.sum(), rel=3e-3)
    eta = _bilinear(m.speed_rpm * RPM, m.torque_Nm, m.efficiency_motoring, w[mot], tq[mot])
    via_efficiency = w[mot] * tq[mot] / np.maximum(eta, 1e-3)
    assert via_efficiency.sum() > exact.sum() * 1.004
    assert abs(from_map.sum() / exact.sum() - 1) < abs(via_efficiency.sum() / exact.sum() - 1) / 3


def test_leaf_motor_map_shape():
    """Combined motor + inverter map of the leaf preset: 0.95-0.97 peak,
    >= 0.90 above ~15 % torque at mid speed, ~0.7 at 3 % torque."""
    m = load_vehicle("leaf").motor
    S, T = np.meshgrid(m.speed_rpm, m.torque_Nm, indexing="ij")
    inside = (T <= m.max_torque_Nm[:, None]) & (S > 0) & (T > 0)
    assert 0.95 < m.efficiency_motoring[inside].max() < 0.97
    w = np.full(3, 3000 * RPM)
    eta = m.efficiency(w, np.array([0.03, 0.15, 0.5]) * 254.0)
    assert 0.6 < eta[0] < 0.8 and eta[1] > 0.9 and eta[2] > 0.94
    res = simulate_drive(load_cycle("udds"), load_vehicle("leaf"), CellModel.constant(33.1, ocv_V=3.75))
    p = res.profile
    d, pm, pe = p["duration_s"].to_numpy(), p["motor_mech_power_W"].to_numpy(), p["motor_electrical_power_W"].to_numpy()
    mo = pm > 0
    assert 0.86 < (pm[mo] * d[mo]).sum() / (pe[mo] * d[mo]).sum() < 0.92
