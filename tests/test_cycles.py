"""Per-cycle summary (cyclerkit.cycles): against the vendors' own per-cycle
figures in real exports, and against synthetic cycling with known charge."""
from __future__ import annotations

import io

import numpy as np
import pandas as pd
import pytest

from cyclerkit.characterisation.cycles import CYCLE_COLUMNS, counter_increments, cycles
from cyclerkit.errors import DataError
from tests.conftest import shared_file


def _read(path):
    from cyclerkit.parsers import read
    return read(path)[0]


# ----------------------------------------------------------------------------- real exports

def test_neware_matches_the_cycle_rows_of_the_file():
    """The Neware 'regular' export prints its own cycle table (Chg./DChg. Cap. and
    Energy to 1e-5, times to the second): every cycle agrees within half a digit."""
    p = shared_file("real_exports", "neware", "nw_regular_export_ife_example.csv")
    text = p.read_text(encoding="ascii", errors="replace").splitlines(keepends=True)
    vendor = pd.read_csv(io.StringIO("".join(l for l in text if not l.startswith(","))), usecols=range(8))
    c = cycles(_read(p))
    assert list(c["cycle"]) == list(vendor["Cycle Index"])
    half = 0.5e-5 + 1e-12
    assert np.abs(c["charge_capacity_Ah"] - vendor["Chg. Cap.(Ah)"]).max() <= half
    assert np.abs(c["discharge_capacity_Ah"] - vendor["DChg. Cap.(Ah)"]).max() <= half
    assert np.abs(c["charge_energy_Wh"] - vendor["Chg. Energy(Wh)"]).max() <= half
    assert np.abs(c["discharge_energy_Wh"] - vendor["DChg. Energy(Wh)"]).max() <= half
    # Neware's efficiency is DChg/Chg in percent, printed to 0.01 %
    assert np.abs(100 * c["coulombic_efficiency"] - vendor["Chg.-DChg. Eff(%)"]).max() < 0.01
    secs = lambda s: pd.to_timedelta(s).dt.total_seconds()  # noqa: E731
    assert np.abs(c["charge_time_s"] - secs(vendor["Chg. Time"])).max() <= 1.0
    assert np.abs(c["discharge_time_s"] - secs(vendor["DChg. Time"])).max() <= 1.0
    assert c.attrs["cycle_source"] == "vendor"


@pytest.mark.parametrize("name", ["arbin_example.res", "bs542_004_gr_li_50ua_50mv_1v_191020_Channel_11.xlsx"])
def test_arbin_matches_the_counters_at_each_cycle_end(name):
    """Arbin's Charge/Discharge Capacity and Energy restart at every Cycle_Index:
    the value on a cycle's last row is Arbin's own figure for that cycle."""
    df = _read(shared_file("real_exports", "arbin", name))
    c = cycles(df)
    vendor = df.groupby("cycle_count")[["schedule_charging_capacity_ah", "schedule_discharging_capacity_ah",
                                       "schedule_charging_energy_wh", "schedule_discharging_energy_wh"]].last()
    got = c.set_index("cycle")[["charge_capacity_Ah", "discharge_capacity_Ah", "charge_energy_Wh",
                                "discharge_energy_Wh"]]
    np.testing.assert_allclose(got.to_numpy(), vendor.to_numpy(), rtol=0, atol=1e-12)
    # the integral of the logged current agrees with Arbin's counters to < 1 % of a cycle's charge
    integ = cycles(df.drop(columns=[x for x in df if "capacity" in x or "energy" in x]))
    assert integ.attrs["capacity_source"] == "integrated current"
    scale = vendor["schedule_discharging_capacity_ah"].max()
    assert np.abs(integ["discharge_capacity_Ah"].to_numpy()
                  - vendor["schedule_discharging_capacity_ah"].to_numpy()).max() < 0.01 * scale


