"""Characterisation accuracy on data generated from a known 2-RC cell.

The cell (``synthetic.reference_cell("nmc")``: SOC- and T-dependent tables,
Arrhenius R0/R1/R2, hysteresis, thermal) is run through the paper's pulse/rest
test and through HPPC at 0, 25 and 40 degC with cycler-like logging, noise and
quantisation, WRITTEN as real Arbin CSV exports (Maccor for one test) and
characterised from the files.  Recovered vs true:

capacity 0.5 %, OCV 2 mV above SOC 0.25; paper test and HPPC (issue 12's limits):
R0 3 %, R1 5 %, tau1 5 %, R2 10 %, tau2 5 %, Ea 2 % (both logged 0.1 s for 60 s after
each edge, :data:`PAPER_LOGGING`).
"""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from cyclerkit.cell import synthetic as syn
from cyclerkit.characterisation import characterise
from cyclerkit.cell.ecm import CellModel
from cyclerkit.errors import DataError
from cyclerkit.parsers.writers import write_arbin_csv, write_maccor_txt

TEMPS = (0.0, 25.0, 40.0)
#: table rows compared: away from the steep OCV ends, where 10 % steps resolve the curve
MID = (0.15, 0.9)
#: OCV rows compared: the NMC curve below ~0.2 (exp(-SOC/0.08)) is not resolved by 10 % steps
#: (PCHIP between points 0.1 apart errs by 5-10 mV there) and a 0.1 % SOC error alone is 5 mV
OCV_MID = 0.25


@pytest.fixture(scope="module")
def cell():
    return syn.reference_cell("nmc")


def _files(tmp_path_factory, cell, gen, name):
    d = tmp_path_factory.mktemp(name)
    paths = []
    for T in TEMPS:
        p = d / f"{name}_{T:g}C.csv"
        write_arbin_csv(gen(cell, T), p)
        paths.append(str(p))
    return paths


#: The paper test logged 0.1 s for the first 60 s after each current edge (then 1 s under
#: current, 10 s at rest), as a test meant to identify the fast pair is: 60 s is three fast
#: time constants at 40 degC.  With the 10 s fast window of the default logging a rest holds
#: 0.55 tau1 of fast samples and then one sample per 0.55 tau1: the Cramer-Rao bound on tau1
#: from one rest at 40 degC (R1 5.6 mOhm, 8 mV at 0.5 C, 0.3 mV noise) is 3.8 %, 2.7 % from
#: the two rests at a SOC (merged by inverse variance), and the worst of ~10 SOC levels
#: exceeds 5 % in two of five noise draws tried (seeds 0-4: 8.0, 5.6, 2.9, 3.9, 3.6 %) with
#: an unbiased fit (noiseless: -0.1..-0.3 %); with 60 s the bound is 1.9 % per rest (seeds
#: 0-3 at 40 degC: worst 2.5, 2.4, 1.8, 2.1 %).
PAPER_LOGGING = syn.LoggingConfig(fast_window_s=60.0)


@pytest.fixture(scope="module")
def paper(tmp_path_factory, cell):
    def gen(c, T):
        return syn.paper_pulse_rest_test(c, T, logging=PAPER_LOGGING)
    return characterise(_files(tmp_path_factory, cell, gen, "paper"))


@pytest.fixture(scope="module")
def hppc(tmp_path_factory, cell):
    # logged as the paper test (PAPER_LOGGING): its one 1 h rest per SOC with the 10 s fast
    # window left tau1 7.3 % off at 40 degC (SOC 0.8)
    def gen(c, T):
        return syn.hppc_test(c, T, logging=PAPER_LOGGING)
    return characterise(_files(tmp_path_factory, cell, gen, "hppc"))


def _ocv_tol(T):
    # SOC is anchored where the OCV reaches the voltage limits, at the steeper end when
    # both are seen (the reference cell's entropic OCV change, 2.4 mV at SOC 1 at 0 degC,
    # would shift a top anchor by 0.35 % SOC = 2.6 mV of OCV at mid SOC)
    return 2e-3


def _compare(result, cell, *, ocv_branch="ocv_V"):
    out = []
    for t in result.tests:
        tab = t.table
        truth = syn.truth_table(cell, t.temperature_C, tab["soc"].to_numpy())
        m = (tab["soc"] >= MID[0]) & (tab["soc"] <= MID[1]) & ~tab["extrapolated"]
        out.append((t, tab[m].reset_index(drop=True), truth[m.to_numpy()].reset_index(drop=True)))
    return out


