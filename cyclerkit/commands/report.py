"""``cyclerkit report DIR``: report.html and report.pdf from a results folder, without recomputing.

Also the ``--report html,pdf`` option of ``characterise`` and ``simulate``
(:func:`add_report_option`, :func:`write_report`): the same renderer, run on the command's
output folder once its files are written, so a report made later by ``cyclerkit report`` is
the same document.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ._common import add_output_options, emit

HELP = "write report.html and report.pdf from the results in a folder (characterise, simulate, procedure)"
DESCRIPTION = (
    "Render a report from what 'cyclerkit characterise', 'simulate' and 'procedure' saved in DIR "
    "(parameters.json, tables, report_data/, stats.json, profile.parquet, procedure.json): one "
    "self-contained HTML file (no script, no network) and an A4 PDF with the same content. Nothing is "
    "recomputed. Missing or unreadable files are listed in the report; the rest is shown.")

FORMAT_NAMES = ("html", "pdf")


def formats(text: str) -> tuple[str, ...]:
    """argparse type of ``--report`` / ``--format``: ``html``, ``pdf`` or ``html,pdf``."""
    parts = [p.strip().lower() for p in text.split(",") if p.strip()]
    bad = [p for p in parts if p not in FORMAT_NAMES]
    if bad or not parts:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a report format: give html, pdf or html,pdf (put --report after the input files)")
    return tuple(f for f in FORMAT_NAMES if f in parts)


formats.__name__ = "report format"


def add_report_option(p: argparse.ArgumentParser) -> None:
    """``--report [html,pdf]`` on a command that writes a results folder."""
    p.add_argument("--report", type=formats, nargs="?", const=FORMAT_NAMES, default=None, metavar="html,pdf",
                   help="also write report.html and/or report.pdf into the output folder (default both); "
                        "'cyclerkit report DIR' makes the same report later")


def write_report(args: argparse.Namespace, folder: Path, name: str, *, plots: bool = False) -> list[Path]:
    """Render the report of *folder* (a command's temporary output folder, shown as *name*) when
    ``--report`` was given; returns the paths written (none without ``--report``)."""
    if not getattr(args, "report", None):
        return []
    from ..reports import render_report
    done = render_report(folder, folder, formats=args.report, name=name, plots=plots)
    _warn(done, name)
    return done.paths


def _warn(done: Any, name: str) -> None:
    import logging
    log = logging.getLogger("cyclerkit")
    for f, what, why in done.missing:
        log.warning(f"warning: report of {name}: {f} {why}; the report shows the rest (without {what})")
    for title, why in done.failed:
        log.warning(f"warning: report of {name}: figure '{title}' not drawn: {why}")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("folder", metavar="DIR", help="results folder (output of characterise, simulate, procedure)")
    add_output_options(p, required=False, help="where to write the report (default: DIR itself)")
    p.add_argument("--format", type=formats, default=FORMAT_NAMES, dest="formats", metavar="html,pdf",
                   help="html, pdf or html,pdf (default both)")


def run(args: argparse.Namespace) -> int:
    from .._io import output_folder
    from .._progress import Progress
    from ..reports import render_report
    folder = Path(args.folder)
    out = Path(args.out) if args.out else folder
    with Progress("report", quiet=args.quiet or args.json, unit="figure") as bar:
        with output_folder(out, no_clobber=args.no_clobber, command="report") as tmp:
            done = render_report(folder, tmp, formats=args.formats, name=folder.resolve().name, progress=bar)
            names = sorted(str(Path(p).relative_to(tmp)) for p in done.paths)
    _warn(done, folder.name)
    summary = {"out": str(out), "files_written": names, "missing": [
        {"file": f, "would_give": w, "why": y} for f, w, y in done.missing],
        "figures_not_drawn": [{"figure": t, "why": y} for t, y in done.failed]}
    emit(args, summary, lambda: f"wrote {', '.join(str(out / n) for n in names)}"
         + (f" ({len(done.missing)} missing or unreadable input file(s) listed in the report)" if done.missing else ""))
    return 0