def _maccor_vendor_cycles(path, skiprows, cap="Amp-hr", energy="Watt-hr", scale=1.0):
    """Maccor's own per-cycle figures: its Amp-hr / Watt-hr accumulate while the
    State (C / D) stays the same and restart when it changes; the value on the
    last row of each run of one state, summed per Cyc#."""
    raw = pd.read_csv(path, sep="\t", skiprows=skiprows, encoding="latin-1")
    run = (raw["State"] != raw["State"].shift()).cumsum()
    ends = raw.groupby(run).agg(cyc=("Cyc#", "first"), st=("State", "first"), q=(cap, "last"), e=(energy, "last"))
    out = ends.pivot_table(index="cyc", columns="st", values=["q", "e"], aggfunc="sum").fillna(0.0) / scale
    return out


def test_maccor_milli_unit_export_matches_state_runs():
    p = shared_file("real_exports", "maccor", "maccor_three.txt")
    vendor = _maccor_vendor_cycles(p, 4, "mAmp-hr", "mWatt-hr", scale=1000.0)
    c = cycles(_read(p)).set_index("cycle")
    assert list(c.index) == list(vendor.index) and len(c) == 15
    # printed to 1e-4 mAh / mWh
    for mine, theirs in (("charge_capacity_Ah", ("q", "C")), ("discharge_capacity_Ah", ("q", "D")),
                         ("charge_energy_Wh", ("e", "C")), ("discharge_energy_Wh", ("e", "D"))):
        assert np.abs(c[mine] - vendor[theirs]).max() <= 0.5e-7 + 1e-12, mine
    # a real cell fades: retention falls below 1 and CE of the later cycles is just under 1
    assert c["capacity_retention"].iloc[-1] < 0.98
    assert ((c["coulombic_efficiency"].iloc[1:] > 0.98) & (c["coulombic_efficiency"].iloc[1:] < 1.0)).all()


def test_maccor_loops_inside_one_vendor_cycle():
    """xTESLADIAG runs ~30 charge/discharge loops with Cyc# at 1: by='auto' counts
    the loops; by='vendor' keeps Maccor's counter and its figures."""
    p = shared_file("real_exports", "maccor", "xTESLADIAG_000019_CH70.070")
    df = _read(p)
    auto = cycles(df)
    assert auto.attrs["cycle_source"] == "steps"
    assert 28 <= len(auto) <= 34
    full = auto[(auto["charge_capacity_Ah"] > 2) & (auto["discharge_capacity_Ah"] > 2)]
    assert len(full) >= 25
    assert full["coulombic_efficiency"].between(0.95, 1.07).all()
    vendor = _maccor_vendor_cycles(p, 1)
    v = cycles(df, by="vendor").set_index("cycle")
    assert list(v.index) == list(vendor.index)
    assert np.abs(v["charge_capacity_Ah"] - vendor[("q", "C")]).max() <= 0.5e-10 + 1e-9
    assert np.abs(v["discharge_capacity_Ah"] - vendor[("q", "D")]).max() <= 0.5e-10 + 1e-9
    # the loops partition the vendor cycles' charge
    assert auto["discharge_capacity_Ah"].sum() == pytest.approx(v["discharge_capacity_Ah"].sum(), rel=1e-12)


# ----------------------------------------------------------------------------- synthetic

@pytest.fixture(scope="module")
def fading():
    """Five CC-CV / rest / CC discharge / rest cycles whose discharge stops at a
    known charge: 2.7, 2.6, ..., 2.3 Ah (a cell that 'fades' by 0.1 Ah a cycle)."""
    from cyclerkit.cell import synthetic as sy
    cell = sy.reference_cell("nmc", capacity_Ah=3.0, thermal=True)
    run = sy.CyclerRun(cell, 25.0, soc0=0.3, logging=sy.LoggingConfig(rest_dt_s=30.0, active_dt_s=5.0))
    depths = [2.7, 2.6, 2.5, 2.4, 2.3]
    for k, q in enumerate(depths, start=1):
        run.cycle = k
        run.cccv_charge(1.5, step_id=1, cutoff_A=0.15)
        run.rest(600.0, step_id=3)
        run.cc(-1.5, step_id=4, capacity_Ah=q, v_limit_V=2.5)
        run.rest(600.0, step_id=5)
    return run.frame(), np.array(depths)


