"""RC-pair fits (cyclerkit.characterisation.rc_fit) on data with known parameters."""
from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest
from conftest import shared_file

from cyclerkit.cell import synthetic as sy
from cyclerkit.errors import DataError
from cyclerkit.characterisation.rc_fit import fit_all, fit_pulse_rest, fit_relaxation, log_decimate
from cyclerkit.characterisation.segment import segment_steps
from cyclerkit.characterisation.soc import estimate_capacity, soc_trace


def _relaxation(t, I, tp, ocv, r, tau):
    """Exact n-RC relaxation after a pulse of I (A, > 0 charge) lasting tp from rest."""
    v = np.full_like(t, ocv)
    for rk, tk in zip(r, tau):
        v += I * rk * (1 - np.exp(-tp / tk)) * np.exp(-t / tk)
    return v


def test_relaxation_fit_recovers_two_rc_pairs_with_noise_and_quantisation():
    rng = np.random.default_rng(3)
    t = np.r_[np.arange(0.1, 10, 0.1), np.arange(10, 3600, 1.0)]
    v = _relaxation(t, -1.5, 720.0, 3.70, [0.010, 0.015], [20.0, 400.0])
    v = np.round((v + rng.normal(0, 0.3e-3, t.size)) / 1e-4) * 1e-4
    fit = fit_relaxation(t, v, current_A=-1.5, pulse_duration_s=720.0, n_rc=2, t_edge_s=0.0)
    assert fit.success and fit.at_bound == []
    assert fit.r_ohm[0] == pytest.approx(0.010, rel=0.05)
    assert fit.tau_s[0] == pytest.approx(20.0, rel=0.05)
    assert fit.r_ohm[1] == pytest.approx(0.015, rel=0.05)
    assert fit.tau_s[1] == pytest.approx(400.0, rel=0.05)
    assert fit.ocv_V == pytest.approx(3.70, abs=2e-4)
    assert fit.c_F[1] == pytest.approx(fit.tau_s[1] / fit.r_ohm[1])
    assert fit.rmse_mV == pytest.approx(0.3, rel=0.2)                # the noise level, on all samples
    assert len(fit.residuals_V) == len(t) and fit.n_points <= 1000
    # the standard errors are honest: the truth lies within 4 sigma
    for name, true in (("r1", 0.010), ("tau1", 20.0), ("r2", 0.015), ("tau2", 400.0)):
        val = {"r1": fit.r_ohm[0], "tau1": fit.tau_s[0], "r2": fit.r_ohm[1], "tau2": fit.tau_s[1]}[name]
        assert abs(val - true) < 4 * fit.stderr[name]
    text = fit.report()
    assert "OK" in text and "tau2" in text and "mOhm" in text


def test_short_pulse_amplitude_correction():
    # a 10 s pulse charges the 400 s branch to only 2.5 %: the correction recovers R2 anyway
    t = np.arange(0.1, 1800, 0.1)
    v = _relaxation(t, 3.0, 10.0, 3.9, [0.010, 0.015], [5.0, 150.0])
    fit = fit_relaxation(t, v, current_A=3.0, pulse_duration_s=10.0, n_rc=2, t_edge_s=0.0)
    assert fit.success
    assert fit.r_ohm == pytest.approx([0.010, 0.015], rel=1e-3)
    assert fit.tau_s == pytest.approx([5.0, 150.0], rel=1e-3)


def test_unidentifiable_pair_is_flagged_not_reported_as_good():
    # tau2 = 400 s but the rest lasts 300 s: the bound tau <= rest/3 is hit and the fit says so
    rng = np.random.default_rng(0)
    t = np.arange(1.0, 300.0, 1.0)
    v = _relaxation(t, -1.5, 720.0, 3.7, [0.010, 0.015], [20.0, 400.0]) + rng.normal(0, 0.2e-3, t.size)
    fit = fit_relaxation(t, v, current_A=-1.5, pulse_duration_s=720.0, n_rc=2, t_edge_s=0.0)
    assert not fit.success
    assert "tau2" in fit.at_bound
    assert fit.tau_bounds_s == pytest.approx((3.0, 299.0 / 3))
    assert "AT BOUND" in fit.report() and "NOT RELIABLE" in fit.report()


