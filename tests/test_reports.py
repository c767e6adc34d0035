"""Reports: the saved report data, the figures' rules, the HTML and PDF documents, bad folders.

One characterisation of a synthetic cell with known parameters (two temperatures, file names and
a cell id holding markup) is written and rendered once per module; the tests check the written
files against the result and the known cell."""
from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import matplotlib
import matplotlib.text
import numpy as np
import pandas as pd
import pytest

from cyclerkit.cell import synthetic as syn
from cyclerkit.characterisation import characterise
from cyclerkit.characterisation.report_data import envelope_indices
from cyclerkit.cli import main
from cyclerkit.reports import parse_formats, render_report
from cyclerkit.reports.load import load_results
from cyclerkit.reports.render import build_report
from cyclerkit.schema import RecordMetadata

matplotlib.use("Agg")
EVIL = "<script>alert(1)</script>"
TEMPS = (10.0, 25.0)


@pytest.fixture(scope="module")
def cell():
    return syn.reference_cell("nmc")


@pytest.fixture(scope="module")
def written(tmp_path_factory, cell):
    """(result, results folder with report.html/pdf rendered by render_report)."""
    items = [(syn.hppc_test(cell, T, soc_step=0.2, rest_s=1800.0),
              RecordMetadata(source_path=f"hppc_{T:g}C{EVIL}.csv", format="dataframe", cell_id=EVIL,
                             warnings=["a <b>bold</b> warning"])) for T in TEMPS]
    r = characterise(items, thermal=False)
    out = tmp_path_factory.mktemp("rep") / "cellA"
    r.write(out)
    done = render_report(out, name="cellA")
    assert not done.failed, done.failed
    return r, out


def test_envelope_keeps_extremes_and_bounds_size():
    rng = np.random.default_rng(1)
    x = rng.normal(size=1_000_003)
    x[123_457] = 50.0      # a one-sample spike in a million rows
    x[876_543] = -40.0
    y = np.sin(np.arange(x.size) / 1e4)
    idx = envelope_indices([x, y], n_buckets=500)
    assert idx.size <= 5 * 500 + 2       # per bucket: its first row, min and max of each series
    assert 123_457 in idx and 876_543 in idx and 0 in idx and x.size - 1 in idx
    assert np.all(np.diff(idx) > 0)
    # every bucket's extremes survive: the max of the kept points in each bucket is the bucket max
    size = int(np.ceil(x.size / 500))
    for k in (0, 250, 499):
        sl = slice(k * size, min((k + 1) * size, x.size))
        kept = idx[(idx >= sl.start) & (idx < sl.stop)]
        assert x[kept].max() == x[sl].max() and x[kept].min() == x[sl].min()
    assert np.array_equal(envelope_indices([np.arange(100.0)]), np.arange(100))


def test_report_data_matches_the_result(written):
    r, out = written
    rd = out / "report_data"
    rec = pd.read_parquet(rd / "records.parquet")
    for t in r.tests:
        part = rec[rec["test"] == t.label]
        n_steps = len(t.steps)
        assert 0 < len(part) <= 7 * 1500 + 3 * n_steps + 2
        v, i = t.df["voltage_volt"].to_numpy(float), t.df["current_ampere"].to_numpy(float)
        assert part["voltage_V"].max() == v.max() and part["voltage_V"].min() == v.min()
        assert part["current_A"].max() == i.max() and part["current_A"].min() == i.min()
    rel = pd.read_parquet(rd / "relaxations.parquet")
    t = r.tests[1]
    for step, fit in list(t.rc_fit_objects.items())[:5]:
        d = rel[(rel["test"] == t.label) & (rel["step"] == step)]
        assert 10 <= len(d) <= 125
        res = (d["voltage_V"] - d["model_V"]).to_numpy()
        # each saved residual is one of the fit's own residuals (the fit curve, not a refit)
        assert np.abs(res[:, None] - fit.residuals_V[None, :]).min(axis=1).max() < 1e-12
        assert np.all(np.diff(d["time_s"].to_numpy()) > 0) and d["time_s"].iloc[0] > 0
    sp = pd.read_parquet(rd / "spectra.parquet")
    assert set(sp["test"]) == {t.label for t in r.tests}
    assert sp.groupby(["test", "step"]).size().max() <= 200
    one = sp[sp["test"] == t.label].groupby("step").first()
    meas = t.spectra.set_index("step").loc[one.index]
    assert np.allclose(one["bandwidth_Hz"], meas["bandwidth_Hz"], equal_nan=True)
    val = pd.read_parquet(rd / "validation.parquet")
    full = r.validation_traces[t.label]
    mine = val[val["test"] == t.label]
    assert np.nanmax(np.abs(mine["error_mV"])) == pytest.approx(np.nanmax(np.abs(full["error_mV"])))
    ctx = json.loads((rd / "context.json").read_text())
    assert [x["label"] for x in ctx["tests"]] == [t.label for t in r.tests]
    assert ctx["tests"][0]["sources"][0]["cell_id"] == EVIL
    assert ctx["arrhenius"]["r0"]["ea_J_per_mol"] == pytest.approx(r.arrhenius["r0"].ea_J_per_mol)