def _rel(a, b):
    return np.abs(np.asarray(a, float) / np.asarray(b, float) - 1)


@pytest.mark.slow
def test_paper_test_recovers_the_cell(paper, cell):
    r = paper
    assert [round(t) for t in r.temperatures_C] == [1, 25, 40]       # measured surface temperature
    assert r.capacity_Ah == pytest.approx(cell.capacity_Ah, rel=0.005)
    for t, tab, tru in _compare(r, cell):
        assert len(tab) >= 12, t.label
        assert t.protocol.kind == "pulse_rest" and t.protocol.directions == "both"
        # both branches measured in the paper test: compare each and the mean
        o = (tab["soc"] >= OCV_MID).to_numpy()
        for c in ("ocv_V", "ocv_charge_V", "ocv_discharge_V"):
            err = np.abs(tab[c] - tru[c])[o]
            assert err.max() < _ocv_tol(t.temperature_C), (t.label, c, err.max())
        assert np.median(tab["hysteresis_mV"] - tru["hysteresis_V"] * 1e3) == pytest.approx(0, abs=1.0)
        # issue 12's limits: R0 3 %, tau1 5 %, tau2 5 % at every temperature and SOC
        # (worst measured 2.4 / 3.0 / 2.7 %); R1 measured <= 1.4 %, R2 <= 4.9 %
        assert _rel(tab["r0_ohm"], tru["r0_ohm"]).max() < 0.03, t.label
        assert _rel(tab["r1_ohm"], tru["r1_ohm"]).max() < 0.05, t.label
        assert _rel(tab["tau1_s"], tru["tau1_s"]).max() < 0.05, t.label
        assert _rel(tab["r2_ohm"], tru["r2_ohm"]).max() < 0.10, t.label
        assert _rel(tab["tau2_s"], tru["tau2_s"]).max() < 0.05, t.label
        assert (tab["at_bound"] == "").all()
        assert (tab["fit_rmse_mV"] < 1.0).all()                 # 0.3 mV noise + 0.1 mV ADC
        np.testing.assert_allclose(tab["c1_F"], tab["tau1_s"] / tab["r1_ohm"])
    for e in ("r0", "r1", "r2"):
        fit = r.activation_energy(e)
        # issue 12: Ea within 2 % (measured -0.8 / -1.1 / -0.4 %)
        assert fit.ea_J_per_mol == pytest.approx(cell.ea_J_per_mol[e], rel=0.02), e
        assert 0 < fit.ea_stderr_J_per_mol < 0.05 * fit.ea_J_per_mol
    # thermal from the measured surface temperature
    assert r.thermal.identifiable
    assert r.thermal.heat_capacity_J_per_K == pytest.approx(cell.heat_capacity_J_per_K, rel=0.15)
    assert r.thermal.thermal_resistance_K_per_W == pytest.approx(cell.thermal_resistance_K_per_W, rel=0.15)
    # validation: the fitted model on the whole measured current of each file
    assert len(r.validation) == 3
    assert (r.validation["rmse_mV"] < 6).all(), r.validation         # measured 3.5 / 2.7 / 2.1 mV
    # bandwidth (threshold 0.1) measured on the 1 h rests agrees with the fitted model's
    for t, tab, _ in _compare(r, cell):
        ok = np.isfinite(tab["bandwidth_Hz"])
        assert ok.sum() >= 8
        assert np.median(_rel(tab["bandwidth_Hz"][ok], tab["bandwidth_model_Hz"][ok])) < 0.25


