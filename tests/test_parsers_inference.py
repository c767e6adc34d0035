"""Property tests of the two inferences a reader makes from content alone.

1. Header-less files: random layouts of *real* columns (the ORNL Nissan
   Leaf Bitrode export and a TRI Maccor export: random subsets, random order,
   random windows of rows, the header dropped, the current's sign randomly
   flipped).  Whatever the reader does, a wrong column or a wrong sign is
   never made silently: either the roles are right, or the inference says it
   is uncertain, or the file is refused with a clean error.
2. The current sign from the voltage response: random pulse / rest trains of
   a cell with known R0 and OCV slope, signed either way, with random noise;
   the inferred sign is right, or reported as uncertain.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import shared_file
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import cyclerkit
from cyclerkit.errors import CyclerkitError
from cyclerkit.parsers import read
from cyclerkit.parsers._sign import voltage_response

QUICK = settings(max_examples=25, deadline=None, derandomize=True,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
SLOW = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                        HealthCheck.function_scoped_fixture])

SOURCES = {
    "bitrode": (("real_pulse_data", "nissan_leaf_ornl_hppc", "NissanLeaf-cell-Low-Current-HPPC-25C-2.csv"),
                {"time": "Time(s)", "voltage": "Voltage(V)", "current": "Current(A)"},
                ["StepTime(s)", "Power(W)", "Capacity(Ah)", "Energy(Wh)", "Step", "Cycle", "Mode"]),
    "maccor": (("real_exports", "maccor", "PreDiag_000229_000229_truncated.034"),
               {"time": "Test (Sec)", "voltage": "Volts", "current": "Amps"},
               ["Step (Sec)", "Amp-hr", "Watt-hr", "Step", "Cyc#", "Rec#", "State", "ES"]),
}


def _table(name: str) -> dict[str, list[str]]:
    parts, _, _ = SOURCES[name]
    text = shared_file(*parts).read_text(encoding="latin-1")
    lines = [ln.rstrip("\r") for ln in text.split("\n") if ln.strip()]
    k = 0 if name == "bitrode" else 1
    sep = "," if name == "bitrode" else "\t"
    header = [h.strip() for h in lines[k].split(sep)]
    rows = [ln.split(sep) for ln in lines[k + 1:]]
    rows = [r for r in rows if len(r) >= len(header) - 1]
    return {h: [r[j].strip() for r in rows] for j, h in enumerate(header) if h and h not in ("Loop", "Data")}


TABLES: dict[str, dict[str, list[str]]] = {}


def table(name: str) -> dict[str, list[str]]:
    if name not in TABLES:
        TABLES[name] = _table(name)
    return TABLES[name]


def check_headerless(tmp: Path, name: str, extra: list[str], order_seed: int, start: int, length: int,
                     flip: bool) -> None:
    cols = table(name)
    roles = SOURCES[name][1]
    chosen = [roles["time"], roles["voltage"], roles["current"]] + extra
    order = np.random.default_rng(order_seed).permutation(len(chosen))
    chosen = [chosen[k] for k in order]
    n = len(cols[roles["time"]])
    start = min(start, n - length)
    window = slice(start, start + length)
    data = {c: list(cols[c][window]) for c in chosen}
    if flip:
        data[roles["current"]] = [f"{-float(x):.10g}" for x in data[roles["current"]]]
    path = tmp / f"{name}_headerless.csv"
    path.write_text("\n".join(",".join(data[c][k] for c in chosen) for k in range(length)) + "\n")
    try:
        df, meta = read(path)
    except CyclerkitError as exc:
        assert path.name in str(exc)
        return
    truth_t = np.array(cols[roles["time"]][window], dtype=float)
    truth_v = np.array(cols[roles["voltage"]][window], dtype=float)
    truth_i = np.array(cols[roles["current"]][window], dtype=float)
    if name == "maccor":  # Maccor's own sign: State decides; the exported Amps here are signed like it
        pass
    uncertain_roles = bool(meta.extra.get("inference_uncertain"))
    sign = meta.extra.get("current_sign", {})
    uncertain_sign = bool(sign.get("uncertain"))
    assert any("columns inferred from content" in w for w in meta.warnings)
    if uncertain_roles:
        assert any("UNCERTAIN" in w for w in meta.warnings)
        return
    np.testing.assert_array_equal(df["test_time_second"].to_numpy(), truth_t)
    np.testing.assert_allclose(df["voltage_volt"].to_numpy(), truth_v, rtol=0, atol=0)
    if uncertain_sign:
        assert any("could not be inferred" in w for w in meta.warnings)
        np.testing.assert_allclose(np.abs(df["current_ampere"]), np.abs(truth_i))
        return
    np.testing.assert_allclose(df["current_ampere"].to_numpy(), truth_i, atol=1e-12)


@st.composite
def layouts(draw):
    name = draw(st.sampled_from(sorted(SOURCES)))
    extra = draw(st.lists(st.sampled_from(SOURCES[name][2]), unique=True, max_size=len(SOURCES[name][2])))
    return (name, extra, draw(st.integers(0, 10_000)), draw(st.integers(0, 3500)), draw(st.integers(40, 1500)),
            draw(st.booleans()))


@QUICK
@given(case=layouts())
@example(case=("bitrode", ["Power(W)"], 0, 569, 701, False))  # a constant current is not a clock
# a rest read as 0.01 A (no exact zero) beside a power column rounded to 0.0 W: uncertain, not wrong
@example(case=("bitrode", ["StepTime(s)", "Power(W)"], 0, 436, 41, False))
def test_headerless_real_columns_right_or_uncertain(tmp_path, case):
    check_headerless(tmp_path, *case)


@pytest.mark.slow
@SLOW
@given(case=layouts())
def test_headerless_real_columns_right_or_uncertain_slow(tmp_path, case):
    check_headerless(tmp_path, *case)


def test_headerless_nissan_columns_in_order_is_inferred_certainly(tmp_path):
    """The plain three-column case is not uncertain: time, voltage, current."""
    check_headerless(tmp_path, "bitrode", [], 0, 0, 1500, False)
    df, meta = read(tmp_path / "bitrode_headerless.csv")
    assert meta.format == "headerless_csv"
    assert not meta.extra.get("inference_uncertain")
    assert meta.extra["current_sign"]["uncertain"] is False


# ------------------------------------------------------------------ sign from the voltage response
@st.composite
def pulse_trains(draw):
    """A rest / pulse / rest train: ``(t, I with + = charge, V, flip)``."""
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 31)))
    r0 = draw(st.floats(0.0, 0.08))
    slope = draw(st.floats(0.0, 0.6))  # V per unit SOC
    cap_As = draw(st.floats(500.0, 20_000.0))
    noise = draw(st.floats(0.0, 3e-3))
    n_pulses = draw(st.integers(1, 8))
    t, i = [], []
    now = 0.0
    for _ in range(n_pulses):
        for level, dur in ((0.0, draw(st.integers(5, 60))),
                           (draw(st.sampled_from([-1, 1])) * draw(st.floats(0.2, 10.0)), draw(st.integers(3, 60)))):
            for _ in range(dur):
                t.append(now)
                i.append(level)
                now += 1.0
    t, i = np.array(t), np.array(i)
    soc = 0.5 + np.cumsum(i) / cap_As
    v = 3.6 + slope * soc + r0 * i + rng.normal(0, noise, len(t)) if noise else 3.6 + slope * soc + r0 * i
    return t, i, np.round(v, 5), draw(st.booleans())


def check_sign(tmp: Path, case) -> None:
    t, i, v, flip = case
    src = -i if flip else i
    path = tmp / "plain.csv"
    path.write_text("Time,Current,Voltage\n" + "".join(f"{t[k]},{src[k]:.6f},{v[k]:.5f}\n" for k in range(len(t))))
    df, meta = cyclerkit.read(path)
    entry = meta.extra["current_sign"]
    if entry["uncertain"]:
        assert any("could not be inferred" in w and "ASSUMED" in w for w in meta.warnings)
        np.testing.assert_allclose(df["current_ampere"], np.round(src, 6))
    else:
        np.testing.assert_allclose(df["current_ampere"], np.round(i, 6), atol=1e-12)
        assert any("inferred from the voltage response" in w for w in meta.warnings)


@QUICK
@given(case=pulse_trains())
def test_sign_inference_right_or_uncertain(tmp_path, case):
    check_sign(tmp_path, case)


@pytest.mark.slow
@SLOW
@given(case=pulse_trains())
def test_sign_inference_right_or_uncertain_slow(tmp_path, case):
    check_sign(tmp_path, case)


def test_sign_inference_without_any_voltage_signal_is_uncertain():
    i = np.repeat([0.0, 2.0, 0.0, -2.0] * 5, 20)
    ev = voltage_response(np.full(len(i), 3.7), i)
    assert ev.decision is None and ev.agree == ev.against == 0
    ev = voltage_response(3.7 + 0.02 * i, i)
    assert ev.decision == "charge" and ev.edges_against == 0
    assert voltage_response(3.7 + 0.02 * i, -i).decision == "discharge"
