"""BaSyTec Battery Test System result files (converted ``.txt`` export).

Layout ``basytec_txt``: ``~``-prefixed preamble lines (``~Resultfile from
Basytec Battery Test System``, ``~Name of Test``, ``~Battery``,
``~Testplan``, ``~Testchannel``, ``~Start of Test: 19.06.2023 17:56:53``,
day first), then a header line that itself starts with ``~``
(``~Time[s]``), tab-separated, units in square brackets (``U[V]``,
``I[A]``, ``Ah[Ah]``, ``T1[°C]``, the degree sign often mangled to U+FFFD)
and several columns without a unit (``Ah-Step``, ``R-DC``: the BaSyTec
units Ah / ohm are assumed and said so in the metadata).

``Line`` is the test-plan line -> ``step_id``; ``Cyc-Count`` ->
``cycle_count``; ``Command`` (``Pause``, ``Charge``, ``Discharge``, ...)
decides the current sign where it disagrees with the exported one (BaSyTec
signs current positive on charge); ``Ah[Ah]`` is the signed charge balance
since the start -> ``net_capacity_ah``, ``Ah-Step`` the signed balance of
the step -> ``step_net_capacity_ah``.  The file has no timestamp column:
``unix_time_second`` is the preamble start time plus the test time, in the
time zone the caller gives.

References
----------
BaSyTec "BaSyTec Battery Test System" user manual, data export; cycler_formats.md
§8 "Basytec"; PyProBE ``basytec`` reader.
"""
from __future__ import annotations

from ._layout import Column, Layout, StateSign, with_unit
from .biologic import ISO_FORMAT, start_time_origin

BASYTEC_STATES = StateSign(charge=(r"Charge", r"Charge[ _-]?CC(?:CV)?", r"CC[ _-]?Charge", r"CCCV[ _-]?Charge"),
                           discharge=(r"Discharge", r"Discharge[ _-]?CC(?:CV)?", r"CC[ _-]?Discharge"),
                           rest=(r"Pause", r"Rest", r"Wait"))

_META = {
    "start_time": (r"^~\s*Start of Test:[ \t]*(?P<v>\d[^\n]*?)\s*$",),
    "cell_id": (r"^~\s*Battery:[ \t]*(?P<v>\S[^\n]*?)\s*$",),
    "channel": (r"^~\s*Testchannel:[ \t]*(?P<v>\S[^\n]*?)\s*$",),
    "procedure": (r"^~\s*Testplan:[ \t]*(?P<v>\S[^\n]*?)\s*$",),
    "test_name": (r"^~\s*Name of Test:[ \t]*(?P<v>\S[^\n]*?)\s*$",),
    "end_time": (r"^~\s*End of Test:[ \t]*(?P<v>\d[^\n]*?)\s*$",),
}

BASYTEC_TXT = Layout(
    name="basytec_txt", vendor="BaSyTec",
    description="BaSyTec Battery Test System result file (~ preamble, ~Time[s] header, tab-separated)",
    columns=(
        Column("test_time_second", (with_unit("Time", unit_required=True),), "time", required=True),
        Column("voltage_volt", (with_unit("U", unit_required=True),), "voltage", required=True),
        Column("current_ampere", (with_unit("I", unit_required=True),), "current", required=True),
        Column("_state", (r"Command",), kind="str"),
        Column("step_id", (r"Line",), kind="int"),
        Column("cycle_count", (r"Cyc-Count",), kind="int"),
        Column("record_index", (r"DataSet",), kind="int"),
        Column("step_time_second", (with_unit("t-Step", unit_required=True),), "time"),
        Column("net_capacity_ah", (with_unit("Ah", unit_required=True),), "capacity"),
        Column("step_net_capacity_ah", (with_unit("Ah-Step"),), "capacity", unit="Ah"),
        Column("power_watt", (with_unit("P", unit_required=True),), "power"),
        Column("temperature_t1_celsius", (with_unit("T1"),), "temperature"),
        Column("temperature_t2_celsius", (with_unit("T2"),), "temperature"),
        Column("ac_internal_resistance_ohm", (with_unit("R-AC"),), "resistance", unit="ohm"),
        Column("dc_internal_resistance_ohm", (with_unit("R-DC"),), "resistance", unit="ohm"),
    ),
    magic=(r"^~\s*Resultfile from Basytec", r"^~\s*Time\[\w+\]\t"),
    delimiters=("\t",), sign=BASYTEC_STATES, header_prefix="~", legacy_encoding="cp1252",
    datetime_formats=("%d.%m.%Y %H:%M:%S", ISO_FORMAT), meta=_META, min_score=0.3, priority=2,
    fixup=lambda cols, meta: start_time_origin(cols, meta, "~Start of Test"),
)

LAYOUTS = (BASYTEC_TXT,)


def read_basytec_txt(path, *, tz: str = "UTC", sign: str | None = None):
    """Read a BaSyTec result file.

    Parameters
    ----------
    path
        File to read.
    tz
        IANA zone of the naive ``~Start of Test`` wall clock.

    Returns
    -------
    (pandas.DataFrame, RecordMetadata)
    """
    from ._detect import read_layouts
    return read_layouts(path, (BASYTEC_TXT,), tz=tz, sign=sign)