@pytest.mark.slow
def test_hppc_recovers_the_cell(hppc, cell):
    r = hppc
    assert r.capacity_Ah == pytest.approx(cell.capacity_Ah, rel=0.005)
    for t, tab, tru in _compare(r, cell):
        assert t.protocol.kind == "hppc"
        # HPPC's long rests follow discharges only: the discharge branch is measured,
        # the charge branch is derived (flagged) and no hysteresis is claimed
        # HPPC has no charge-branch rest below full, so the top anchor (a charge-branch
        # point) cannot be moved to the mean curve: SOC 1 is uncertain by half the
        # hysteresis (2 mV / 0.7 V per SOC = 0.3 % SOC), hence 3 mV here
        o = (tab["soc"] >= OCV_MID).to_numpy()
        err = np.abs(tab["ocv_discharge_V"] - tru["ocv_discharge_V"])[o]
        assert err.max() < 3e-3, (t.label, err.max())
        assert (tab["ocv_branch_derived"] == "charge").all()
        assert tab["hysteresis_mV"].isna().all()
        # issue 12's limits (worst measured R0 2.3 %, tau1 1.3 / 3.3 / 3.7 %, tau2 2.1 %;
        # R1 1.4 %, R2 3.9 %)
        assert _rel(tab["r0_ohm"], tru["r0_ohm"]).max() < 0.03, t.label
        assert _rel(tab["r1_ohm"], tru["r1_ohm"]).max() < 0.05, t.label
        assert _rel(tab["tau1_s"], tru["tau1_s"]).max() < 0.05, t.label
        assert _rel(tab["r2_ohm"], tru["r2_ohm"]).max() < 0.10, t.label
        assert _rel(tab["tau2_s"], tru["tau2_s"]).max() < 0.05, t.label
        # the 40 s rests after the 10 s pulses cannot resolve tau2: those fits hit bounds,
        # are left out of the table, and say so
        assert any("at a bound" in f for f in t.flags)
        pulses = r.pulses(t.temperature_C)
        assert set(pulses["method"]) >= {"lmfit"}
    for e in ("r0", "r1", "r2"):
        # issue 12: Ea within 2 % (measured -0.5 / -1.3 / +0.0 %)
        assert r.activation_energy(e).ea_J_per_mol == pytest.approx(cell.ea_J_per_mol[e], rel=0.02), e
    assert (r.validation["rmse_mV"] < 10).all(), r.validation        # measured 7.6 / 3.8 / 3.5 mV


@pytest.mark.slow
def test_paper_lfp_50Ah_like_the_papers_cell():
    # the paper's cell: a 50 Ah LFP module, flat 3.2-3.35 V plateau with a two-phase step
    cell = syn.reference_cell("lfp", capacity_Ah=50.0)
    r = characterise([syn.paper_pulse_rest_test(cell, 25.0)], temperatures_C=25.0)
    assert r.capacity_Ah == pytest.approx(50.0, rel=0.005)
    tab = r.table()
    tru = syn.truth_table(cell, 25.0, tab["soc"].to_numpy())
    plateau = (((tab["soc"] >= 0.2) & (tab["soc"] <= 0.5)) | ((tab["soc"] >= 0.7) & (tab["soc"] <= 0.9))).to_numpy()
    assert np.abs(tab["ocv_V"] - tru["ocv_V"])[plateau].max() < 2e-3
    mid = ((tab["soc"] >= 0.15) & (tab["soc"] <= 0.9) & ~tab["extrapolated"]).to_numpy()
    # one temperature: no Ea to refer each edge to the mean cell temperature, and the
    # 50 Ah cell warms by ~1 K during the test (R0: 3.7 %/K at 27 kJ/mol) -> 4 %
    assert _rel(tab["r0_ohm"][mid], tru["r0_ohm"][mid]).max() < 0.04
    assert _rel(tab["r1_ohm"][mid], tru["r1_ohm"][mid]).max() < 0.10
    assert _rel(tab["tau1_s"][mid], tru["tau1_s"][mid]).max() < 0.10
    assert _rel(tab["r2_ohm"][mid], tru["r2_ohm"][mid]).max() < 0.25
    assert _rel(tab["tau2_s"][mid], tru["tau2_s"][mid]).max() < 0.25
    assert 10 < np.nanmedian(tab["hysteresis_mV"]) < 25                 # LFP: 15-20 mV
    # measured 13.8 mV: a single temperature gives no Ea, so the model cannot follow the
    # resistance change of the 50 Ah cell's self-heating (6 K range); 8 mV with 3 temperatures
    assert r.validation["rmse_mV"].iloc[0] < 16


