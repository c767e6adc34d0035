"""Binary formats through the optional libraries (galvani, fastnda): the
binary file must give the same record as its text twin."""
from __future__ import annotations

import shutil

import numpy as np
import pytest

import cyclerkit
from conftest import shared_file


def test_mpr_matches_its_mpt_twin():
    pytest.importorskip("galvani")
    mpr = shared_file("real_exports", "biologic", "mb.issue_95.mpr")
    mpt = shared_file("real_exports", "biologic", "mb.issue_95.mpt")
    b, mb = cyclerkit.read(mpr)
    t, mt = cyclerkit.read(mpt)
    assert mb.format == "biologic_mpr" and mt.format == "biologic_mpt"
    assert len(b) == len(t) == 33
    for col in ("test_time_second", "voltage_volt", "current_ampere"):
        np.testing.assert_allclose(b[col], t[col], rtol=1e-6, atol=1e-9)
    assert mb.start_time_utc == mt.start_time_utc
    assert (b["current_ampere"] < 0).any()  # the CC steps discharge


def test_ndax_reads_with_sign_from_step_type():
    pytest.importorskip("fastnda")
    df, meta = cyclerkit.read(shared_file("real_exports", "neware", "test.ndax"))
    assert meta.format == "neware_ndax" and len(df) == 1464
    assert df["voltage_volt"].between(1.0, 5.0).all()
    st = df["step_type"].astype(str)
    dis = st.str.contains("DChg", case=False)
    chg = st.str.contains("Chg", case=False) & ~dis
    assert (df.loc[dis, "current_ampere"] <= 0).all() and (df.loc[chg, "current_ampere"] >= 0).all()
    assert meta.start_time_utc.year == 2024


def test_res_reads_through_mdbtools():
    pytest.importorskip("galvani")
    if shutil.which("mdb-export") is None:
        pytest.skip("mdbtools not installed")
    df, meta = cyclerkit.read(shared_file("real_exports", "arbin", "arbin_example.res"))
    assert meta.format == "arbin_res" and len(df) == 2150
    assert df["test_time_second"].iloc[0] == pytest.approx(0.0726, abs=1e-4)
    assert df["voltage_volt"].iloc[0] == pytest.approx(3.8591957, abs=1e-6)
    assert meta.start_time_utc.isoformat().startswith("2023-07-24")


def test_missing_library_message(monkeypatch, tmp_path):
    import builtins
    real_import = builtins.__import__

    def fake(name, *a, **k):
        if name == "fastnda":
            raise ImportError("no fastnda")
        return real_import(name, *a, **k)
    monkeypatch.setattr(builtins, "__import__", fake)
    p = tmp_path / "x.ndax"
    import zipfile
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("data.ndc", b"\0" * 10)
    with pytest.raises(cyclerkit.CyclerkitError, match="cyclerkit\\[binary\\]"):
        cyclerkit.read(p)