def _all_text(fig) -> list[str]:
    return [t.get_text() for t in fig.findobj(matplotlib.text.Text)]


def _legend_markers(fig) -> set:
    out = set()
    for leg in list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend()]:
        for h in leg.legend_handles:
            if hasattr(h, "get_marker"):
                out.add(str(h.get_marker()))
    return out


def test_every_figure_follows_the_rules(written):
    """Axis labels with units (°C, never degC), a legend for every marker used, no line through
    a single point, on every figure of the report."""
    from cyclerkit.reports.style import plt, rc
    _, out = written
    rep, _ = build_report(out)
    keys = [f.key for f in rep.figures()]
    assert {"ocv", "r0", "rc", "arrhenius", "spectra", "bandwidth"} <= set(keys)
    assert any(k.startswith("record_") for k in keys) and any(k.startswith("pulses_") for k in keys)
    assert any(k.startswith("validation_") for k in keys)
    for f in rep.figures():
        with matplotlib.rc_context(rc()):
            fig = plt().figure(figsize=f.size_in)
            f.draw(fig)
            texts = _all_text(fig)
            assert not any("degC" in s for s in texts), f.key
            markers = _legend_markers(fig)
            for ax in fig.axes:
                if not ax.axison or not ax.lines:
                    continue
                assert ax.get_ylabel() or f.key.startswith(("pulses_", "arrhenius", "spectra")), (f.key, ax)
                for ln in ax.lines:
                    x, y = (np.asarray(a, float) for a in ln.get_data())
                    ok = np.isfinite(x) & np.isfinite(y)
                    if ln.get_linestyle() not in ("None", "", " ") and ok.any():
                        assert ok.sum() >= 2, (f.key, ln.get_label())
                    mk = str(ln.get_marker())
                    # "_" / "|": the caps of error bars (standard errors, said in the legend and caption)
                    if mk not in ("None", "", " ", "none", "_", "|") and ok.any() and not f.key.startswith("pulses_"):
                        assert mk in markers, (f.key, mk, markers)
            labelled = [ax for ax in fig.axes if ax.axison and ax.get_xlabel()]
            assert labelled, f.key
            plt().close(fig)


def test_rc_error_bars_are_the_standard_errors(written):
    from matplotlib.collections import LineCollection

    from cyclerkit.reports import char_figures as cf
    from cyclerkit.reports.style import plt, rc
    _, out = written
    res = load_results(out)
    with matplotlib.rc_context(rc()):
        fig = plt().figure(figsize=(7, 7))
        cf.draw_r0(fig, res)
        ax = fig.axes[0]
        segs = [s for c in ax.collections if isinstance(c, LineCollection) for s in c.get_segments()]
        half = sorted(round(float(abs(s[1, 1] - s[0, 1]) / 2), 9) for s in segs)
        plt().close(fig)
    se = np.concatenate([pd.to_numeric(df["r0_stderr_ohm"], errors="coerce").to_numpy() * 1e3
                         for _, _, df in cf.tables(res)])
    r0 = np.concatenate([pd.to_numeric(df["r0_ohm"], errors="coerce").to_numpy() for _, _, df in cf.tables(res)])
    want = sorted(round(float(x), 9) for x, y in zip(se, r0) if np.isfinite(x) and x > 0 and np.isfinite(y))
    assert half == pytest.approx(want)


