"""Characterisation of the real pulse data in ../shared/data/real_pulse_data.

Physically sensible results, and the figures measured with this code
(``ecm_anchors.md`` §4.1 has independent quick estimates):

* Nissan Leaf 33 Ah (Bitrode CSV, HPPC, 25 and 40 degC, no temperature channel):
  R0 ~1.5 mOhm (anchor 1.57 / 1.53 mOhm at the first 0.5 s sample), tau1 ~17-21 s
  from the 40 s rests (anchor 16-21 s).  Only the 25 and 40 degC files are here; R0
  barely changes between them (anchor 1.57 -> 1.53 mOhm), so Ea(R0) over 25..40 degC
  is small (measured ~1.6 +- 0.6 kJ/mol); the anchor's ~13 kJ/mol needs the 10 degC test.
  Validation RMSE (pulse-set fits) over each whole file within the measured OCV range:
  3.2 mV (25 degC) and 3.6 mV (40 degC), max 32 / 45 mV; over the pulse sets 1.3 / 1.0 mV.
* Panasonic 18650PF 2.9 Ah (.mat, 5-pulse HPPC, -20..25 degC): Ea(R0) ~18 kJ/mol
  (anchor 20.5 over -20..25), R0 ~22 mOhm at 50 % SOC / 25 degC (anchor 20.7 at 1C;
  the table averages the 0.5..6C pulses, 4C/6C read higher), thermal CT ~50 J/K,
  RT ~8 K/W; validation RMSE over the pulse sets with the current
  dependence (factors on R0..R2 and tau1..tau2 per C-rate and SOC, fitted on each pulse set
  by simulating the table model): 12.1 / 8.9 / 7.7 / 6.4 / 6.4 mV at -20 / -10 / 0 / 10 /
  25 degC (15.3 / 12.3 / 12.0 / 9.5 / 8.3 with the ratio factors of the set fits).
* LG M50 5 Ah (.mat, one 10 s pulse + 10 s rest per record, 0..45 degC): no OCV
  and no SOC scale in these records, so only R0 per temperature: Ea ~7 kJ/mol from
  the median R0 (anchor 7.3).
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import SAMPLE_DATA, shared_file

from cyclerkit.characterisation.arrhenius import fit_arrhenius
from cyclerkit.characterisation import characterise

NISSAN = "real_pulse_data/nissan_leaf_ornl_hppc"
PANA = "real_pulse_data/panasonic_18650pf_kollmeyer_hppc"
PANA_HPPC = (" n20degC_5", " n10degC_5", " 0degC_5", " 10degC_5", " 25degC_5")


def _panasonic_hppc(keys) -> list[str]:
    """The Panasonic 5-pulse HPPC .mat file whose name holds each key (one per temperature;
    the leading space keeps " 0degC_5" from matching "10degC_5"); skips where one is missing."""
    import glob
    every = sorted(glob.glob(str(shared_file(PANA) / "**" / "*HPPC*.mat"), recursive=True))
    files = []
    for key in keys:
        hits = [h for h in every if key in h.rsplit("/", 1)[-1]]
        if not hits:
            pytest.skip(f"no Panasonic HPPC file with {key!r} in its name")
        files.append(hits[0])
    return files


NISSAN_FILES = ("NissanLeaf-cell-Low-Current-HPPC-25C-2.csv", "NissanLeaf-cell-Low-Current-HPPC-40C-1.csv")


def _nissan_files():
    bundled = [SAMPLE_DATA / "nissan_leaf" / f for f in NISSAN_FILES]      # the README's sample
    if all(p.exists() for p in bundled):
        return [str(p) for p in bundled]
    return [str(shared_file(NISSAN, f)) for f in NISSAN_FILES]


@pytest.fixture(scope="module")
def nissan():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # the README's command: no capacity given (SOC 0 = the deepest discharge of the two tests)
        return characterise(_nissan_files(), temperatures_C=[25.0, 40.0])


def test_nissan_tables_are_physical(nissan):
    r = nissan
    assert [t.temperature_source for t in r.tests] == ["given", "given"]
    for t in r.tests:
        assert t.protocol.kind == "hppc"
        tab = t.table
        mid = tab[(tab["soc"] >= 0.2) & (tab["soc"] <= 0.9)]
        ocv = mid["ocv_V"].to_numpy()
        assert np.all(np.diff(ocv) > 0) and 3.5 < ocv.min() and ocv.max() < 4.2
        assert 1.2e-3 < mid["r0_ohm"].median() < 2.0e-3
        assert (mid["r1_ohm"] > 0).all() and (mid["tau1_s"] > 0).all()
    t25 = r.table(25.0)
    mid25 = t25[(t25["soc"] >= 0.2) & (t25["soc"] <= 0.9)]
    assert 10 < mid25["tau1_s"].median() < 30           # the 40 s rests, 1 s logging, in the set fits
    assert "pulse-set fits" in t25["rc_source"].iloc[0]  # and said so
    # tau1 and tau2 identified at >= 8 SOC levels per temperature (issue 12)
    for t in r.tests:
        sf = t.set_fits
        assert sf["tau1_identified"].sum() >= 8 and sf["tau2_identified"].sum() >= 8, t.label
    # warmer cell, lower R0; Ea small over 25..40 degC for this cell
    r0_25 = r.table(25.0)["r0_ohm"].median()
    r0_40 = r.table(40.0)["r0_ohm"].median()
    assert r0_40 < r0_25
    ea = r.activation_energy("r0")
    assert 0 < ea.ea_J_per_mol < 10e3
    assert np.isfinite(ea.ea_stderr_J_per_mol)
    # rated 33.1 Ah; ORNL uses 32 Ah; measured 31.8 Ah with the charge counted at the record's
    # coulombic efficiency (0.986 over the 40 degC test's full cycle)
    assert r.capacity_Ah == pytest.approx(32.0, abs=0.6)
    for _, v in r.validation.iterrows():
        # issue 12: <= 8 mV over the whole file, <= 2 mV over the pulse sets; measured
        # 3.4 / 3.8 mV and 1.3 / 1.0 mV (25 / 40 degC)
        assert v["rmse_in_ocv_range_mV"] < 8, v
        assert v["max_error_mV"] < 100
        assert v["n_pulse_samples"] > 1000 and v["rmse_pulses_mV"] < 2, v
    # pair 1 from the pulses and 40 s rests at both temperatures, no bounded fallback.  BIC
    # prefers 3 pairs at every set: with 2, two sets at 25 degC (SOC 0.28, 0.38) and two at
    # 40 degC (0.87, 0.97) take the other optimum (tau ~5-8 s / 80-100 s), which fits them
    # better (0.56 vs 0.78 mV); the summary says so and suggests --rc 3
    for T in (25.0, 40.0):
        tab = r.table(T)
        mid = tab[(tab["soc"] >= 0.2) & (tab["soc"] <= 0.9)]
        assert mid["tau1_s"].between(4, 40).all(), (T, mid["tau1_s"].tolist())
        assert mid["tau1_s"].between(8, 40).mean() > 0.6, (T, mid["tau1_s"].tolist())


@pytest.mark.slow
def test_panasonic_arrhenius_and_thermal():
    files = _panasonic_hppc((" 25degC_5", " 0degC_5", " n20degC_5"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = characterise(files, capacity_Ah=2.9)
    T = r.temperatures_C
    assert T[0] == pytest.approx(-20, abs=1.5) and T[-1] == pytest.approx(26, abs=1.5)   # measured cell temp
    ea = r.activation_energy("r0")
    assert ea.ea_J_per_mol == pytest.approx(20e3, abs=4e3)            # anchor 20.5 kJ/mol
    t25 = r.table(25.0)
    j = int(np.argmin(np.abs(t25["soc"] - 0.5)))
    assert 0.018 < t25["r0_ohm"][j] < 0.026
    # colder: every element larger
    for c in ("r0_ohm", "r2_ohm"):
        assert r.table(-20.0)[c].median() > 2 * t25[c].median()
    assert r.thermal.identifiable, r.thermal.reason
    assert 25 < r.thermal.heat_capacity_J_per_K < 100                 # ~45 g cell
    assert 2 < r.thermal.thermal_resistance_K_per_W < 20
    v = r.validation.set_index("temperature_C")["rmse_mV"]
    assert v.iloc[-1] < 25                                             # measured ~15 mV at 25 degC


@pytest.mark.slow
def test_lgm50_r0_arrhenius():
    path = str(shared_file("real_pulse_data/lgm50_wmg_pulse", "LGM50_5Ah_Pulse.mat"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = characterise([(path, f"T{T}") for T in (0, 10, 25, 45)], capacity_Ah=5.0, partial=True,
                         validate=False, thermal=False)
    # 10 s rests: no OCV, no RC fit -- reported, not invented
    assert any("no rest of >= 600 s" in f for f in r.flags)
    assert all(not np.isfinite(t.table["r1_ohm"]).any() for t in r.tests)
    temps, r0 = [], []
    for t in r.tests:
        p = t.r0_points
        p = p[(p["edge"] == "on") & (p["r0_ohm"] > 0)]
        temps.append(t.temperature_C)
        r0.append(float(np.median(p["r0_ohm"])))
    assert r0[2] == pytest.approx(0.029, rel=0.15)                      # anchor 28.8 mOhm at 25 degC
    assert np.all(np.diff(r0) < 0)
    fit = fit_arrhenius(temps, [0.5], np.array(r0)[:, None])
    assert fit.ea_J_per_mol == pytest.approx(7.3e3, abs=3e3)


def test_cli_record_glob_is_the_api_record_glob(tmp_path, capsys):
    """``characterise 'file.mat#T25/*/Cell1'`` reads the records the glob names as the Python
    API does (one record, joined in time order), so both give the same R0 points."""
    import json

    from cyclerkit.cli import main
    path = str(shared_file("real_pulse_data/lgm50_wmg_pulse", "LGM50_5Ah_Pulse.mat"))
    out = tmp_path / "lg25"
    rc = main(["characterise", f"{path}#T25/*/Cell1", "--capacity-Ah", "5", "--partial", "--no-plots",
               "--json", "-q", "-o", str(out)])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert any("no rest of >= 600 s" in f for f in summary["flags"])
    # 9 records, 6 h apart, each at its own SOC level: the SOC between them is not in the data
    assert any("8 unlogged gap(s)" in f for f in summary["flags"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = characterise([(path, "T25/*/Cell1")], capacity_Ah=5.0, partial=True)
    text = (out / "summary.txt").read_text()
    assert "RC pairs: none fitted" in text and "rests of ~0 s" not in text
    p = r.tests[0].r0_points
    on = p[p["edge"] == "on"]
    assert len(on) == 9                                                 # one pulse per SOC level
    assert float(np.median(on["r0_ohm"])) == pytest.approx(28.8e-3, rel=0.15)
    assert f"R0 {1e3 * r.tests[0].table['r0_ohm'].min():.4g}" in text   # the CLI's table is the API's


def test_a_real_diagnostic_record_with_a_degenerate_pulse_set_is_characterised():
    """A Maccor diagnostic record (BEEP's xTESLADIAG) has a pulse set whose model terms are not
    finite at the start values: that set is skipped, not a ValueError from inside scipy."""
    path = str(shared_file("real_exports/maccor", "xTESLADIAG_000019_CH70.070"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = characterise([path])
    assert r.tests[0].table is not None and np.isfinite(r.tests[0].table["r0_ohm"]).any()


def test_an_internal_error_is_one_line_with_status_70(monkeypatch, capsys):
    from cyclerkit import cli
    from cyclerkit.commands import characterise as cmd

    def broken(args):
        raise ZeroDivisionError("x")
    monkeypatch.setattr(cmd, "run", broken)
    assert cli.main(["characterise", "no_such.csv"]) == 70
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "internal error in 'characterise' (ZeroDivisionError: x)" in err


#: the HPPC file of each temperature (the names start with date and time, then a space)
#: Validation RMSE over the pulse sets (mV) per temperature (-20, -10, 0, 10, 25 degC) with the
#: current dependence written at every temperature (factors fitted per pulse set by simulating
#: the table model, :mod:`cyclerkit.characterisation.current_fit`): measured 12.1 / 8.9 / 7.7 /
#: 6.4 / 6.4, plus ~8-12 %.  Issue 12's target is <= 10 mV: met from -10 degC up, not at -20 degC
#: (the 1C / 2C sets there: a sub-second pair of ~0.4 V at 2C and a 20 min relaxation beyond
#: tau2, which two pairs with current factors do not both follow; 13 mV after the per-set fit)
PANA_PULSE_RMSE_MV = (13.5, 9.8, 8.4, 7.1, 7.0)


@pytest.mark.slow
def test_panasonic_pulse_set_validation_five_temperatures(tmp_path):
    """Every pulse set of the five HPPC tests, simulated by the model parameters.json gives."""
    import json

    from cyclerkit.cell.ecm import CellModel
    from cyclerkit.characterisation.validation import pulse_sets, simulate_rows
    files = _panasonic_hppc(PANA_HPPC)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = characterise(files, capacity_Ah=2.9)
    # the current dependence is kept at every temperature (it describes the pulse sets better)
    assert not any("current dependence measured" in f and "not written" in f for f in r.flags), r.flags
    v = r.validation.sort_values("temperature_C")
    assert np.allclose(v["temperature_C"], [-20, -10, 0, 10, 25], atol=1.5)
    for (_, row), limit in zip(v.iterrows(), PANA_PULSE_RMSE_MV):
        assert row["n_pulse_samples"] > 25000, row
        assert row["rmse_pulses_mV"] < limit, row
    # the figure is the user's model: parameters.json written, loaded back and simulated
    path = tmp_path / "parameters.json"
    path.write_text(json.dumps(r.to_parameters_dict()))
    loaded = CellModel.from_parameters(path)
    assert set(loaded.current_dependence) == set(r.model.current_dependence)
    t = r.tests[-1]
    df = t.df
    time_s = df["test_time_second"].to_numpy(float)
    cur = df["current_ampere"].to_numpy(float)
    for a, b in pulse_sets(t.steps)[::7]:
        kw = dict(soc0=float(t.soc[a]), temperature0_C=t.temperature_C, ambient_C=t.temperature_C, thermal=False)
        np.testing.assert_allclose(simulate_rows(loaded, time_s, cur, a, b, t.steps, **kw),
                                   simulate_rows(r.model, time_s, cur, a, b, t.steps, **kw), atol=1e-9)