def test_errors_for_data_that_cannot_identify_a_time_constant():
    t = np.arange(0.0, 8.0, 1.0)
    with pytest.raises(DataError, match="cannot identify a time constant"):
        fit_relaxation(t, 3.7 + 0.01 * np.exp(-t / 3), current_A=-1.0, pulse_duration_s=10.0, n_rc=1)
    with pytest.raises(DataError, match="samples"):
        fit_relaxation(t[:5], np.full(5, 3.7), current_A=-1.0, pulse_duration_s=10.0, n_rc=2)
    with pytest.raises(DataError, match="no current"):
        fit_relaxation(np.arange(100.0), np.full(100, 3.7), current_A=0.0, pulse_duration_s=10.0)


def test_warm_start_and_decimation():
    t = np.arange(0.5, 3600, 0.5)
    v = _relaxation(t, -2.0, 600.0, 3.6, [0.008, 0.012], [30.0, 500.0])
    cold = fit_relaxation(t, v, current_A=-2.0, pulse_duration_s=600.0, t_edge_s=0.0)
    warm = fit_relaxation(t, v, current_A=-2.0, pulse_duration_s=600.0, t_edge_s=0.0, warm_start=cold)
    assert warm.success and warm.tau_s == pytest.approx(cold.tau_s, rel=1e-4)
    assert "warm start" in warm.message or "linear" in warm.message
    idx = log_decimate(t, 200)
    assert len(idx) <= 202 and idx[0] == 0 and idx[-1] == len(t) - 1
    assert np.all(np.diff(t[idx]) > 0)


def test_log_bin_keeps_every_sample_in_its_mean():
    from cyclerkit.characterisation.rc_result import log_bin
    rng = np.random.default_rng(5)
    t = np.r_[np.arange(0.1, 60, 0.1), np.arange(60, 3600, 10.0)]
    v = rng.normal(size=t.size)
    tb, vb, n = log_bin(t, v, 300)
    assert len(tb) <= 302 and n.sum() == t.size and np.all(np.diff(tb) > 0)
    # bin means: the counts' weighted sums are the samples' sums
    assert np.sum(n * vb) == pytest.approx(v.sum()) and np.sum(n * tb) == pytest.approx(t.sum())
    assert n[0] == 1 and n.max() > 1                        # single samples early, averages later
    t2, v2, n2 = log_bin(t[:100], v[:100], 300)             # few samples: all kept as they are
    assert np.array_equal(t2, t[:100]) and np.array_equal(v2, v[:100]) and (n2 == 1).all()


def test_relaxation_fit_uses_the_information_of_every_sample():
    # a rest logged 0.1 s for 60 s, then 10 s: 954 samples, more than max_points; the fit's
    # tau1 standard error is the Cramer-Rao bound of all samples (keeping one sample per
    # log bin instead dropped ~350 of the 600 fast ones: ~35 % larger error)
    t = np.r_[np.arange(0.1, 60, 0.1), np.arange(60, 3600, 10.0)]
    I, tp, r, tau, sigma = -1.5, 720.0, [0.0056, 0.0076], [18.5, 325.0], 0.3e-3
    v0 = _relaxation(t, I, tp, 3.9, r, tau)
    cols = [np.ones_like(t)]
    for rk, tk in zip(r, tau):
        g = I * rk * (1 - np.exp(-tp / tk))
        cols += [(1 - np.exp(-tp / tk)) * I * np.exp(-t / tk),
                 g * np.exp(-t / tk) * t / tk ** 2 - I * rk * np.exp(-tp / tk) * tp / tk ** 2 * np.exp(-t / tk)]
    J = np.column_stack(cols)
    crb = np.sqrt(np.linalg.inv(J.T @ J)[2, 2]) * sigma
    rng = np.random.default_rng(11)
    z = []
    for _ in range(6):
        v = v0 + rng.normal(0, sigma, t.size)
        fit = fit_relaxation(t, v, current_A=I, pulse_duration_s=tp, n_rc=2, t_edge_s=0.0, max_points=600)
        assert fit.success and fit.n_points <= 602
        assert fit.stderr["tau1"] == pytest.approx(crb, rel=0.15)
        z.append((fit.tau_s[0] - tau[0]) / fit.stderr["tau1"])
    assert np.max(np.abs(z)) < 3.5 and abs(np.mean(z)) < 1.5