def test_arrhenius_figure_recovers_the_cells_activation_energy(written, cell):
    from cyclerkit.reports.fit_figures import arrhenius_points
    _, out = written
    pts, ea, se, t_ref = arrhenius_points(load_results(out), "r0")
    assert abs(ea - cell.ea_J_per_mol["r0"]) < 3 * se + 0.05 * cell.ea_J_per_mol["r0"]
    # the plotted points scatter about the line drawn: slope of the per-temperature means = Ea / R
    m = pts.groupby("temperature_C")[["x", "y"]].mean()
    slope = np.polyfit(m["x"], m["y"], 1)[0] * 8.314462618
    assert slope == pytest.approx(ea, rel=0.1)


def test_html_is_self_contained_escaped_and_holds_the_key_figures(written):
    r, out = written
    html = (out / "report.html").read_text()
    params = json.loads((out / "parameters.json").read_text())
    assert "<script" not in html.lower()
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert "a &lt;b&gt;bold&lt;/b&gt; warning" in html
    for attr in re.findall(r'(?:src|href)="([^"]*)"', html):
        assert attr.startswith(("data:image/png;base64,", "#")), attr
    assert not re.search(r"url\(|@import|https?://", html.split("<body>")[0])
    assert f"{params['capacity_Ah']:.4g} Ah" in html
    ea = params["arrhenius"]["elements"]["r0"]
    assert f"{ea['ea_J_per_mol'] / 1e3:.1f} ± {ea['ea_stderr_J_per_mol'] / 1e3:.1f} kJ/mol" in html
    for v in params["validation"]:
        assert f"{v['rmse_mV']:.2f} mV" in html
    n_fig = len(build_report(out)[0].figures())
    assert html.count('<img src="data:image/png;base64,') == n_fig
    for sec in ("sources", "records", "ocv", "r0", "rc", "pulses", "arrhenius", "spectra", "validation",
                "flags", "tables"):
        assert f'id="{sec}"' in html
    assert 'class="missing"' not in html     # nothing missing in a fresh folder


def test_pdf_has_pages_and_the_key_figures(written):
    pypdf = pytest.importorskip("pypdf", reason="pypdf (test extra) checks the PDF text")
    r, out = written
    params = json.loads((out / "parameters.json").read_text())
    reader = pypdf.PdfReader(str(out / "report.pdf"))
    assert len(reader.pages) >= 6
    text = "\n".join(p.extract_text() for p in reader.pages)
    assert f"{params['capacity_Ah']:.4g} Ah" in text
    ea = params["arrhenius"]["elements"]["r0"]
    assert f"{ea['ea_J_per_mol'] / 1e3:.1f} ± {ea['ea_stderr_J_per_mol'] / 1e3:.1f} kJ/mol" in text
    assert f"{params['validation'][0]['rmse_mV']:.2f}" in text
    assert "Parameter tables" in text and EVIL in text.replace("\n", "")
    # a table row reads as one line, its cells in order (the PDF draws a row as runs of text)
    lines = [ln.split() for ln in text.splitlines()]
    assert ["capacity", f"{params['capacity_Ah']:.4g}", "Ah"] in lines
    tab = pd.read_csv(sorted(out.glob("table_*.csv"))[-1])
    assert any(ln[:3] == [f"{tab['soc'].iloc[1]:.3g}", f"{tab['ocv_V'].iloc[1]:.4f}",
                          f"{tab['ocv_charge_V'].iloc[1]:.4f}"] for ln in lines)


