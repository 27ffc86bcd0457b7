"""The sweep report: its answers on hand-built tables, against brute force on a real sweep, its
provenance (the command reproduces the sweep), the legibility of its figures where matplotlib
draws their text, and the page in a real headless Chromium (summary first, nothing overlaps, no
network, every figure with alt text and its data)."""

import base64
import csv
import html
import io
import json
import math
import os
import re
import shlex
import shutil
import time
import xml.etree.ElementTree as ET
from datetime import datetime
from itertools import combinations
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import meshshade.reports.sweep_figures as sweep_figures
from figure_text import capture_figures, chromium_path, display_scales, headless_chromium, text_problems
from meshshade.errors import InputError
from meshshade.reports.sweep_figures import accuracy_vs_time, mode_styles
from meshshade.reports.sweep_report import write_report
from meshshade.reports.sweep_summary import (Point, cheapest_below_flip, cheapest_to_reach, coincident_groups,
                                             fit_slopes, mean_psnr, mode_sentences, pareto_front,
                                             ranking_disagreements)
from meshshade.studies.sweeps import SweepSpec, hemisphere_lights, read_results, sweep
from meshshade.studies.sweeps.provenance import SWEEP_INFO_NAME, command_of, invocation
from meshshade_cli.main import main

# a hand-built results table: (mode, facets, surface PSNR dB, standalone ms, surface FLIP)
TABLE = [Point("flat", 16, 22.7, 2.0, 0.30), Point("flat", 64, 34.6, 4.0, 0.12), Point("flat", 256, 46.7, 20.0, 0.04),
         Point("gouraud", 16, 31.4, 2.5, 0.20), Point("gouraud", 32, 40.8, 3.0, 0.06),
         Point("gouraud", 64, 50.4, 5.0, 0.03),
         Point("phong", 16, 36.6, 3.5, 0.10), Point("phong", 32, 47.0, 4.5, 0.045), Point("phong", 64, 58.0, 7.0, 0.01),
         Point("slerp", 32, 47.0, 9.0, 0.045)]


def test_pareto_front_on_a_hand_built_table():
    front = pareto_front(TABLE)
    # by time: flat16 (2.0, 22.7) -> gouraud16 (2.5, 31.4) -> gouraud32 (3.0, 40.8) -> phong32 (4.5, 47.0)
    # -> gouraud64 (5.0, 50.4) -> phong64 (7.0, 58.0); phong16 (3.5, 36.6) and flat64 (4.0) are beaten
    assert [(p.mode, p.facets) for p in front] == [("flat", 16), ("gouraud", 16), ("gouraud", 32),
                                                   ("phong", 32), ("gouraud", 64), ("phong", 64)]


def test_cheapest_to_reach_on_a_hand_built_table():
    ans = cheapest_to_reach(TABLE, 40.0)
    assert (ans["best"].mode, ans["best"].facets, ans["best"].ms) == ("gouraud", 32, 3.0)
    assert ans["per_mode"]["phong"].facets == 32 and ans["per_mode"]["flat"].facets == 256
    ans = cheapest_to_reach(TABLE, 55.0)
    assert (ans["best"].mode, ans["best"].facets) == ("phong", 64)
    assert ans["per_mode"]["gouraud"] is None and ans["per_mode"]["slerp"] is None
    assert cheapest_to_reach(TABLE, 99.0)["best"] is None        # nothing is interpolated


def test_cheapest_below_a_flip_target_on_a_hand_built_table():
    # FLIP is an error: lower is better. At most 0.05: gouraud 64 (5.0 ms, 0.03), phong 32 (4.5 ms, 0.045),
    # slerp 32 (9.0 ms), flat 256 (20 ms); gouraud 32 (0.06) misses it
    ans = cheapest_below_flip(TABLE, 0.05)
    assert (ans["best"].mode, ans["best"].facets) == ("phong", 32)
    assert ans["per_mode"]["gouraud"].facets == 64 and ans["per_mode"]["flat"].facets == 256
    assert cheapest_below_flip(TABLE, 0.001)["best"] is None
    assert cheapest_below_flip([Point("flat", 4, 20.0, 1.0)], 0.5)["best"] is None     # no FLIP, no answer


def test_fit_slopes_recovers_a_known_order():
    facets = [8, 16, 32, 64]
    fit = fit_slopes(facets, [10 + 12.04 * k for k in range(4)])
    assert fit["db_per_doubling"] == pytest.approx(12.04) and fit["order"] == pytest.approx(2.0, abs=1e-3)
    assert fit["range"] == [8, 64]