@pytest.mark.slow
def test_single_temperature_outputs_and_schema(tmp_path, cell):
    df = syn.paper_pulse_rest_test(cell, 25.0)
    path = tmp_path / "cell_25C.txt"
    write_maccor_txt(df, path)                     # magnitudes + C/D/R state column
    r = characterise([str(path)], temperatures_C=[25.0])
    assert r.tests[0].temperature_source == "given"
    assert r.arrhenius == {}
    with pytest.raises(DataError, match="two or more temperatures"):
        r.activation_energy("r0")
    with pytest.raises(DataError, match="two or more temperatures"):
        characterise([str(path)], temperatures_C=[25.0], require_arrhenius=True, validate=False)
    tab = r.table()
    truth = syn.truth_table(cell, 25.0, tab["soc"].to_numpy())
    m = ((tab["soc"] >= 0.15) & (tab["soc"] <= 0.9)).to_numpy()
    assert _rel(tab["r0_ohm"][m], truth["r0_ohm"][m]).max() < 0.03
    # outputs: the data from the result, the plots from the reports wing (as the command does)
    from cyclerkit.reports.characterisation import write_plots
    written = r.write(tmp_path / "out")
    assert not {p.name for p in written if p.suffix == ".png"}
    written += write_plots(r, tmp_path / "out")
    names = {p.name for p in written}
    assert {"parameters.json", "table_25C.csv", "pulses_25C.csv", "summary.txt", "pybamm_parameters.json",
            "pybamm_r0.csv", "ocv.png", "resistance.png", "validation_25C.png", "spectra.png"} <= names
    params = json.loads((tmp_path / "out" / "parameters.json").read_text())
    assert set(params) == {"capacity_Ah", "coulombic_efficiency", "n_rc", "tables", "thermal",
                           "voltage_limits_V", "validation", "source_files"}     # no arrhenius at one T
    t0 = params["tables"][0]
    assert set(t0) == {"temperature_C", "soc", "ocv_V", "ocv_charge_V", "ocv_discharge_V", "r0_ohm", "r1_ohm",
                       "c1_F", "tau1_s", "r2_ohm", "c2_F", "tau2_s", "fit_rmse_mV", "bandwidth_Hz"}
    assert len({len(v) for k, v in t0.items() if k != "temperature_C"}) == 1
    assert params["validation"][0]["rmse_mV"] < 12
    # the ECM reads it back and reproduces the table
    model = CellModel.from_parameters(tmp_path / "out" / "parameters.json")
    look = model.lookup(0.5, 25.0)
    j = int(np.argmin(np.abs(tab["soc"] - 0.5)))
    assert float(look["r0_ohm"]) == pytest.approx(tab["r0_ohm"][j], rel=1e-6)
    assert float(look["tau1_s"]) == pytest.approx(tab["tau1_s"][j], rel=1e-6)
    csv = pd.read_csv(tmp_path / "out" / "table_25C.csv")
    assert {"at_bound", "extrapolated", "n_r0", "fit_rmse_mV", "hysteresis_mV"} <= set(csv.columns)
    assert "Arrhenius: not fitted" in r.summary()


@pytest.mark.slow
def test_files_at_one_temperature_are_one_test(cell):
    df = syn.paper_pulse_rest_test(cell, 25.0)
    cut = int(np.nonzero(df["step_id"].to_numpy() == 6)[0][0])          # start of the charge-up pass
    a, b = df.iloc[:cut].copy(), df.iloc[cut:].copy()
    b["test_time_second"] -= b["test_time_second"].iloc[0]             # second file restarts its clock
    for c in ("charging_capacity_ah", "discharging_capacity_ah"):
        b[c] -= b[c].iloc[0]                                             # ... and its counters
    whole = characterise([df], validate=False, thermal=False)
    split = characterise([a, b], validate=False, thermal=False)
    assert len(split.tests) == 1 and len(split.tests[0].files) == 2
    assert split.capacity_Ah == pytest.approx(whole.capacity_Ah, rel=1e-3)
    tw, ts = whole.table(), split.table()
    np.testing.assert_allclose(ts["ocv_charge_V"], tw["ocv_charge_V"], atol=1e-3)
    np.testing.assert_allclose(ts["r0_ohm"], tw["r0_ohm"], rtol=0.01)


