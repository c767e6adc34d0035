"""Plots and HTML/PDF reports (matplotlib, non-interactive backend; Jinja2 for the HTML).

:func:`render_report` makes ``report.html`` and ``report.pdf`` from a results folder: what
``characterise``, ``simulate``, ``procedure`` (and ``schedule``) saved there, never recomputing,
so a report made later from the folder is the one the command made.  A missing or corrupt file
is listed in the report; only a folder holding no result at all is an error.
"""
from __future__ import annotations

from .render import FORMATS, Rendered, build_report, parse_formats, render_report

__all__ = ["FORMATS", "Rendered", "build_report", "parse_formats", "render_report"]