def test_pulse_rest_fit_on_exact_ecm_response():
    # whole pulse + rest (exact ZOH ECM), OCV moving linearly with charge
    dt = 1.0
    t = np.arange(0.0, 4000.0, dt)
    i = np.where((t >= 100) & (t < 820), -1.5, 0.0)
    r0, r1, tau1, r2, tau2 = 0.02, 0.01, 20.0, 0.015, 400.0
    v1 = np.zeros_like(t)
    v2 = np.zeros_like(t)
    for n in range(1, len(t)):
        a1, a2 = np.exp(-dt / tau1), np.exp(-dt / tau2)
        v1[n] = a1 * v1[n - 1] + r1 * (1 - a1) * i[n - 1]
        v2[n] = a2 * v2[n - 1] + r2 * (1 - a2) * i[n - 1]
    q = np.concatenate(([0.0], np.cumsum(i[:-1] * dt))) / 3600.0
    v = 3.7 + 0.25 * q + r0 * i + v1 + v2
    fit = fit_pulse_rest(t, i, v, n_rc=2)
    assert fit.success, fit.message
    assert fit.r0_ohm == pytest.approx(r0, rel=0.01)
    assert fit.r_ohm == pytest.approx([r1, r2], rel=0.02)
    assert fit.tau_s == pytest.approx([tau1, tau2], rel=0.02)
    assert fit.extra["ocv_slope_V_per_Ah"] == pytest.approx(0.25, rel=0.05)
    assert fit.ocv_V == pytest.approx(3.7 + 0.25 * q[-1], abs=1e-3)



def test_fit_report_shows_standard_errors_and_correlations():
    # a noisy pulse + rest: R0 gets an honest standard error (R0 is not an RC pair: its error
    # survives the renumbering of the pairs by tau) and the report lists the correlations
    rng = np.random.default_rng(7)
    dt = 1.0
    t = np.arange(0.0, 4000.0, dt)
    i = np.where((t >= 100) & (t < 820), -1.5, 0.0)
    r0, r1, tau1, r2, tau2 = 0.02, 0.01, 20.0, 0.015, 400.0
    v1 = np.zeros_like(t)
    v2 = np.zeros_like(t)
    for n in range(1, len(t)):
        a1, a2 = np.exp(-dt / tau1), np.exp(-dt / tau2)
        v1[n] = a1 * v1[n - 1] + r1 * (1 - a1) * i[n - 1]
        v2[n] = a2 * v2[n - 1] + r2 * (1 - a2) * i[n - 1]
    v = 3.7 + r0 * i + v1 + v2 + rng.normal(0, 0.3e-3, t.size)
    fit = fit_pulse_rest(t, i, v, n_rc=2, fit_ocv_slope=False)
    assert fit.success, fit.message
    assert 0 < fit.stderr["r0"] and abs(fit.r0_ohm - r0) < 4 * fit.stderr["r0"]
    assert fit.correl and all(-1 <= c <= 1 for c in fit.correl.values())
    assert ("r1", "tau1") in fit.correl or ("tau1", "r1") in fit.correl
    text = fit.report()
    r0_line = next(line for line in text.splitlines() if line.strip().startswith("r0 "))
    assert "(n/a)" not in r0_line and f"{fit.stderr['r0'] * 1e3:.4g}" in r0_line
    shown = re.findall(r"C\((\w+), (\w+)\)\s+= ([+-][0-9.]+)", text)
    big = {k for k, c in fit.correl.items() if abs(c) >= 0.1}
    assert {(a, b) for a, b, _ in shown} == big
    for a, b, c in shown:
        assert float(c) == pytest.approx(fit.correl[(a, b)], abs=1e-4)


def _truth_at_rests(cell, s, truth, res):
    rows = s.set_index("step").loc[res["step"], "stop_row"].to_numpy() - 1
    return cell.lookup(truth["soc"].to_numpy()[rows], 25.0)