def test_figures_drawn_by_a_helper_give_the_same_documents(written, tmp_path):
    _, out = written
    for workers in (1, 2):
        done = render_report(out, tmp_path / str(workers), name="cellA", workers=workers, plots=workers == 1)
        assert not done.failed
    for name in ("report.html", "report.pdf"):
        assert (tmp_path / "1" / name).read_bytes() == (tmp_path / "2" / name).read_bytes(), name
    # the PDF's images are the figures' pixels (it embeds the PNGs' compressed data as they are)
    pypdf = pytest.importorskip("pypdf")
    from PIL import Image
    embedded: dict[str, np.ndarray] = {}     # the pages share their image objects
    for page in pypdf.PdfReader(str(tmp_path / "1" / "report.pdf")).pages:
        for name in page.images.keys():
            if name not in embedded:
                embedded[name] = np.asarray(page.images[name].image.convert("RGB"))
    embedded = list(embedded.values())
    pngs = sorted((tmp_path / "1").glob("*.png"))
    assert len(embedded) == len(pngs) >= 8
    for png in pngs:
        px = np.asarray(Image.open(png).convert("RGB"))
        assert any(e.shape == px.shape and np.array_equal(e, px) for e in embedded), png.name


def _square_unless_helper(parent: int):
    import os

    def draw(x):
        if os.getpid() != parent:
            os._exit(3)         # the helper dies on the first item it takes
        return x * x
    return draw


def test_pool_draws_every_item_once_even_when_its_helper_dies():
    import os

    from cyclerkit.reports.pool import draw_all
    got: list[tuple[int, int]] = []
    draw_all(list(range(9)), lambda x: x * x, lambda i, r: got.append((i, r)), workers=2,
             cost=lambda x: x, pack=lambda r: -r)
    # each once; the costly first; the helper's results went through pack
    assert sorted(i for i, _ in got) == list(range(9)) and all(abs(r) == i * i for i, r in got)
    got.clear()
    draw_all(list(range(6)), _square_unless_helper(os.getpid()), lambda i, r: got.append((i, r)), workers=2)
    assert sorted(got) == [(i, i * i) for i in range(6)]