def test_fit_slopes_per_triangle_count():
    # a surface's triangle count grows like h^-2: error ~ h^2 on a mesh whose triangle count
    # doubles per level is h shrinking by sqrt 2 per level, so 2 * 20 log10(sqrt 2) dB per doubling
    tris = 1000 * 2.0 ** np.arange(5)
    h = tris ** -0.5
    psnr = -20 * np.log10(3.0 * h**2)
    fit = fit_slopes(tris, psnr, dimension=2)
    assert fit["db_per_doubling"] == pytest.approx(40 * math.log10(math.sqrt(2)))
    assert fit["order"] == pytest.approx(2.0)


def test_mean_psnr_averages_in_mse():
    # 20 dB and 40 dB: MSE 0.01 and 0.0001, mean 0.00505 -> 22.97 dB (not 30 dB)
    assert mean_psnr([20.0, 40.0]) == pytest.approx(-10 * math.log10(0.00505))
    assert mean_psnr([math.inf, math.inf]) == math.inf and math.isnan(mean_psnr([None]))


def test_coincident_groups_chain_pairs_within_the_tolerance():
    series = {"phong": {4: 20.0, 8: 30.0, 16: 40.0}, "slerp": {4: 20.2, 8: 30.1, 16: 40.0},
              "spherical": {4: 20.4, 8: 30.0, 16: 40.1},        # 0.2 from slerp, 0.4 from phong at 4
              "gouraud": {4: 19.0, 8: 30.0, 16: 40.0},          # 1 dB off at 4 only
              "exact-a": {4: math.inf}, "exact-b": {4: math.inf}}
    groups = dict(coincident_groups(series, 0.3))
    assert set(groups) == {("phong", "slerp", "spherical"), ("exact-a", "exact-b")}
    assert groups["phong", "slerp", "spherical"] == pytest.approx(0.4)       # the largest gap in the chain
    assert groups["exact-a", "exact-b"] == 0.0
    assert coincident_groups(series, 0.1) == [(("exact-a", "exact-b"), 0.0)]


def _cell(psnr, flip, ms=1.0):
    return {"psnr_surface": psnr, "flip_surface": flip, "standalone_ms": ms}


def test_ranking_disagreements_on_a_hand_built_table():
    agg = {("flat", 4): _cell(20.0, 0.20), ("gouraud", 4): _cell(21.0, 0.25),     # PSNR: gouraud; FLIP: flat
           ("flat", 8): _cell(25.0, 0.10), ("gouraud", 8): _cell(27.0, 0.08),     # both: gouraud
           ("flat", 16): _cell(30.0, 0.050), ("gouraud", 16): _cell(30.05, 0.060)}  # PSNR tie: not a disagreement
    found = ranking_disagreements(agg, ["flat", "gouraud"])
    assert [(d["facets"], d["psnr_better"], d["flip_better"]) for d in found] == [(4, "gouraud", "flat")]
    assert found[0]["psnr"] == {"flat": 20.0, "gouraud": 21.0} and found[0]["flip"]["gouraud"] == 0.25
    assert ranking_disagreements({k: _cell(v["psnr_surface"], math.nan) for k, v in agg.items()},
                                 ["flat", "gouraud"]) == []                  # no FLIP, nothing to compare


