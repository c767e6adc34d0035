"""PyBaMM export: parse the CSVs back the way PyBaMM does and check order and values."""
from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

from cyclerkit.characterisation.arrhenius import arrhenius_factor
from cyclerkit.cell.pybamm import build_pybamm, read_grid_csv, write_pybamm

SOC = [0.1, 0.3, 0.5, 0.7, 0.9]


def _params():
    tabs = []
    for T, f in ((10.0, arrhenius_factor(10.0, 20e3)), (25.0, 1.0), (40.0, arrhenius_factor(40.0, 20e3))):
        r0 = [0.020 * f * (1 + s) for s in SOC]          # distinct along SOC to catch reshapes
        tabs.append({"temperature_C": T, "soc": SOC,
                     "ocv_V": [3.4 + 0.8 * s for s in SOC],
                     "ocv_charge_V": [3.405 + 0.8 * s for s in SOC],
                     "ocv_discharge_V": [3.395 + 0.8 * s for s in SOC],
                     "r0_ohm": r0, "r1_ohm": [0.01 * f] * 5, "c1_F": [2000 / f] * 5,
                     "tau1_s": [20.0] * 5, "r2_ohm": [0.015 * f, None, 0.015 * f, 0.015 * f, 0.015 * f],
                     "c2_F": [400 / 0.015 / f] * 5, "tau2_s": [400.0] * 5,
                     "fit_rmse_mV": [0.3] * 5, "bandwidth_Hz": [0.08] * 5})
    return {"capacity_Ah": 3.0, "coulombic_efficiency": 0.998, "n_rc": 2, "tables": tabs,
            "arrhenius": {"ea_J_per_mol": 20e3, "ea_stderr_J_per_mol": 100.0, "t_ref_C": 25.0,
                          "elements": {"r0": {"ea_J_per_mol": 20e3}, "r1": {"ea_J_per_mol": 20e3},
                                       "r2": {"ea_J_per_mol": 20e3}}},
            "thermal": {"heat_capacity_J_per_K": 45.0, "thermal_resistance_K_per_W": 10.0},
            "voltage_limits_V": [2.5, 4.2], "validation": [], "source_files": []}


def test_names_units_and_thermal_mapping():
    p = build_pybamm(_params()).parameters
    for name in ("R0 [Ohm]", "R1 [Ohm]", "C1 [F]", "R2 [Ohm]", "C2 [F]", "Open-circuit voltage [V]",
                 "Element-1 initial overpotential [V]", "Element-2 initial overpotential [V]",
                 "Cell capacity [A.h]", "Upper voltage cut-off [V]", "Lower voltage cut-off [V]"):
        assert name in p
    assert p["Initial temperature [K]"] == pytest.approx(298.15)
    assert p["Ambient temperature [K]"] == pytest.approx(298.15)
    assert p["R0 [Ohm]"]["inputs"] == ["Cell temperature [degC]", "Current [A]", "SoC"]
    assert p["Cell thermal mass [J/K]"] == 45.0
    assert p["Cell-jig heat transfer coefficient [W/K]"] == pytest.approx(0.1)
    assert p["Lower voltage cut-off [V]"] == 2.5