def test_quick_hppc_single_temperature(cell):
    # the fast (not slow) accuracy check: one HPPC test as a DataFrame, no thermal fit
    r = characterise([syn.hppc_test(cell, 25.0)], temperatures_C=25.0, thermal=False)
    assert r.capacity_Ah == pytest.approx(cell.capacity_Ah, rel=0.005)
    tab = r.table()
    tru = syn.truth_table(cell, 25.0, tab["soc"].to_numpy())
    m = ((tab["soc"] >= 0.15) & (tab["soc"] <= 0.9) & ~tab["extrapolated"]).to_numpy()
    assert _rel(tab["r0_ohm"][m], tru["r0_ohm"][m]).max() < 0.03
    assert _rel(tab["r1_ohm"][m], tru["r1_ohm"][m]).max() < 0.10
    assert _rel(tab["tau1_s"][m], tru["tau1_s"][m]).max() < 0.10
    assert r.validation["rmse_mV"].iloc[0] < 10
    # every level has a 1 h rest that identifies both pairs: its rows are identified even though the
    # 40 s rests at the same SOC cannot see tau2 (they must not un-identify the row, nor raise a flag)
    for k in (1, 2):
        assert tab[f"tau{k}_identified"][m].all(), tab.loc[m, ["soc", f"tau{k}_identified", "rc_from"]]
    assert not any("RC pairs not identified" in f for f in r.flags), r.flags


def test_bad_input_messages(cell):
    # a plain capacity test: no pulses followed by rests -> what is missing is named
    df = syn.capacity_test(cell, 25.0, recharge=False)
    with pytest.raises(DataError) as exc:
        characterise([df], temperatures_C=25.0)
    assert "rest" in str(exc.value).lower() or "pulse" in str(exc.value).lower()
    # partial: what could be done, with the problems as flags
    r = characterise([df], temperatures_C=25.0, partial=True, validate=False)
    assert r.flags
    assert np.isfinite(r.capacity_Ah)
    # no rest at all
    t = np.arange(0, 3600.0, 1.0)
    bad = pd.DataFrame({"test_time_second": t, "voltage_volt": 3.9 - 1e-5 * t,
                        "current_ampere": -np.ones(t.size)})
    with pytest.raises(DataError):
        characterise([bad], temperatures_C=25.0, capacity_Ah=3.0)
    with pytest.raises(DataError, match="one per file"):
        characterise([df, df], temperatures_C=[25.0, 30.0, 40.0])
    with pytest.raises(DataError, match="--temperature"):
        characterise([bad.assign(voltage_volt=bad["voltage_volt"] + 1e-3), bad], capacity_Ah=3.0)