def test_mode_sentences_say_where_each_mode_stands():
    agg = {("flat", 8): _cell(20.0, 0.3, 1.0), ("flat", 16): _cell(26.0, 0.2, 1.2),
           ("phong", 8): _cell(30.0, 0.1, 2.0), ("phong", 16): _cell(42.0, 0.05, 2.4),
           ("slerp", 8): _cell(30.1, 0.1, 4.0), ("slerp", 16): _cell(42.04, 0.05, 4.8)}
    fits = {"flat": fit_slopes([8, 16], [20.0, 26.0]), "phong": fit_slopes([8, 16], [30.0, 42.0]),
            "slerp": fit_slopes([8, 16], [30.1, 42.04])}
    s = mode_sentences(agg, ["flat", "phong", "slerp"], fits, {"flat": 1, "phong": 2, "slerp": 2}, [25.0, 40.0])
    assert list(s) == ["flat", "phong", "slerp"] and all(s[m].startswith(f"{m}: ") for m in s)
    assert "order 1.00 in h (theory 1)" in s["flat"] and "order 1.99 in h (theory 2)" in s["phong"]
    # slerp is the best at 16 facets, phong within 0.1 dB of it: level, and on one curve
    assert "42.0 dB at 16 facets, the best" in s["slerp"] and "level with slerp" in s["phong"]
    assert "same curve as slerp" in s["phong"] and "same curve as phong" in s["slerp"]
    assert "3rd of 3 (16.0 dB below slerp)" in s["flat"]
    # time: flat is the fastest; slerp costs twice phong's, four times flat's at equal counts
    assert "the fastest frame" in s["flat"] and "4.0x the fastest mode's time" in s["slerp"]
    # 25 dB: flat at 16 (1.2 ms); 40 dB: phong at 16 (2.4 ms), slerp 16 (4.8 ms, 2.00x)
    assert "the cheapest way to 25 dB" in s["flat"] and "the cheapest way to 40 dB" in s["phong"]
    assert "40 dB at 16 facets, 4.8 ms (2.00x the cheapest)" in s["slerp"]
    # the front: flat 8, flat 16, phong 8, phong 16, and slerp 16 (the most accurate, if by 0.04 dB)
    assert "Pareto-optimal at 8, 16 facets" in s["flat"] and "Pareto-optimal at 8, 16 facets" in s["phong"]
    assert "Pareto-optimal at 16 facets" in s["slerp"]
    flat_only = {k: v for k, v in agg.items() if k[0] != "flat" or k[1] == 16}
    flat_only["flat", 16] = _cell(26.0, 0.2, 3.0)                    # beaten by phong 8 (2.0 ms, 30 dB)
    assert "never Pareto-optimal" in mode_sentences(flat_only, ["flat", "phong", "slerp"], fits, {}, [])["flat"]


def test_a_much_slower_mode_is_put_beyond_a_compressed_time_axis(tmp_path):
    styles = mode_styles(["flat", "phong", "gouraud", "spherical"])
    pts = [Point(m, f, 10.0 + f + k, ms * (1 + f / 64)) for k, (m, ms) in enumerate(
        [("flat", 1.0), ("phong", 1.5), ("gouraud", 1.2), ("spherical", 40.0)]) for f in (4, 16, 64)]
    chart = accuracy_vs_time(pts, list(styles), styles, "facets", tmp_path, "split")
    usual = max(p.ms for p in pts if p.mode != "spherical")
    assert chart.notes["slow"] == ["spherical"] and usual < chart.notes["split"] < 40.0
    # without it, one plain log axis
    chart = accuracy_vs_time([p for p in pts if p.mode != "spherical"], ["flat", "phong", "gouraud"], styles,
                             "facets", tmp_path, "plain")
    assert chart.notes["split"] is None and chart.notes["slow"] == []


# ---------------------------------------------------------------- a real sweep and its report

MODES = ("flat", "gouraud", "gouraud-signed", "phong", "phong-unnormalized", "slerp", "spherical")
TARGETS = (20.0, 30.0)


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    """A sweep of two (size, normals) combinations, two lights and FLIP (a sweep's default), its
    report, and every figure the report saved (captured as matplotlib drew it)."""
    out = tmp_path_factory.mktemp("sweep")
    spec = SweepSpec(shape="sphere", facets=(4, 8, 16), modes=MODES, normals=("analytic", "angle"),
                     sizes=((64, 48),), lights=hemisphere_lights(2), repeats=1)
    began = time.time()
    sweep(spec, out, jobs=1, progress=False)
    ended = time.time()
    with pytest.MonkeyPatch.context() as mp:
        figures = capture_figures(mp, sweep_figures)
        write_report(out, targets=TARGETS, workers=1)         # captured in this process
    return {"out": out, "figures": {f.name: f for f in figures}, "began": began, "ended": ended, "spec": spec}


def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _num(text):
    return math.nan if text == "" else float(text)


def _combos(rows):
    return sorted({((r.width, r.height), r.normals) for r in rows})


def _suffix(combo):
    (w, h), normals = combo
    return f"_{w}x{h}_{normals}"


def _brute(rows, combo):
    """(mode, facets) -> (surface PSNR: the PSNR of the mean MSE over lights, median standalone ms,
    mean surface FLIP), computed here from the stored rows."""
    out = {}
    for r in rows:
        if ((r.width, r.height), r.normals) != combo:
            continue
        out.setdefault((r.mode, r.facets), []).append(r)
    agg = {}
    for key, rs in out.items():
        mse = np.mean([10 ** (-r.psnr_surface / 10) for r in rs])
        agg[key] = (-10 * math.log10(mse), float(np.median([r.standalone_ms for r in rs])),
                    float(np.mean([r.flip_surface for r in rs])))
    return agg


