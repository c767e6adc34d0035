"""Known truth from an independent simulator: PyBaMM's Thevenin 2-RC model.

cyclerkit's own generator (:mod:`cyclerkit.cell.synthetic`) shares code with the
characterisation (the kernel, the table lookup); a record simulated by PyBaMM
shares none.  The HPPC below (9 levels: 1C / 0.75C 10 s pulses with 40 s rests
logged at 10 Hz, a 12 min 0.5C move, a 1 h rest logged at 1 Hz) is written as a
plain Time / Current / Voltage CSV in PyBaMM's sign (discharge positive), with
0.2 mV noise and 0.1 mV resolution, and characterised through the CLI as a user
would, giving the capacity and the start SOC.
"""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

pybamm = pytest.importorskip("pybamm")

CAP_AH = 5.0
TAU1_S, TAU2_S = 15.0, 400.0


def _r0(s):
    return 0.020 + 0.010 * (s - 0.5) ** 2


def _r1(s):
    return 0.008 + 0.006 * (1 - s)


def _r2(s):
    return 0.012 + 0.004 * (1 - s)


def _ocv(s, exp=np.exp, tanh=np.tanh):
    return 3.0 + 1.2 * s - 0.3 * exp(-20 * s) + 0.1 * tanh(10 * (s - 0.6)) + 0.05 * s ** 2


def _record(path):
    p = pybamm.ParameterValues("ECM_Example")
    p.update({"Cell capacity [A.h]": CAP_AH, "Nominal cell capacity [A.h]": CAP_AH, "Initial SoC": 0.99,
              "Open-circuit voltage [V]": lambda s: _ocv(s, pybamm.exp, pybamm.tanh),
              "R0 [Ohm]": lambda T, i, s: _r0(s), "R1 [Ohm]": lambda T, i, s: _r1(s),
              "C1 [F]": lambda T, i, s: TAU1_S / _r1(s),
              "Upper voltage cut-off [V]": 4.35, "Lower voltage cut-off [V]": 2.5,
              # isothermal: the ECM's lumped thermal model held at 25 degC
              "Cell thermal mass [J/K]": 1e9, "Jig thermal mass [J/K]": 1e9, "Entropic change [V/K]": 0.0,
              "RCR lookup limit [A]": 1000}, check_already_exists=False)
    p.update({"R2 [Ohm]": lambda T, i, s: _r2(s), "C2 [F]": lambda T, i, s: TAU2_S / _r2(s),
              "Element-2 initial overpotential [V]": 0}, check_already_exists=False)
    steps = ["Rest for 1 hour (10 second period)"]
    for _ in range(9):
        steps += ["Discharge at 1C for 10 seconds (0.1 second period)", "Rest for 40 seconds (0.1 second period)",
                  "Charge at 0.75C for 10 seconds (0.1 second period)", "Rest for 40 seconds (0.1 second period)",
                  "Discharge at 0.5C for 12 minutes (1 second period)", "Rest for 1 hour (1 second period)"]
    model = pybamm.equivalent_circuit.Thevenin(options={"number of rc elements": 2})
    sol = pybamm.Simulation(model, parameter_values=p, experiment=pybamm.Experiment(steps)).solve()
    t, i, v = (sol[k].entries for k in ("Time [s]", "Current [A]", "Voltage [V]"))
    v = np.round(v + np.random.default_rng(1).normal(0, 0.2e-3, v.size), 4)
    keep = np.r_[True, np.diff(t) > 0]   # PyBaMM repeats the time at each step boundary
    pd.DataFrame({"Time [s]": t[keep], "Current [A]": np.round(i[keep], 4), "Voltage [V]": v[keep]}).to_csv(
        path, index=False)


@pytest.mark.slow
def test_pybamm_thevenin_hppc_is_recovered(tmp_path, capsys):
    from cyclerkit.cli import main
    csv = tmp_path / "pybamm_hppc.csv"
    _record(csv)
    out = tmp_path / "ck"
    rc = main(["characterise", str(csv), "--capacity-Ah", str(CAP_AH), "--soc0", "0.99", "--temperature", "25",
               "--no-plots", "--json", "-q", "-o", str(out)])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    # only the top level's pulses lack a long rest of their own (their 40 s rests cannot see tau2)
    unidentified = [f for f in summary["flags"] if "RC pairs not identified" in f]
    assert all("(SOC 0.99, 0.99)" in f for f in unidentified), unidentified
    tab = pd.read_csv(out / "table_25C.csv")
    s = tab["soc"].to_numpy()
    m = (s >= 0.1) & (s <= 0.9)
    truth = {"r0_ohm": _r0(s), "r1_ohm": _r1(s), "tau1_s": np.full(s.size, TAU1_S), "r2_ohm": _r2(s),
             "tau2_s": np.full(s.size, TAU2_S)}
    # measured 0.9 / 1.4 / 1.0 / 1.1 / 0.5 % at worst over SOC 0.1-0.9
    for col, limit in (("r0_ohm", 0.02), ("r1_ohm", 0.03), ("tau1_s", 0.03), ("r2_ohm", 0.03), ("tau2_s", 0.02)):
        err = np.abs(tab[col].to_numpy()[m] / truth[col][m] - 1)
        assert err.max() < limit, (col, err.max())
    # the sign was inferred (PyBaMM writes discharge positive): the OCV falls with the counted SOC
    ocv = tab["ocv_V"].to_numpy()
    assert np.abs(ocv[m] - _ocv(s[m])).max() < 5e-3
    for k in (1, 2):
        assert int(tab[f"tau{k}_identified"][m].sum()) >= 8
    val = pd.read_csv(out / "validation.csv")
    assert float(val["rmse_pulses_mV"].iloc[0]) < 1.0
