"""The profile-file formatter: shortest fixed-point text, rows cut from one
formatting equal to rows formatted on their own."""
from __future__ import annotations

from decimal import Decimal

import numpy as np
import pytest

from cyclerkit.schedules._text import join_columns, row_texts, rows_bytes
from cyclerkit.schedules.maccor_waveform import mwf_rows, mwf_text, quantise, split_rows
from cyclerkit.schedules.model import Profile


def _shortest(x: float) -> str:
    """The exact decimal of Python's shortest repr, fixed-point, no trailing zeros."""
    s = format(Decimal(repr(x)), "f")
    s = s.rstrip("0").rstrip(".") if "." in s else s
    return "0" if s in ("", "-0") else s


def test_join_columns_writes_shortest_fixed_point_and_labels():
    rng = np.random.default_rng(3)
    v = np.concatenate([rng.normal(0, 20, 500), [0.0, -0.0, 1e-6, -2.5e-5, 0.1, 100.0, 123456.5]])
    codes = rng.integers(0, 3, v.size)
    labels = ["C\tI", "D\tI", "D\tP"]
    text = join_columns([(codes, labels), v, "x"], [None, 6, None], sep=",", line_end="\r\n")
    lines = text.split("\r\n")
    assert lines[-1] == "" and len(lines) == v.size + 1
    for k, line in enumerate(lines[:-1]):
        head, num, tail = line.split(",")
        assert head == labels[codes[k]] and tail == "x"
        assert num == _shortest(float(np.round(v[k], 6) + 0.0)), k


@pytest.mark.parametrize("cut", [0, 1, 250, 999, 1000])
def test_rows_bytes_slices_join_to_the_whole_text(cut):
    t = np.cumsum(np.full(1000, 0.1))
    rows = row_texts([t, -t], [4, 6], sep="\t", line_end="\n")
    whole = join_columns([t, -t], [4, 6], sep="\t", line_end="\n").encode()
    assert rows_bytes(rows, 0, cut) + rows_bytes(rows, cut) == whole
    assert rows_bytes(rows.slice(cut), 0, 3) == rows_bytes(rows, cut, cut + 3)


def test_mwf_pieces_cut_from_one_formatting_equal_pieces_formatted_alone():
    rng = np.random.default_rng(5)
    n = 2000
    vals = np.round(rng.normal(-2, 5, n), 4)
    vals[rng.random(n) < 0.2] = 0.0
    q = quantise(Profile(0.1 * np.arange(n), np.full(n, 0.1), vals))
    rows = mwf_rows(q, voltage_min_V=2.5, voltage_max_V=4.2, report_s=1.0)
    first = 0
    for piece in split_rows(q, 333):
        alone = mwf_text(piece, voltage_min_V=2.5, voltage_max_V=4.2, report_s=1.0).encode("ascii")
        assert rows_bytes(rows, first, first + piece.values.size) == alone
        first += piece.values.size
    assert first == q.values.size