def test_report_is_self_contained_and_every_image_decodes(report_dir):
    from PIL import Image

    out = report_dir["out"]
    page = (out / "report.html").read_text()
    srcs = re.findall(r'src="([^"]+)"', page)
    assert len(srcs) >= 3
    for src in srcs:
        assert src.startswith("data:image/png;base64,"), src[:40]
        img = Image.open(io.BytesIO(base64.b64decode(src.split(",", 1)[1])))
        img.verify()
        assert img.format == "PNG"
    assert not re.search(r'(?:src|href)="(?:https?:)?//', page)       # nothing fetched from a network
    for svg in (out / "figures").glob("*.svg"):
        assert ET.parse(svg).getroot().tag.endswith("svg")
    pngs = sorted(p.stem for p in (out / "figures").glob("*.png"))
    assert pngs == sorted(p.stem for p in (out / "figures").glob("*.svg"))
    assert "cheapest measured way to reach" in page and "Pareto" in page


def test_every_figure_has_alt_text_and_its_data_as_csv(report_dir):
    out = report_dir["out"]
    page = (out / "report.html").read_text()
    imgs = re.findall(r"<img [^>]*>", page)
    assert len(imgs) == len(report_dir["figures"])
    for tag in imgs:
        alt = re.search(r'alt="([^"]*)"', tag).group(1)
        name = re.search(r'data-name="([^"]+)"', tag).group(1)
        assert len(alt.split()) >= 2, tag[:80]
        rows = _csv(out / "figures" / f"{name}.csv")
        assert rows and all(len(r) >= 3 for r in rows), name


def test_every_size_and_normals_combination_is_plotted(report_dir):
    out = report_dir["out"]
    rows = read_results(out / "results.sqlite")
    combos = _combos(rows)
    assert len(combos) == 2
    for combo in combos:
        have = {(r.mode, r.facets) for r in rows if ((r.width, r.height), r.normals) == combo}
        for fig in ("error_vs_facets", "accuracy_vs_time"):
            data = _csv(out / "figures" / f"{fig}{_suffix(combo)}.csv")
            assert {(r["mode"], int(r["facets"])) for r in data} == have, (fig, combo)


def test_figure_data_against_the_stored_rows(report_dir):
    out = report_dir["out"]
    rows = read_results(out / "results.sqlite")
    for combo in _combos(rows):
        brute = _brute(rows, combo)
        for r in _csv(out / "figures" / f"error_vs_facets{_suffix(combo)}.csv"):
            psnr, _, flip = brute[r["mode"], int(r["facets"])]
            assert _num(r["psnr_surface_db"]) == pytest.approx(psnr, rel=1e-12)
            assert _num(r["flip_surface"]) == pytest.approx(flip, rel=1e-12)
            assert int(r["lights"]) == 2
        # the Pareto flags, against dominance checked pair by pair
        pts = [(r["mode"], int(r["facets"]), float(r["standalone_ms"]), float(r["psnr_surface_db"]),
                int(r["pareto_front"])) for r in _csv(out / "figures" / f"accuracy_vs_time{_suffix(combo)}.csv")]
        for m, f, ms, db, flag in pts:
            beaten = any((ms2 <= ms and db2 >= db) and (ms2 < ms or db2 > db) for m2, f2, ms2, db2, _ in pts
                         if (m2, f2) != (m, f))
            assert flag == (not beaten), (m, f)


def _section(page, i):
    start = page.index(f"<section id='combo-{i}'>")
    return page[start:page.index("</section>", start)]


def test_summary_answers_match_brute_force(report_dir):
    out = report_dir["out"]
    page = (out / "report.html").read_text()
    summary = page[page.index("<section id='summary'>"):page.index("</section>")]
    rows = read_results(out / "results.sqlite")
    table_rows = re.findall(r"<tr><th>([^<]+)</th>(.*?)</tr>", summary)
    by_target = {head: re.findall(r"<td>(.*?)</td>", body) for head, body in table_rows}
    for k, combo in enumerate(_combos(rows)):
        brute = _brute(rows, combo)
        for t in TARGETS:
            ok = [(ms, f, m) for (m, f), (db, ms, _) in brute.items() if db >= t]
            cell = by_target[f"{t:g} dB"][k]
            if ok:
                _, f, m = min(ok)
                assert cell.startswith(f"<b>{m}</b> at {f} facets"), (t, combo, cell)
            else:
                assert cell == "not reached"
        ok = [(ms, f, m) for (m, f), (_, ms, flip) in brute.items() if flip <= 0.05]
        cell = by_target["FLIP &le; 0.05"][k]
        assert cell.startswith(f"<b>{min(ok)[2]}</b> at {min(ok)[1]} facets") if ok else cell == "not reached"
    # one sentence per mode, on the first combination
    stand = summary[summary.index("Where each mode stands"):]
    assert [re.match(r"([\w-]+):", s).group(1) for s in re.findall(r"<li>(.*?)</li>", stand)] == list(MODES)