def test_synthetic_cycles_recover_the_programmed_discharge(fading):
    df, depths = fading
    c = cycles(df)
    assert list(c.columns) == list(CYCLE_COLUMNS)
    assert list(c["cycle"]) == [1, 2, 3, 4, 5]
    np.testing.assert_allclose(c["discharge_capacity_Ah"], depths, rtol=2e-3)
    np.testing.assert_allclose(c["capacity_retention"], depths / depths[0], rtol=3e-3)
    # charges put back what the previous discharge took (the cell comes back to full)
    np.testing.assert_allclose(c["charge_capacity_Ah"].iloc[1:], depths[:-1], rtol=0.02)
    assert (c["mean_charge_voltage_V"] > c["mean_discharge_voltage_V"]).all()
    assert ((c["energy_efficiency"].iloc[1:] > 0.8) & (c["energy_efficiency"].iloc[1:] < 1.0)).all()
    assert c["max_temperature_C"].gt(25.0).all()
    assert c["duration_s"].sum() == pytest.approx(df["test_time_second"].iloc[-1] - df["test_time_second"].iloc[0])
    # 1.5 A for the programmed charge: discharge time = depth / 1.5 A
    np.testing.assert_allclose(c["discharge_time_s"], depths / 1.5 * 3600, rtol=0.01)


def test_integrated_current_agrees_with_counters(fading):
    df, depths = fading
    bare = df.drop(columns=["charging_capacity_ah", "discharging_capacity_ah"])
    c = cycles(bare)
    assert c.attrs["capacity_source"] == "integrated current"
    assert c.attrs["energy_source"] == "integrated current x voltage"
    np.testing.assert_allclose(c["discharge_capacity_Ah"], depths, rtol=3e-3)


def test_current_only_record_finds_cycles_from_charge_after_discharge(fading):
    df, depths = fading
    bare = df[["test_time_second", "voltage_volt", "current_ampere"]]
    c = cycles(bare)
    assert c.attrs["cycle_source"] == "current"
    assert len(c) == 5
    np.testing.assert_allclose(c["discharge_capacity_Ah"], depths, rtol=3e-3)


def test_counter_restarts_and_noise():
    x = np.array([0.0, 0.5, 1.0, 0.9999, 1.2, 0.1, 0.4, np.nan, 0.6, 0.0])
    inc = counter_increments(x)
    # rise 0.5 + 0.5, noise 0, rise 0.2001, restart 0.1, 0.3, NaN carried, 0.2, restart to 0
    np.testing.assert_allclose(inc, [0, 0.5, 0.5, 0, 0.2001, 0.1, 0.3, 0, 0.2, 0], atol=1e-12)


def test_reference_cycle_and_errors(fading):
    df, depths = fading
    c = cycles(df, reference_cycle=3)
    assert c.loc[c["cycle"] == 3, "capacity_retention"].item() == pytest.approx(1.0)
    with pytest.raises(DataError, match="reference cycle 9"):
        cycles(df, reference_cycle=9)
    with pytest.raises(DataError, match="cycle_count"):
        cycles(df.drop(columns=["cycle_count"]), by="vendor")
    with pytest.raises(DataError, match="voltage_volt"):
        cycles(df.drop(columns=["voltage_volt"]))
    with pytest.raises(DataError, match="by="):
        cycles(df, by="moon")
    empty = cycles(df.iloc[:0])
    assert empty.empty and list(empty.columns) == list(CYCLE_COLUMNS)