@pytest.mark.parametrize("method", ["relaxation", "pulse_rest"])
def test_fit_all_recovers_the_reference_cell(paper, method):
    cell, df, truth, s, soc = paper
    res = fit_all(df, s, soc, n_rc=2, method=method,
                  compare_n=(1, 2, 3) if method == "relaxation" else (1, 2))
    assert len(res) == 20 - 2          # every rest after a CC step (two of the 20 rests follow CV charges)
    for col in ("step", "soc", "direction", "pulse_current_A", "pulse_duration_s", "rest_s", "n_rc", "r1_ohm",
                "r1_stderr_ohm", "tau1_s", "tau1_stderr_s", "c1_F", "r2_ohm", "r2_stderr_ohm", "tau2_s",
                "tau2_stderr_s", "c2_F", "ocv_V", "rmse_mV", "at_bound", "bic_n1", "bic_n2", "bic_n3",
                "n_rc_supported"):
        assert col in res.columns
    want = _truth_at_rests(cell, s, truth, res)
    # the whole-pulse fit sees one R1 for a window over which the true R1 moves by up to 40 %
    # below 30 % SOC (R1 ~ 1 + exp(-SOC / 0.12)), so it is compared where R1(SOC) is flat
    lo = 0.15 if method == "relaxation" else 0.3
    ok = res["soc"].between(lo, 0.95).to_numpy()
    assert ok.sum() >= 10
    sub = res[ok]
    assert sub["success"].all() and (sub["at_bound"] == "").all()

    def err(col):
        return np.abs(sub[col].to_numpy() / np.asarray(want[col])[ok] - 1)

    assert err("r1_ohm").max() < 0.10 and err("tau1_s").max() < 0.10
    assert err("r2_ohm").max() < 0.25 and err("tau2_s").max() < 0.25
    assert (sub["rmse_mV"] < 1.0).all()
    assert (sub["n_rc_supported"] == 2).all()
    if method == "pulse_rest":
        # a by-product here (R0 from the edges is cyclerkit.characterisation.resistance's job, within 3 %); the whole-
        # window value also absorbs the hysteresis transition after a reversal
        assert err("r0_ohm").max() < 0.06
        assert np.median(err("r0_ohm")) < 0.01


def test_bic_prefers_one_pair_for_a_one_rc_cell():
    cell = sy.reference_cell("nmc", capacity_Ah=3.0, n_rc=1, thermal=False)
    df = sy.paper_pulse_rest_test(cell, 25.0, both_directions=False)
    s = segment_steps(df)
    res = fit_all(df, s, soc_trace(df, 3.0, steps=s), n_rc=1)
    mid = res[res["soc"].between(0.2, 0.9)]
    assert (mid["n_rc_supported"] == 1).mean() >= 0.8
    assert mid["success"].all()


def test_hppc_short_rests_flag_the_slow_pair(paper):
    cell = sy.reference_cell("nmc", capacity_Ah=3.0, thermal=False)
    df = sy.hppc_test(cell, 25.0)
    s = segment_steps(df)
    res = fit_all(df, s, soc_trace(df, 3.0, steps=s), n_rc=2, compare_n=(1, 2))
    short = res[res["rest_s"] < 100]
    # 40 s rests after 10 s pulses cannot hold tau2 ~ 400 s: never reported as a good 2-RC fit
    assert len(short) >= 10
    assert not short["success"].any()
    assert short["at_bound"].str.len().gt(0).all()
    assert (short["n_rc_supported"] <= 1).all()


def test_fit_all_errors():
    df = pd.DataFrame({"test_time_second": np.arange(1000.0), "voltage_volt": 3.7,
                       "current_ampere": np.full(1000, -1.0)})
    with pytest.raises(DataError, match="no rest"):
        fit_all(df, segment_steps(df), np.zeros(1000))
    df2 = pd.DataFrame({"test_time_second": np.arange(1000.0), "voltage_volt": 3.7, "current_ampere": 0.0})
    with pytest.raises(DataError, match="pulse"):
        fit_all(df2, segment_steps(df2), np.zeros(1000))
    with pytest.raises(DataError, match="method"):
        fit_all(df2, segment_steps(df2), np.zeros(1000), method="magic")