def test_captions_say_which_curves_coincide(report_dir):
    out = report_dir["out"]
    page = (out / "report.html").read_text()
    rows = read_results(out / "results.sqlite")
    for i, combo in enumerate(_combos(rows)):
        data = _csv(out / "figures" / f"error_vs_facets{_suffix(combo)}.csv")
        curve = {m: {int(r["facets"]): _num(r["psnr_surface_db"]) for r in data if r["mode"] == m} for m in MODES}
        pairs = [(a, b) for a, b in combinations(MODES, 2)
                 if all(abs(curve[a][f] - curve[b][f]) < 0.3 for f in curve[a])]
        # Duff: phong-unnormalized is the signed Gouraud's N.L over |N|, clipped the same way: one curve
        assert ("gouraud-signed", "phong-unnormalized") in pairs
        section = _section(page, i)
        caption = section[section.index(f'data-name="error_vs_facets{_suffix(combo)}"'):]
        caption = caption[caption.index("<figcaption>"):caption.index("</figcaption>")]
        said = caption[caption.index("in surface PSNR"):].split("<b>")[0]
        for a, b in pairs:
            assert a in said and b in said, (a, b, said)
        named = set(re.findall(r"[\w-]+", said)) & set(MODES)
        assert named == {m for p in pairs for m in p}


def test_flip_and_psnr_disagreements_are_tabled(report_dir):
    out = report_dir["out"]
    page = (out / "report.html").read_text()
    rows = read_results(out / "results.sqlite")
    for i, combo in enumerate(_combos(rows)):
        brute = _brute(rows, combo)
        expected = set()
        for (a, f), (pa, _, fa) in brute.items():
            for (b, f2), (pb, _, fb) in brute.items():
                if f2 == f and pa - pb > 0.1 and fa - fb > 1e-3:        # PSNR prefers a, FLIP prefers b
                    expected.add((f, a, b))
        block = _section(page, i)
        block = block[block.index("Where FLIP and PSNR disagree"):block.index("Error by region")]
        found = {(int(f), a, b) for f, a, b in re.findall(r"<tr><td>(\d+)</td><td>([\w-]+) over ([\w-]+)</td>", block)}
        assert found <= expected and len(found) == min(len(expected), 30)       # the table shows 30 at most
        if not expected:
            assert "rank every pair of modes the same way" in block


def test_figure_text_never_overlaps_and_is_at_least_9_pt(report_dir):
    for name, cap in report_dir["figures"].items():
        assert len(cap.boxes) > 10, name
        assert text_problems(cap.boxes, cap.fig.dpi, 1.0, min_px=0) == [], name


def test_facet_axes_are_ticked_with_plain_counts_and_modes_drawn_apart(report_dir):
    figs = report_dir["figures"]
    for name in (n for n in figs if n.startswith("error_vs_facets")):
        fig = figs[name].fig
        titles = [ax.get_title() for ax in fig.axes]
        assert "surface mask FLIP" in titles                             # FLIP beside the PSNR
        for ax in fig.axes:
            fmt = ax.xaxis.get_major_formatter()
            locs = ax.xaxis.get_majorticklocs()
            assert [fmt(v) for v in locs] == [str(int(v)) for v in locs] and set(locs) <= {4, 8, 16}
            lines = [ln for ln in ax.get_lines() if ln.get_label() in MODES]
            assert [ln.get_label() for ln in lines] == list(MODES)
            assert len({ln.get_marker() for ln in lines}) == len(lines)
            sizes = [ln.get_markersize() for ln in lines]
            assert all(a > b for a, b in zip(sizes, sizes[1:]))           # each drawn over leaves the last seen
            assert ax.get_legend() is None
        # the legend is outside every axes' data area
        renderer = fig.canvas.get_renderer()
        assert fig.legends
        for leg in fig.legends:
            box = leg.get_window_extent(renderer)
            assert not any(box.overlaps(ax.get_window_extent(renderer)) for ax in fig.axes)