def test_written_grid_parses_back_in_c_order(tmp_path):
    paths = write_pybamm(_params(), tmp_path)
    names = {p.name for p in paths}
    assert {"pybamm_parameters.json", "pybamm_ocv.csv", "pybamm_r0.csv", "pybamm_c2.csv"} <= names
    spec = json.loads((tmp_path / "pybamm_parameters.json").read_text())
    assert spec["options"]["number of rc elements"] == 2
    header = (tmp_path / "pybamm_r0.csv").read_text().splitlines()[0]
    assert header == "Temperature [degC],Current [A],SoC,R0 [Ohm]"
    T, I, S, R0 = read_grid_csv(tmp_path / "pybamm_r0.csv")
    np.testing.assert_allclose(T, [0.0, 10.0, 25.0, 40.0, 50.0])
    np.testing.assert_allclose(I, [-30.0, 0.0, 30.0])
    # the table's nodes, each interval cut in 4 (PyBaMM interpolates C where cyclerkit
    # interpolates tau and R), and one point 0.05 beyond each end
    np.testing.assert_allclose(S, np.round(np.arange(0.05, 0.951, 0.05), 10))
    j = {s: int(np.argmin(np.abs(S - s))) for s in (0.05, 0.1, 0.5, 0.7)}
    # the value at (T=10 degC, any I, SoC=0.7) is the input table's
    assert R0[1, 2, j[0.7]] == pytest.approx(0.020 * arrhenius_factor(10.0, 20e3) * 1.7)
    assert R0[2, 0, j[0.5]] == pytest.approx(0.020 * 1.5)
    # no current dependence; clamped SoC ends; Arrhenius padding in T
    np.testing.assert_allclose(R0[:, 0, :], R0[:, 2, :])
    assert R0[2, 1, j[0.05]] == pytest.approx(R0[2, 1, j[0.1]])
    assert R0[0, 1, j[0.5]] == pytest.approx(0.030 * arrhenius_factor(0.0, 20e3), rel=1e-9)
    # C = tau / R; NaN in R2 filled along SOC
    _, _, _, C2 = read_grid_csv(tmp_path / "pybamm_c2.csv")
    _, _, _, R2 = read_grid_csv(tmp_path / "pybamm_r2.csv")
    np.testing.assert_allclose(C2 * R2, 400.0)
    assert np.isfinite(R2).all()
    # OCV 1-D on the same SoC axis: cyclerkit's own OCV at each point (held beyond the table)
    ocv = np.genfromtxt(tmp_path / "pybamm_ocv.csv", delimiter=",", skip_header=1)
    np.testing.assert_allclose(ocv[:, 0], S)
    from cyclerkit.cell.model import CellModel
    ours = CellModel.from_parameters(_params()).lookup(S, 25.0)["ocv_V"]
    np.testing.assert_allclose(ocv[:, 1], ours, atol=1e-6)
    i5 = int(np.argmin(np.abs(ocv[:, 0] - 0.5)))
    assert ocv[i5, 1] == pytest.approx(3.8)
    assert np.all(np.diff(ocv[:, 1]) >= 0) and np.all(np.diff(ocv[1:-1, 1]) > 0)


def test_single_temperature_export(tmp_path):
    params = _params()
    params["tables"] = params["tables"][1:2]
    params.pop("arrhenius")
    exp = build_pybamm(params)
    T, I, S, R0 = (np.unique(exp.tables["pybamm_r0.csv"].iloc[:, k]) for k in range(4))
    assert list(T) == [15.0, 25.0, 35.0]
    assert any("single test temperature" in n for n in exp.notes)


@pytest.mark.skipif(importlib.util.find_spec("pybamm") is None, reason="pybamm not installed")
def test_pybamm_thevenin_runs(tmp_path):  # pragma: no cover - pybamm absent here
    import pybamm

    from cyclerkit.cell.pybamm import load_parameter_values
    write_pybamm(_params(), tmp_path)
    pv = load_parameter_values(tmp_path / "pybamm_parameters.json")
    model = pybamm.equivalent_circuit.Thevenin(options={"number of rc elements": 2})
    sol = pybamm.Simulation(model, parameter_values=pv).solve([0, 600])
    assert sol["Voltage [V]"].entries[-1] < sol["Voltage [V]"].entries[0]


def test_pybamm_thevenin_matches_cyclerkit_ecm(tmp_path):  # pragma: no cover - needs pybamm
    """Round trip: PyBaMM's Thevenin model on the exported set gives the
    voltage cyclerkit's own ECM gives for the same parameters (C/10 so that
    self-heating, modelled differently by the two, stays negligible)."""
    pybamm = pytest.importorskip("pybamm")
    from cyclerkit.cell.model import CellModel
    from cyclerkit.cell.simulate import simulate
    from cyclerkit.cell.pybamm import load_parameter_values
    params = _params()
    write_pybamm(params, tmp_path)
    pv = load_parameter_values(tmp_path / "pybamm_parameters.json")
    pv.update({"Current function [A]": 0.3, "Initial SoC": 0.8})
    model = pybamm.equivalent_circuit.Thevenin(options={"number of rc elements": 2})
    t_eval = np.linspace(0, 1200, 241)
    sol = pybamm.Simulation(model, parameter_values=pv).solve(t_eval)
    v_pybamm = sol["Voltage [V]"](t_eval)
    cell = CellModel.from_parameters(params)
    # cyclerkit sign: current > 0 charges, so PyBaMM's +0.3 A discharge is -0.3 A
    ours = simulate(cell, t_eval, np.full(t_eval.size, -0.3), soc0=0.8, temperature0_C=25.0,
                        ambient_C=25.0, thermal=False, hysteresis=False)
    # first sample: PyBaMM's voltage at t=0 already includes -I*R0, ours too (current held from t=0)
    np.testing.assert_allclose(v_pybamm[1:], ours.voltage_V[1:], atol=1.5e-3)