def test_real_nissan_one_hour_rests():
    import cyclerkit
    df, _ = cyclerkit.read(shared_file("real_pulse_data", "nissan_leaf_ornl_hppc",
                                       "NissanLeaf-cell-Low-Current-HPPC-25C-2.csv"))
    s = segment_steps(df)
    soc = soc_trace(df, estimate_capacity(df, s).capacity_Ah, steps=s)
    res = fit_all(df, s, soc, n_rc=2, compare_n=(2,))
    long = res[res["rest_s"] > 3000]
    assert len(long) == 9
    # 2-RC on the 1 h rests (60 s logging, 1 mV resolution): RMSE below 1 mV
    assert (long["rmse_mV"] < 1.0).all()
    # 60 s logging cannot resolve a time constant below 3 x 60 s: flagged where the fit wants one
    assert np.allclose(long["dt_s"], 60.0, atol=1.0)
    assert long["at_bound"].str.contains("tau1").all() and not long["success"].any()
    # method="auto" falls back to the whole CC step + rest, which sees both pairs (1 s logging
    # during the 10 % step): good 2-RC fits with tau1 ~ 20-70 s, tau2 ~ 450-800 s, RMSE < 1 mV
    auto = fit_all(df, s, soc, n_rc=2, method="auto", compare_n=(2,))
    la = auto[auto["rest_s"] > 3000]
    mid = la[la["soc"].between(0.1, 0.95)]
    assert (mid["method"] == "pulse_rest").all() and mid["success"].all()
    assert mid["tau1_s"].between(10, 100).all() and mid["tau2_s"].between(300, 900).all()
    # R0 of the whole-window fit agrees with the 30 A edges (~1.57 mOhm)
    assert 1.5e-3 < mid["r0_ohm"].median() < 1.65e-3 and (mid["r0_ohm"] < 2e-3).all()
    assert (mid["rmse_mV"] < 1.1).all()


def test_three_pairs_with_long_rests():
    # 4 h rests resolve a third, slow pair (tau3 = 3000 s): BIC picks 3 and the values are close
    cell = sy.reference_cell("nmc", capacity_Ah=3.0, n_rc=3, thermal=False)
    df = sy.paper_pulse_rest_test(cell, 25.0, both_directions=False, rest_s=4 * 3600, max_steps=6)
    s = segment_steps(df)
    res = fit_all(df, s, soc_trace(df, 3.0, steps=s), n_rc=3)
    mid = res[res["soc"].between(0.3, 0.95)]
    assert len(mid) >= 4
    assert (mid["n_rc_supported"] == 3).all() and mid["success"].all()
    want = cell.lookup(mid["soc"].to_numpy(), 25.0)
    assert np.max(np.abs(mid["tau1_s"].to_numpy() / want["tau1_s"] - 1)) < 0.10
    assert np.max(np.abs(mid["tau3_s"].to_numpy() / want["tau3_s"] - 1)) < 0.5
    assert {"r3_ohm", "r3_stderr_ohm", "tau3_s", "tau3_stderr_s", "c3_F"} <= set(res.columns)


def test_pulses_too_short_for_the_sampling_is_a_clear_error():
    # 10 s pulses and 60 s rests logged every 10 s: no time constant between 3 samples (30 s) and
    # rest / 3 (17 s) can be identified
    i = np.r_[np.zeros(30), np.tile(np.r_[-1.0, np.zeros(6)], 6)]
    t = 10.0 * np.arange(len(i))
    df = pd.DataFrame({"test_time_second": t, "voltage_volt": 3.7 + 0.02 * i, "current_ampere": i})
    s = segment_steps(df)
    assert (s["kind"] == "pulse_discharge").sum() == 6
    with pytest.raises(DataError, match="no pulse/rest could be fitted.*longer rest or faster logging"):
        fit_all(df, s, np.full(len(t), 0.5), min_rest_samples=4)
    # a flat rest (no relaxation at all) is fitted but never reported as good
    flat = pd.DataFrame({"test_time_second": np.arange(400.0), "voltage_volt": 3.7,
                         "current_ampere": np.r_[np.zeros(50), np.full(50, -1.0), np.zeros(300)]})
    res = fit_all(flat, segment_steps(flat), np.full(400, 0.5), compare_n=(1, 2))
    assert not res["success"].any() and (res["n_rc_supported"] == 0).all()