def test_contact_sheet_has_one_reference_and_a_colour_bar_per_level(report_dir):
    out = report_dir["out"]
    fig = report_dir["figures"]["contact_sheet"].fig
    refs = []
    for f in sorted((out / "contact").glob("*.npz")):
        with np.load(f) as z:
            refs.append(z["reference"])
    same = all(np.array_equal(r, refs[0]) for r in refs[1:])
    titled = [ax for ax in fig.axes if ax.get_title().startswith("reference")]
    assert len(titled) == (1 if same else len(refs))
    images = [im for ax in fig.axes for im in ax.get_images()]
    errors = [im for im in images if im.get_cmap().name.startswith("inferno")]
    assert len(errors) == len(refs) * len(MODES)
    bars = [im.colorbar for im in errors if im.colorbar is not None]
    assert len(bars) == len(refs)
    assert all(any(im.norm is bar.mappable.norm for bar in bars) for im in errors)


def test_sweep_records_its_command_date_duration_and_machine(report_dir):
    out = report_dir["out"]
    info = json.loads((out / SWEEP_INFO_NAME).read_text())
    run = info["runs"][-1]
    started = datetime.fromisoformat(run["started"])
    assert started.utcoffset().total_seconds() == 0
    assert report_dir["began"] - 1 <= started.timestamp() <= report_dir["ended"]
    assert 0 < run["duration_s"] <= report_dir["ended"] - report_dir["began"] + 1
    assert run["from"] == "library" and run["exact"] and run["jobs_run"] == run["jobs_total"] == 12
    cpu = [ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
           if ln.startswith("model name")] if Path("/proc/cpuinfo").exists() else []
    if cpu:
        assert run["machine"]["cpu"] == cpu[0]
    assert run["machine"]["cores"] == os.cpu_count() and run["machine"]["libraries"]["numpy"] == np.__version__
    page = (out / "report.html").read_text()
    summary = page[page.index("<section id='summary'>"):page.index("</section>")]
    assert html.escape(run["command"]) in summary and started.strftime("%Y-%m-%d %H:%M UTC") in summary
    assert html.escape(run["machine"]["cpu"]) in summary and f"{run['machine']['cores']} cores" in summary


def test_the_recorded_command_reproduces_the_sweep(tmp_path):
    out = tmp_path / "o d"                      # a space: the command is shell-quoted
    spec = SweepSpec(shape="sphere", facets=4, modes=("flat",), sizes=((24, 16), 20),
                     lights=((0.3, 1, 2), (-1, 0.2, 0.7)), params={"radius": 1.5}, repeats=1, scores=("psnr", "ssim"))
    sweep(spec, out, jobs=1, progress=False)
    command = json.loads((out / SWEEP_INFO_NAME).read_text())["runs"][0]["command"]
    argv = shlex.split(command)
    assert argv[:3] == ["meshshade", "sweep", "sphere"] and argv[argv.index("--out") + 1] == str(out)
    assert "--no-flip" in argv
    # the same jobs: run into the sweep's directory, it resumes and runs none (another job would be refused)
    r = CliRunner().invoke(main, argv[1:])
    assert r.exit_code == 0, r.output
    runs = json.loads((out / SWEEP_INFO_NAME).read_text())["runs"]
    assert [(x["jobs_run"], x["jobs_total"]) for x in runs] == [(4, 4), (0, 4)]


def test_command_of_names_what_no_flag_gives():
    spec = SweepSpec(shape="sphere", facets=4, modes=("flat",), sizes=16, repeats=1, samples_per_pixel=2)
    command, exact, note = command_of(spec, "out/x")
    assert not exact and "2 samples per pixel" in note and command.startswith("meshshade sweep sphere --facets 4")
    command, exact, _ = command_of(SweepSpec(shape="sphere", facets=4, modes=("flat",), scores=("psnr", "ssim")),
                                   "o", jobs=1)
    assert exact and "--no-flip" in shlex.split(command) and shlex.split(command)[-4:] == ["--jobs", "1", "--out", "o"]
    _, exact, note = command_of(SweepSpec(shape="sphere", facets=4, modes=("flat",), scores=("psnr",)), "o")
    assert not exact and "psnr" in note