def test_report_command_makes_the_same_document(written, tmp_path, capsys):
    _, out = written
    copy = tmp_path / "cellA"
    shutil.copytree(out, copy)
    (copy / "report.html").unlink()
    assert main(["report", str(copy), "--format", "html", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["files_written"] == ["report.html"] and summary["missing"] == []
    assert (copy / "report.html").read_bytes() == (out / "report.html").read_bytes()
    manifest = json.loads((copy / "manifest.json").read_text())
    assert [f["path"] for f in manifest["runs"]["report"]["files"]] == ["report.html"]


def test_missing_and_corrupt_files_give_a_report_of_what_is_there(written, tmp_path, capsys):
    _, out = written
    d = tmp_path / "damaged"
    shutil.copytree(out, d)
    lab = json.loads((d / "report_data" / "context.json").read_text())["tests"][0]["label"]
    (d / f"table_{lab}.csv").unlink()
    (d / "report_data" / "records.parquet").unlink()
    (d / "report_data" / "relaxations.parquet").unlink()
    (d / "report_data" / "spectra.parquet").write_bytes(b"not parquet at all")
    (d / "validation.csv").write_text("file,temperature_C\n")             # no rmse column
    (d / "report_data" / "context.json").write_text("{broken json")
    assert main(["report", str(d), "--format", "html"]) == 0
    err = capsys.readouterr().err
    assert "spectra.parquet" in err and "Traceback" not in err
    html = (d / "report.html").read_text()
    block = html.split('class="missing"')[1].split("</section>")[0]
    for name in (f"table_{lab}.csv", "spectra.parquet", "validation.csv", "context.json"):
        assert name in block, name
    assert "not valid JSON" in block and "lacks the column(s) rmse_mV" in block
    assert 'id="fig-ocv"' in html and 'id="fig-arrhenius"' in html   # the rest is drawn
    # a folder with nothing to report is a data error, not a traceback
    (tmp_path / "empty").mkdir()
    assert main(["report", str(tmp_path / "empty")]) == 1
    assert "no cyclerkit results" in capsys.readouterr().err
    (d / "parameters.json").write_text("[1, 2]")
    for f in d.glob("table_*.csv"):
        f.unlink()
    assert main(["report", str(d), "--format", "html"]) == 1


def test_format_options_are_checked():
    assert parse_formats("pdf, html") == ("html", "pdf")
    with pytest.raises(Exception, match="not a report format"):
        parse_formats("docx")
    with pytest.raises(SystemExit) as e:
        main(["report", ".", "--format", "xml"])
    assert e.value.code == 2


def test_vehicle_report_from_simulate_and_procedure(tmp_path):
    from cyclerkit.commands.procedure import procedure_to_dir
    from cyclerkit.commands.simulate import simulate_to_dir
    sim = tmp_path / "sim"
    assert main(["simulate", "--cycle", "udds", "-o", str(sim), "--no-plots", "--report", "html"]) == 0
    html = (sim / "report.html").read_text()
    assert "No procedure.json" in html and "Phase statistics" in html
    stats = json.loads((sim / "stats.json").read_text())
    assert f"{stats['rms_current_A']:.2f} A" in html
    proc = procedure_to_dir(profile=sim / "profile.parquet", out_dir=sim, plots=False)
    done = render_report(sim, formats=["html"])
    assert not done.failed and not done.missing
    html = (sim / "report.html").read_text()
    assert 'id="fig-procedure"' in html and 'id="fig-histogram"' in html
    assert f"{proc.matching['profile']['rms_current_A']:.4g}" in html
    assert html.count("<tr") > len(proc.steps)
    del simulate_to_dir


def test_schedule_report_lists_the_exported_files(tmp_path):
    from importlib import resources
    cell = resources.files("cyclerkit").joinpath("data", "cells", "paper_lfp_50ah.json")
    out = tmp_path / "sched"
    assert main(["schedule", "--cell", str(cell), "--cycle", "udds", "--to", "maccor,csv", "--max-current-A", "150",
                 "--report", "html", "-o", str(out), "-q"]) == 0
    html = (out / "report.html").read_text()
    export = json.loads(next(out.glob("*_export.json")).read_text())
    assert 'id="schedules"' in html and 'id="procedure"' in html
    for files in export["files"].values():
        for f in files:
            assert Path(f).name in html
    assert "voltage min / V" in html


@pytest.mark.slow
def test_characterise_report_equals_a_later_report(sample_data, tmp_path):
    """The bundled Nissan run: `characterise --report` and a later `cyclerkit report DIR` give the
    same HTML, and the PDF holds the key figures of parameters.json."""
    pypdf = pytest.importorskip("pypdf")
    files = sorted(str(p) for p in (sample_data / "nissan_leaf").glob("*.csv"))
    out = tmp_path / "nissan"
    assert main(["characterise", *files, "--temperature", "25", "40", "-o", str(out), "-q", "--report"]) == 0
    assert {"report.html", "report.pdf", "ocv.png", "resistance.png", "spectra.png"} <= {p.name for p in out.iterdir()}
    later = tmp_path / "later" / "nissan"
    assert main(["report", str(out), "-o", str(later), "-q"]) == 0
    assert (later / "report.html").read_bytes() == (out / "report.html").read_bytes()
    params = json.loads((out / "parameters.json").read_text())
    text = "\n".join(p.extract_text() for p in pypdf.PdfReader(str(out / "report.pdf")).pages)
    assert f"{params['capacity_Ah']:.4g} Ah" in text
    assert f"{params['validation'][0]['rmse_mV']:.2f}" in text


def test_png_stream_for_the_pdf_is_the_rgb_image_data_only():
    import io
    import zlib

    from PIL import Image

    from cyclerkit.reports.pdf import _png_rgb_stream
    px = np.random.default_rng(0).integers(0, 256, size=(7, 5, 3), dtype=np.uint8)
    buf = io.BytesIO()
    Image.fromarray(px).save(buf, format="png", compress_level=2)
    rows = zlib.decompress(_png_rgb_stream(buf.getvalue()))
    assert len(rows) == 7 * (1 + 5 * 3)                  # a filter byte and the RGB bytes per row
    for mode, kw in (("RGBA", {}), ("L", {}), ("P", {})):
        buf = io.BytesIO()
        Image.fromarray(px).convert(mode).save(buf, format="png", **kw)
        assert _png_rgb_stream(buf.getvalue()) is None, (mode, kw)
    assert _png_rgb_stream(b"not a png") is None