@pytest.mark.slow
def test_cli_writes_outputs(tmp_path, cell, capsys):
    from cyclerkit.cli import main
    p = tmp_path / "t25.csv"
    write_arbin_csv(syn.hppc_test(cell, 25.0), p)
    rc = main(["characterise", str(p), "--out", str(tmp_path / "o"), "--no-plots"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "capacity" in out and "validation" in out
    assert (tmp_path / "o" / "parameters.json").exists()
    rc = main(["characterise", str(p), "--require-arrhenius", "--out", str(tmp_path / "o2")])
    assert rc == 1  # a data error: the data cannot give Ea
    assert "two or more temperatures" in capsys.readouterr().err


def test_package_function_survives_the_submodule_import():
    """``cyclerkit.characterise`` stays the function after the pipeline
    module has been imported (a submodule of the same name would shadow it)."""
    import importlib

    import cyclerkit
    importlib.import_module("cyclerkit.characterisation")
    assert callable(cyclerkit.characterise) and not isinstance(cyclerkit.characterise, type(importlib))


def test_known_start_soc_for_a_record_without_full_or_empty(cell):
    """An HPPC record cut to start at rest at 80 % SOC, after its CV charge and
    before any cut-off: SOC cannot be anchored from the data, so the command
    names --soc0; given it, R0 is recovered at the right SOC."""
    run = syn.hppc_test(cell, 25.0, return_run=True)
    df = run.frame()
    true_soc = run.true_record()["soc"].to_numpy(float)
    assert len(true_soc) == len(df)
    # start in the 1 h rest before the pulse set near 80 % SOC, stop before the deep end
    rest = df["step_type"].astype(str).to_numpy() == "REST"
    start = int(np.flatnonzero(rest & (np.abs(true_soc - 0.8) < 0.02))[0])
    stop = int(np.flatnonzero(true_soc < 0.3)[0])
    cut = df.iloc[start:stop].drop(columns=["step_count"], errors="ignore").reset_index(drop=True)
    cut["test_time_second"] -= cut["test_time_second"].iloc[0]
    with pytest.raises(DataError, match="--soc0"):
        characterise([cut], temperatures_C=25.0, capacity_Ah=cell.capacity_Ah, thermal=False, validate=False)
    r = characterise([cut], temperatures_C=25.0, capacity_Ah=cell.capacity_Ah, thermal=False,
                     soc0=float(true_soc[start]))
    tab = r.table()
    m = ((tab["soc"] >= 0.35) & (tab["soc"] <= 0.75) & ~tab["extrapolated"]).to_numpy()
    assert m.sum() >= 3
    tru = syn.truth_table(cell, 25.0, tab["soc"].to_numpy())
    assert _rel(tab["r0_ohm"][m], tru["r0_ohm"][m]).max() < 0.03


def test_a_capacity_from_a_partial_record_is_called_a_lower_bound(paper, cell):
    """A record with no discharge from full to the cut-off: the capacity cyclerkit counts is only the
    charge it moved (the PyBOP Samsung HPPC gave 0.018 Ah for a 3 Ah cell), and the flags must say so
    instead of calling it a full discharge; a record with one must not get that flag."""
    run = syn.paper_pulse_rest_test(cell, 25.0, return_run=True)
    df = run.frame()
    part = df.iloc[int(0.3 * len(df)):int(0.55 * len(df))].drop(columns=["step_count"], errors="ignore")
    part = part.reset_index(drop=True)
    r = characterise([part], temperatures_C=25.0, partial=True, thermal=False, validate=False)
    assert r.capacity_Ah < 0.8 * cell.capacity_Ah
    said = [f for f in r.flags if "lower bound of the cell's capacity" in f]
    assert said and "--capacity-Ah" in said[0] and "full discharge" not in said[0].split("(")[0]
    assert not [f for f in paper.flags if "lower bound of the cell's capacity" in f]


def test_current_dependence_recovered_and_only_where_there_is_one(cell):
    # HPPC pulses at 2C (discharge), 0.75C (charge), SOC moves at 0.5C: three C-rate classes
    import dataclasses
    cd_cell = dataclasses.replace(cell, current_dependence={"r0": (np.array([0.5, 2.0]), np.array([1.0, 0.8]))})
    r = characterise([syn.hppc_test(cd_cell, 25.0, pulse_c=2.0)], temperatures_C=25.0, thermal=False)
    cd = r.tests[0].current
    assert cd is not None and cd.c_rate[0] == pytest.approx(0.5, rel=0.02)
    # factor at 2C: 0.8 (measured 0.82: edges hold 0.1 s of RC response, more at high current)
    assert cd.factor["r0"][-1] == pytest.approx(0.8, abs=0.04)
    params = r.to_parameters_dict()
    assert "r0" in params["current_dependence"]
    # the same test on the cell without one: no factor, every pulse stays in the tables
    r1 = characterise([syn.hppc_test(cell, 25.0, pulse_c=2.0)], temperatures_C=25.0, thermal=False,
                      validate=False)
    assert r1.tests[0].current is None
    assert not r1.to_parameters_dict().get("current_dependence")
    assert any("no resistance changes with the current" in f for f in r1.flags)


@pytest.mark.slow
def test_lfp_mixed_pulse_families():
    # 10 s pulses with 40 s rests and 6 min (1C, 10 % SOC) moves with 45 min rests, LFP
    lfp = syn.reference_cell("lfp")
    df = syn.hppc_test(lfp, 25.0, pulse_s=10.0, rest_between_s=40.0, move_c=1.0, soc_step=0.1, rest_s=2700.0)
    r = characterise([df], temperatures_C=25.0, thermal=False)
    assert r.validation["rmse_pulses_mV"].iloc[0] < 5                  # measured 1.2 mV
    sets = r.tests[0].set_fits
    # tau2 (~560-620 s) needs >= 2 tau of rest: only the 45 min rests hold that, and every set has one
    assert sets["tau2_identified"].all()
    tab = r.table()
    tru = syn.truth_table(lfp, 25.0, tab["soc"].to_numpy())
    m = ((tab["soc"] >= 0.15) & (tab["soc"] <= 0.9) & ~tab["extrapolated"]).to_numpy()
    assert "pulse-set fits" in tab["rc_source"].iloc[0]
    assert _rel(tab["r0_ohm"][m], tru["r0_ohm"][m]).max() < 0.04       # measured 3.0 %
    assert _rel(tab["tau2_s"][m], tru["tau2_s"][m]).max() < 0.25       # measured 15.5 %
    assert _rel(tab["r2_ohm"][m], tru["r2_ohm"][m]).max() < 0.15       # measured 6.9 %