def test_invocation_is_the_command_line_of_meshshade_sweep_only():
    assert invocation(["/usr/bin/meshshade", "sweep", "sphere", "--out", "a b"]) == \
        "meshshade sweep sphere --out 'a b'"
    assert invocation(["/x/meshshade/__main__.py", "sweep", "cube"]) == "meshshade sweep cube"
    assert invocation(["/usr/bin/meshshade", "render", "sphere"]) is None
    assert invocation(["/usr/bin/pytest", "sweep"]) is None


@pytest.fixture(scope="module")
def small_dir(tmp_path_factory):
    """A sweep of one combination without FLIP."""
    out = tmp_path_factory.mktemp("small")
    spec = SweepSpec(shape="cylinder", facets=(6, 8), modes=("flat", "phong"), sizes=((24, 16),), repeats=1,
                     scores=("psnr", "ssim"))
    sweep(spec, out, jobs=1, progress=False)
    return out


def test_a_report_without_sweep_info_says_it_was_not_recorded(small_dir, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(small_dir, out)
    (out / SWEEP_INFO_NAME).unlink()
    page = write_report(out).read_text()
    assert "no readable sweep_info.json" in page


def test_figures_drawn_on_processes_are_the_ones_drawn_here(report_dir, tmp_path):
    """The same page and the same PNGs (in the page and in figures/) with the figures drawn on two
    spawned processes as in this one (SVGs carry random ids, so they are not compared)."""
    pages = {}
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        shutil.copytree(report_dir["out"], out)
        shutil.rmtree(out / "figures")
        pages[workers] = write_report(out, targets=TARGETS, workers=workers).read_text()
    assert pages[1] == pages[2]
    pngs = sorted(p.name for p in (tmp_path / "w1" / "figures").glob("*.png"))
    assert len(pngs) >= 7 and pngs == sorted(p.name for p in (tmp_path / "w2" / "figures").glob("*.png"))
    for name in pngs:
        assert (tmp_path / "w1" / "figures" / name).read_bytes() == (tmp_path / "w2" / "figures" / name).read_bytes()
        csv_name = name.replace(".png", ".csv")
        if (tmp_path / "w1" / "figures" / csv_name).exists():
            assert (tmp_path / "w1" / "figures" / csv_name).read_text() == \
                (tmp_path / "w2" / "figures" / csv_name).read_text()


@pytest.mark.parametrize("workers", [0, -1, 1.5, True, "2"])
def test_a_bad_workers_count_is_refused_naming_it(small_dir, workers):
    with pytest.raises(InputError, match="workers"):
        write_report(small_dir, workers=workers)


def test_a_sweep_without_flip_says_so(small_dir):
    with pytest.MonkeyPatch.context() as mp:
        figures = capture_figures(mp, sweep_figures)
        page = write_report(small_dir, workers=1).read_text()
    assert "FLIP &le; 0.05: FLIP not computed in this sweep." in page
    section = _section(page, 0)
    assert section.count("FLIP not computed in this sweep") == 2          # the chart's caption, the disagreements
    assert not any("FLIP" in ax.get_title() for f in figures for ax in f.fig.axes)
    assert re.search(r"30 dB: (flat|phong) at (6|8) facets", page)


# ---------------------------------------------------------------- the page in a real browser

needs_chromium = pytest.mark.skipif(chromium_path() is None and os.environ.get("CI") != "true",
                                    reason="Debian chromium and chromium-driver are not installed (.ci/run installs "
                                           "them)")

#: the elements that must not overlap one another
_BLOCKS_JS = """
const els = Array.from(document.querySelectorAll('h1,h2,h3,table,figure'));
const rects = els.map(e => e.getBoundingClientRect());
const name = e => e.tagName + ':' + (e.textContent || '').trim().slice(0, 40);
const bad = [];
for (let i = 0; i < els.length; i++) for (let j = i + 1; j < els.length; j++) {
  if (els[i].contains(els[j]) || els[j].contains(els[i])) continue;
  const a = rects[i], b = rects[j];
  const w = Math.min(a.right, b.right) - Math.max(a.left, b.left);
  const h = Math.min(a.bottom, b.bottom) - Math.max(a.top, b.top);
  if (w > 0.5 && h > 0.5) bad.push([name(els[i]), name(els[j])]);
}
return {bad: bad, n: els.length, summary: document.getElementById('summary').getBoundingClientRect().bottom,
        scrollWidth: document.documentElement.scrollWidth,
        images: Array.from(document.images).map(i => [i.alt, i.complete && i.naturalWidth > 0])};
"""


@pytest.fixture(scope="module")
def in_chromium(report_dir):
    """The report opened at 1400 px: its layout, display scales and the requests it made."""
    with headless_chromium(1400, 900) as driver:
        driver.get((report_dir["out"] / "report.html").as_uri())
        layout = driver.execute_script(_BLOCKS_JS)
        scales = display_scales(driver)
        urls = []
        for entry in driver.get_log("performance"):
            msg = json.loads(entry["message"])["message"]
            if msg["method"] == "Network.requestWillBeSent":
                urls.append(msg["params"]["request"]["url"])
        png = driver.get_screenshot_as_png()
    return {"layout": layout, "scales": scales, "urls": urls, "png": png}


@needs_chromium
def test_the_summary_is_within_the_first_900_px_at_1400_px(in_chromium):
    assert in_chromium["layout"]["summary"] <= 900


@needs_chromium
def test_headings_tables_and_figures_do_not_overlap(in_chromium):
    layout = in_chromium["layout"]
    assert layout["n"] > 20 and layout["bad"] == []
    assert layout["scrollWidth"] <= 1400                 # nothing wider than the window (wide tables scroll)


@needs_chromium
def test_the_page_makes_no_network_request(in_chromium):
    images = in_chromium["layout"]["images"]
    assert len(images) >= 3 and all(ok and alt for alt, ok in images)
    urls = in_chromium["urls"]
    assert urls and all(u.startswith(("file://", "data:")) for u in urls), urls


@needs_chromium
def test_figure_text_is_at_least_12_px_as_the_page_shows_it(report_dir, in_chromium):
    scales = in_chromium["scales"]
    assert set(scales) == set(report_dir["figures"])
    for name, cap in report_dir["figures"].items():
        assert text_problems(cap.boxes, cap.fig.dpi, scales[name]) == [], name


@needs_chromium
def test_contact_thumbnails_are_at_least_200_px_on_the_page(report_dir, in_chromium):
    fig = report_dir["figures"]["contact_sheet"].fig
    scale = in_chromium["scales"]["contact_sheet"]
    renderer = fig.canvas.get_renderer()
    thumbs = [ax for ax in fig.axes if ax.get_images()]
    assert len(thumbs) >= 2 * len(MODES)
    assert min(ax.get_window_extent(renderer).width * scale for ax in thumbs) >= 199.5


def test_timings_from_two_hosts_are_shown_apart_and_failures_listed(tmp_path):
    """A store whose jobs were timed on two hosts: the report gives each host's medians, computed
    here from the rows, and says the hosts are not comparable; a stored failure is listed."""
    import sqlite3

    from meshshade.studies.sweeps.store import DB_NAME, Failure, record_failure

    out = tmp_path / "sw"
    sweep(SweepSpec(shape="sphere", facets=(4, 8, 16, 32), modes=("flat", "phong"), sizes=((32, 32),), repeats=1,
                    scores=("psnr",)), out, jobs=1, progress=False)
    con = sqlite3.connect(out / DB_NAME)
    keys = [k for (k,) in con.execute("SELECT key FROM jobs ORDER BY facets")]
    with con:
        con.execute("UPDATE jobs SET host = 'far-away', cpu = 'Other CPU' WHERE key IN (?, ?)", keys[:2])
    record_failure(con, Failure(key="deadbeef", task="job", job="sphere 64 facets", message="InputError: too big",
                                engine="dask", worker="tcp://10.0.0.9:1234", at=time.time()))
    con.close()
    page = write_report(out).read_text()
    hosts = page[page.index("<section id='hosts'>"):]
    hosts = hosts[:hosts.index("</section>")]
    assert "from 2 hosts" in hosts
    rows = read_results(out / DB_NAME)
    far = [r for r in rows if r.host == "far-away"]
    assert {r.key for r in far} == set(keys[:2])
    med = float(np.median([r.standalone_ms for r in far if r.mode == "phong"]))
    row = hosts[hosts.index("<td>far-away</td>"):]
    row = row[:row.index("</tr>")]
    cells = re.findall(r"<td>([^<]*)</td>", row)
    assert cells[1] == "Other CPU" and cells[2] == "2"
    assert float(cells[-1].split()[0]) == pytest.approx(med, rel=0.01)
    failed = page[page.index("<section id='failures'>"):]
    assert "Failed tasks (1)" in failed and "InputError: too big" in failed and "tcp://10.0.0.9:1234" in failed
