"""The sweep report: ``DIR/report.html``, self-contained, plus ``DIR/figures/``.

It opens with the answer, for one shape: the cheapest measured way to each accuracy target,
the Pareto-optimal modes, one sentence per mode on where it stands, and how the sweep was made
(its command, date, duration and machine, from ``DIR/sweep_info.json``). Then, for every
(size, normals) combination, how each mode's error falls as the facet count rises, how fast
(the fitted order), what each level of accuracy costs in milliseconds, where FLIP and PSNR
rank the modes differently, and the error by region; then the contact sheet and every result.

Every image is embedded as a data URI, so the page needs no network. The charts
(``sweep_figures``) are matplotlib's object API, each also saved under ``DIR/figures/`` as PNG,
SVG and CSV (its numbers). The answers are computed in ``sweep_summary``.

It reads only the sweep's store and the files the sweep wrote
(``meshshade.studies.sweeps.store``: the results, the modes' theoretical orders, the
contact sheet's images; ``meshshade.studies.sweeps.provenance``: the runs); it never renders.
"""

from __future__ import annotations

import html
import json
import math
import multiprocessing
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass, replace
from datetime import datetime
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.files import atomic_write
from ..studies.sweeps.columns import report_columns
from ..studies.sweeps.provenance import SWEEP_INFO_NAME, read_sweep_info
from ..studies.sweeps.store import (DB_NAME, load_contact, read_contact, read_failures, read_modes, read_results,
                                    sweep_meta)
from .sweep_figures import (Chart, accuracy_vs_cost_refined, accuracy_vs_time, contact_sheet, error_vs_facets,
                            mode_styles)
from .sweep_summary import (COINCIDE_DB, DB_PER_ORDER, Point, aggregate, cheapest_below_flip, cheapest_to_reach,
                            fit_orders, has_flip, mode_sentences, pareto_front, points_of, ranking_disagreements)

__all__ = ["write_report", "DEFAULT_FLIP_TARGET"]

#: the report's FLIP target: the cheapest combination whose mean surface FLIP is at most this
DEFAULT_FLIP_TARGET = 0.05

CSS = """
body{font-family:"DejaVu Sans",sans-serif;font-size:15px;line-height:1.4;max-width:1320px;margin:0 auto;
padding:10px 20px 40px;color:#222}
h1{font-size:25px;margin:6px 0 8px}
h2{font-size:21px;margin:30px 0 8px;padding-bottom:2px;border-bottom:1px solid #ccd}
h3{font-size:17px;margin:22px 0 6px}
#summary{font-size:14.5px;display:grid;grid-template-columns:minmax(0,3fr) minmax(0,2fr);column-gap:28px;background:#f5f7fa;
border:1px solid #d8dde6;border-radius:6px;padding:2px 18px 8px}
#summary h2{margin:10px 0 6px;border:0}
#summary h3{margin:10px 0 4px;font-size:16px}
#summary ul{margin:4px 0;padding-left:20px}
#summary li{margin:2px 0}
#summary .stand{grid-column:1/-1}
#summary .stand ul{columns:2;column-gap:32px}
#summary .stand li{break-inside:avoid}
#summary p{margin:6px 0}
.then{color:#555}
img{max-width:100%;height:auto;display:block}
figure{margin:6px 0 16px}
figcaption{color:#444;max-width:1150px;margin-top:4px}
p.cap{color:#444;max-width:1150px}
table{border-collapse:collapse;font-size:13px;margin:4px 0}
td,th{border:1px solid #ccc;padding:2px 6px;text-align:right;vertical-align:top}
th{background:#eee}
table.prov{width:100%;table-layout:fixed;font-size:13px}
table.prov th{width:8.5em}
table.prov td,table.prov th{text-align:left}
table.answers{width:100%;font-size:13.5px}
table.answers td,table.answers th{text-align:left}
td.t{text-align:left}
code{font-size:12.5px;overflow-wrap:anywhere}
.wide{overflow-x:auto;max-width:100%}
nav{margin:10px 0 0;font-size:14px}
"""


@dataclass(frozen=True)
class Combination:
    """One (size, normals) combination of the sweep, of the surface the sections show."""

    size: tuple
    normals: str
    rows: list                      # every row of the combination, every surface
    base: list                      # the rows of the surface shown
    agg: dict
    points: list
    front: list
    fits: dict
    suffix: str                     # of its figures' names: "" when the sweep has one combination

    @property
    def label(self) -> str:
        return f"{self.size[0]}&times;{self.size[1]} px, {html.escape(self.normals)} normals"


def _orders(theory: dict) -> dict:
    """mode -> the theoretical order in h, from the theory's dB per doubling (None stays None)."""
    return {m: None if v is None else round(v / DB_PER_ORDER, 6) for m, v in theory.items()}


def _ms(v: float) -> str:
    return f"{v:.3g} ms"


def _img(chart: Chart) -> str:
    f = chart.figure
    return (f'<img alt="{html.escape(chart.alt)}" src="{f.data_uri}" width="{f.width}" height="{f.height}" '
            f'data-name="{f.name}">')


def _figure(chart: Chart, caption: str) -> str:
    return f"<figure>{_img(chart)}<figcaption>{caption}</figcaption></figure>"


def write_report(out_dir, targets=(30.0, 40.0, 50.0), contact_facets=None,
                 flip_target: float = DEFAULT_FLIP_TARGET, workers: int = 1) -> Path:
    """Write ``out_dir/report.html`` and ``out_dir/figures/*`` from ``out_dir/results.sqlite``.

    Parameters
    ----------
    out_dir : a sweep directory.
    targets : surface-PSNR targets (dB) for "the cheapest way to reach a target".
    contact_facets : which of the contact sheet's levels to show (facet counts, or triangle counts
        for a mesh file), among those the sweep wrote (default: all, the lowest, middle and
        highest level the sweep chose).
    flip_target : the surface-FLIP target (at most this mean FLIP), answered when the rows have FLIP.
    workers : processes that draw the figures; 1 (the default) draws them in this process. More
        start that many processes with "spawn", which re-imports the caller's main module (a
        script needs its ``if __name__ == "__main__":`` guard); the ``meshshade`` command passes
        the CPUs it may use. The figures are the same either way.

    The report reads only the store and the files of ``out_dir``; it never renders.

    Returns
    -------
    Path of the page.
    """
    out = Path(out_dir)
    db = out / DB_NAME
    rows = read_results(db, "out_dir")
    if not rows:
        raise InputError(f"out_dir: {db} holds no results yet", "out_dir")
    if not (isinstance(flip_target, (int, float)) and 0 < flip_target <= 1):
        raise InputError(f"flip_target must be a mean FLIP in (0, 1], got {flip_target!r}", "flip_target")
    if not (isinstance(workers, int) and not isinstance(workers, bool) and workers >= 1):
        raise InputError(f"workers must be a whole number >= 1, got {workers!r}", "workers")
    targets = tuple(float(t) for t in targets)
    figdir = out / "figures"
    figdir.mkdir(exist_ok=True)
    meta = sweep_meta(db, "out_dir")
    orders = read_modes(db, "out_dir")
    contact = _chosen_contact(read_contact(db, "out_dir"), contact_facets)
    info = read_sweep_info(out)
    decimation = rows[0].decimate is not None
    if decimation:
        # a level-of-detail sweep: its x-axis is the triangle count, not the facet count
        rows = [replace(r, facets=r.triangles) for r in rows]
    axis = "triangles" if decimation else "facets"
    shape = rows[0].shape if not decimation else f"mesh {Path(meta.get('mesh') or '').name}"
    modes = list(dict.fromkeys(r.mode for r in rows))
    surfaces = list(dict.fromkeys(r.surface for r in rows))
    # the sections show one surface (the triangles as given when the sweep has them); the chart
    # of error against cost including the refinement shows every surface
    surface0 = "mesh" if "mesh" in surfaces else surfaces[0]
    flip = has_flip(rows)
    styles = mode_styles(modes)
    theory = {m: DB_PER_ORDER * orders[m] if orders.get(m) is not None and not decimation else None for m in modes}
    keys = sorted({((r.width, r.height), r.normals) for r in rows})
    combos = []
    for size, normals in keys:
        crows = [r for r in rows if (r.width, r.height) == size and r.normals == normals]
        base = [r for r in crows if r.surface == surface0]
        agg = aggregate(base)
        # a decimation sweep's full-resolution level is scored against itself (round-off PSNRs of
        # 300 dB and more): it is no level of detail, and would dominate every fit
        reference_level = {r.facets for r in base if decimation and r.decimate == 1.0}
        points = points_of(agg)
        combos.append(Combination(size, normals, crows, base, agg, points, pareto_front(points),
                                  fit_orders(agg, modes, decimation, reference_level),
                                  "" if len(keys) == 1 else f"_{size[0]}x{size[1]}_{normals}"))
    workers = max(r.workers for r in rows)
    warn = ("" if workers == 1 else f" <b>These timings were taken with {workers} workers running at once, which "
            "disturb each other; run the sweep with --jobs 1 for timing-grade figures.</b>")
    n_lights = len({r.light_index for r in rows})
    parts = [f"<h1>meshshade sweep: {html.escape(shape)}</h1>",
             _summary(combos, modes, targets, flip, flip_target, theory, axis, info, workers, n_lights,
                      surface0, surfaces, meta),
             "<nav>Sections: " + " &middot; ".join(
                 f'<a href="#combo-{i}">{c.label}</a>' for i, c in enumerate(combos))
             + ' &middot; <a href="#contact">contact sheet</a> &middot; <a href="#hosts">timings by host</a>'
             + ' &middot; <a href="#all">all results</a></nav>']
    # every figure is submitted before any section is written, so that they are drawn at once
    # on the pool's processes while this one waits for each in turn (most of a report's time is
    # matplotlib's, in Python: threads would share one interpreter)
    loaded = [(e, load_contact(out, e)) for e in contact]
    plans = [_combination_charts(c, modes, styles, flip, axis, figdir, surfaces) for c in combos]
    count = sum(len(p) for p in plans) + bool(loaded)
    with _figure_pool(workers, count) as pool:
        # the contact sheet, one of the longest to draw, first: the pool takes them in order
        sheet = pool.submit(contact_sheet, loaded, _contact_modes(loaded, modes), figdir) if loaded else None
        charts = [{k: pool.submit(fn, *args) for k, (fn, args) in p.items()} for p in plans]
        for i, c in enumerate(combos):
            parts.append(_combination_section(i, c, combos, modes, targets, flip, theory, axis, surfaces, surface0,
                                              n_lights, warn, decimation, charts[i]))
        parts.append('<section id="contact"><h2>Contact sheet</h2>' + _contact_section(loaded, sheet) + "</section>")
    parts.append(_timings_by_host(rows, modes))
    parts.append(_failures(read_failures(db, "out_dir")))
    parts.append(_all_results(rows, meta, info))
    page = ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            f"<meta name='viewport' content='width=device-width'><title>meshshade sweep: {html.escape(shape)}</title>"
            f"<style>{CSS}</style></head><body>\n" + "\n".join(parts) + "\n</body></html>")
    path = out / "report.html"
    with atomic_write(path) as tmp:
        tmp.write_text(page)
    return path


# ---------------------------------------------------------------- the summary


def _answer(ans: dict, axis: str, what: str, runners: int = 1) -> str:
    """One target's line: the cheapest combination, then the next modes' cheapest ways."""
    b = ans["best"]
    if b is None:
        return f"{what}: no measured combination reaches it."
    others = sorted(((m, p) for m, p in ans["per_mode"].items() if m != b.mode and p is not None),
                    key=lambda mp: (mp[1].ms, mp[1].facets))
    missing = [m for m, p in ans["per_mode"].items() if p is None]
    tail = [f"{m} {p.facets} {axis}, {_ms(p.ms)} ({p.ms / b.ms:.2f}x)" if b.ms > 0 else f"{m} {p.facets} {axis}"
            for m, p in others[:runners]]
    if len(others) > runners:
        tail.append(f"{len(others) - runners} more in the table below")
    if missing:
        tail.append((", ".join(missing) if len(missing) <= 3 else f"{len(missing)} modes")
                    + (" does" if len(missing) == 1 else " do") + " not reach it")
    return (f"<b>{what}: {html.escape(b.mode)} at {b.facets} {axis}, {_ms(b.ms)}</b>"
            + (f"<span class='then'>; then {'; '.join(html.escape(t) for t in tail)}</span>" if tail else "") + ".")


def _multi_answer(answers, axis: str, what: str) -> str:
    """One target's row of the answers' table of a sweep of several combinations."""
    cells = [f"<b>{html.escape(a['best'].mode)}</b> at {a['best'].facets} {axis}, {_ms(a['best'].ms)}"
             if a["best"] else "not reached" for a in answers]
    return f"<tr><th>{what}</th>" + "".join(f"<td>{x}</td>" for x in cells) + "</tr>"


def _front_text(front: list[Point], modes, axis: str) -> str:
    by: dict = {}
    for p in front:
        by.setdefault(p.mode, []).append(p.facets)
    return "; ".join(f"{html.escape(m)} at {', '.join(map(str, sorted(by[m])))} {axis}"
                     for m in modes if m in by)


def _duration(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, s = divmod(round(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return (f"{hours} h {minutes} min" if hours else f"{minutes} min {s} s")


def _provenance(info, workers: int) -> str:
    """The table of how the sweep was made, from ``sweep_info.json``."""
    if info is None:
        return ("<table class='prov'><tr><th>recorded</th><td>no: this directory has no readable "
                f"{SWEEP_INFO_NAME}, so the command, date, duration and machine are unknown (the sweep ran "
                "before meshshade recorded them)</td></tr></table>")
    runs = info["runs"]
    last, first = runs[-1], runs[0]
    mach = last.get("machine") or {}
    libs = mach.get("libraries") or {}
    try:
        started = datetime.fromisoformat(first["started"]).strftime("%Y-%m-%d %H:%M UTC")
    except (KeyError, TypeError, ValueError):
        started = "unknown"
    total = sum(float(r.get("duration_s") or 0.0) for r in runs)
    dur = _duration(total) + ("" if len(runs) == 1 else
                              f" over {len(runs)} runs (the last ran {last.get('jobs_run', '?')} of "
                              f"{last.get('jobs_total', '?')} jobs)")
    cmd = html.escape(str(last.get("command", "")))
    how = "as run on the command line" if last.get("from") == "command line" else \
        "a command line equivalent to the library call that ran it"
    if not last.get("exact", True):
        how += f"; not exact: {html.escape(str(last.get('note', '')))}"
    machines = {_json_key(r.get("machine")) for r in runs}
    rows = [("command", f"<code>{cmd}</code><br><span class='then'>{how}</span>"),
            ("started", html.escape(started)), ("duration", html.escape(dur)),
            ("CPU", html.escape(f"{mach.get('cpu', 'unknown')}, {mach.get('cores', '?')} cores")
             + ("" if len(machines) == 1 else " (the last run's; earlier runs ran elsewhere)")),
            ("workers", "1 (timing-grade)" if workers == 1 else f"{workers} at once (timings disturbed)"),
            ("engine", html.escape(str(last.get("engine") or "nothing ran in the last run"))
             + (f"; {last['failed']} tasks failed" if last.get("failed") else "")),
            ("software", html.escape(f"meshshade {mach.get('meshshade', '?')}, Python {mach.get('python', '?')}, "
                                     f"{mach.get('platform', '?')}")),
            ("libraries", html.escape(", ".join(f"{k} {v}" for k, v in libs.items() if v)))]
    return "<table class='prov'>" + "".join(f"<tr><th>{k}</th><td>{v}</td></tr>" for k, v in rows) + "</table>"


def _timings_by_host(rows, modes) -> str:
    """Each host's median standalone time per mode, with where and how it timed: timings taken on
    different hosts, or with other jobs beside them, are not comparable, so they are shown apart."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r.host, r.cpu), []).append(r)
    head = ("<tr><th>host</th><th>CPU</th><th>jobs</th><th>jobs at once</th><th>timed by</th>"
            + "".join(f"<th>{html.escape(m)}</th>" for m in modes) + "</tr>")
    body = []
    for (host, cpu), rs in sorted(groups.items()):
        jobs = len({r.key for r in rs})
        at_once = sorted({r.workers for r in rs})
        how = ", ".join(sorted({r.timing for r in rs}))
        cells = []
        for m in modes:
            ms = [r.standalone_ms for r in rs if r.mode == m]
            cells.append(f"<td>{_ms(float(np.median(ms)))}</td>" if ms else "<td>–</td>")
        body.append(f"<tr><td>{html.escape(host)}</td><td>{html.escape(cpu)}</td><td>{jobs}</td>"
                    f"<td>{', '.join(map(str, at_once))}</td><td>{html.escape(how)}</td>" + "".join(cells) + "</tr>")
    if len(groups) == 1:
        note = ("Every timing was taken on one host, so the times above and in the charts compare with each "
                "other" + (" (taken with other jobs beside them: see the warning above)." if max(
                    r.workers for r in rows) > 1 else "."))
    else:
        note = (f"<b>The timings come from {len(groups)} hosts</b>, which are not comparable with each other: "
                "the charts and the cheapest-way answers mix them. Rerun with --timing-pass to re-time every "
                "configuration on one worker, one job at a time.")
    return ("<section id='hosts'><h2>Timings by host</h2><p>Median standalone time (rasterize + the mode's pass) "
            "over each host's rows, all facet counts together. " + note + "</p><table>" + head + "".join(body)
            + "</table></section>")


def _failures(failures) -> str:
    """The tasks that failed, which a rerun of the sweep retries."""
    if not failures:
        return ""
    items = "".join(f"<tr><td>{html.escape(f.task)}</td><td>{html.escape(f.job)}</td><td>{html.escape(f.message)}"
                    f"</td><td>{html.escape(f.engine)}</td><td>{html.escape(f.worker)}</td></tr>" for f in failures)
    return (f"<section id='failures'><h2>Failed tasks ({len(failures)})</h2><p>These are not in the results; "
            "rerunning the sweep retries exactly these.</p><table><tr><th>task</th><th>job</th><th>why</th>"
            "<th>engine</th><th>worker</th></tr>" + items + "</table></section>")


def _json_key(value) -> str:
    """A hashable text of a JSON value (to tell two recorded machines apart)."""
    return json.dumps(value, sort_keys=True, default=str)


def _summary(combos, modes, targets, flip, flip_target, theory, axis, info, workers, n_lights, surface0,
             surfaces, meta) -> str:
    c0 = combos[0]
    counts = sorted({f for (_, f) in c0.agg})
    lead = (f"{len(modes)} modes, {len(counts)} {axis[:-1]} counts ({counts[0]} to {counts[-1]}), "
            + (f"{c0.label}" if len(combos) == 1 else f"{len(combos)} (size, normals) combinations")
            + (f", {n_lights} lights (averaged in MSE)" if n_lights > 1 else ", one light")
            + (f", surface {html.escape(surface0)} (one of {len(surfaces)})" if len(surfaces) > 1 else "")
            + ". Only measured combinations count; nothing is interpolated.")
    wanted = [(f"{t:g} dB", lambda pts, t=t: cheapest_to_reach(pts, t)) for t in targets]
    if flip:
        wanted.append((f"FLIP &le; {flip_target:g}", lambda pts: cheapest_below_flip(pts, flip_target)))
    no_flip = "" if flip else f"FLIP &le; {flip_target:g}: FLIP not computed in this sweep."
    if len(combos) == 1:
        answers = "<ul>" + "".join(f"<li>{_answer(find(c0.points), axis, what)}</li>" for what, find in wanted) \
            + (f"<li>{no_flip}</li>" if no_flip else "") + "</ul>"
        front = f"<p><b>Pareto-optimal</b> (nothing measured is both faster and at least as accurate): " \
                f"{_front_text(c0.front, modes, axis)}.</p>"
    else:
        answers = ("<table class='answers'><tr><th>target</th>" + "".join(f"<th>{c.label}</th>" for c in combos)
                   + "</tr>" + "".join(_multi_answer([find(c.points) for c in combos], axis, what)
                                       for what, find in wanted)
                   + "<tr><th>Pareto-optimal</th>" + "".join(
                       f"<td>{', '.join(html.escape(m) for m in modes if any(p.mode == m for p in c.front))}</td>"
                       for c in combos) + "</tr></table>" + (f"<p>{no_flip}</p>" if no_flip else ""))
        front = ""
    disagree = ""
    if flip:
        n = [len(ranking_disagreements(c.agg, modes)) for c in combos]
        disagree = (f"<p>FLIP and PSNR rank two modes the other way round {sum(n)} times (pairs of modes at a "
                    "count): see &ldquo;Where FLIP and PSNR disagree&rdquo; below.</p>" if sum(n) else
                    "<p>FLIP and PSNR rank every pair of modes the same way at every count.</p>")
    sentences = mode_sentences(c0.agg, modes, c0.fits, _orders(theory), targets, axis)
    where = "" if len(combos) == 1 else f" ({c0.label}; each section below has its own)"
    return ("<section id='summary'><div class='answer'><h2>Summary</h2>"
            f"<p>{lead}</p><h3>The cheapest measured way to reach each target</h3>"
            + answers + front + disagree
            + (f"<p>{_warn_text(workers)}</p>" if workers > 1 else "")
            + "</div><div class='provenance'><h3>How this sweep was made</h3>" + _provenance(info, workers)
            + f"</div><div class='stand'><h3>Where each mode stands{where}</h3><ul>"
            + "".join(f"<li>{html.escape(s)}</li>" for s in sentences.values()) + "</ul></div></section>")


def _warn_text(workers: int) -> str:
    """The warning of timings taken with several workers at once."""
    return (f"<b>Timings taken with {workers} workers at once</b> disturb each other: rerun with --jobs 1 for "
            "timing-grade figures.")


# ---------------------------------------------------------------- one (size, normals) combination


def _coincide_caption(groups, what: str, fmt: str) -> str:
    if not groups:
        return ""
    listed = "; ".join(f"{', '.join(g[:-1])} and {g[-1]} (largest gap {fmt.format(gap)})" for g, gap in groups)
    return f" <b>Curves on one another</b> in {what}: {html.escape(listed)}."


class _InProcess:
    """The interface of ``ProcessPoolExecutor`` that ``write_report`` uses, drawing each figure when
    it is submitted, in this process."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def submit(self, fn, *args) -> Future:
        done: Future = Future()
        done.set_result(fn(*args))
        return done


def _figure_pool(workers: int, count: int):
    """Processes to draw ``count`` figures on: at most ``workers``, or this process for one.

    Started with "spawn": a forked child of a process that ran FLIP's OpenMP or holds threads can
    hang (docs/render.md), and a spawned one imports only the figures' modules."""
    n = min(int(workers), count)
    if n <= 1:
        return _InProcess()
    return ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"))


def _combination_charts(c: Combination, modes, styles, flip, axis, figdir, surfaces) -> dict:
    """The three charts of a combination's section: name -> (function, its arguments)."""
    # error against cost including the refinement: every surface of the combination
    by_surface = {}
    for sf in surfaces:
        srows = [r for r in c.rows if r.surface == sf]
        if srows:
            agg = aggregate(srows)
            for (m, f), cell in agg.items():
                refine = sorted(r.refine_ms for r in srows if r.mode == m and r.facets == f)
                cell["refine_ms"] = refine[len(refine) // 2]
            by_surface[sf] = agg
    return {"error": (error_vs_facets, (c.agg, modes, styles, axis, axis, figdir, f"error_vs_{axis}{c.suffix}", flip)),
            "time": (accuracy_vs_time, (c.points, modes, styles, axis, figdir, f"accuracy_vs_time{c.suffix}")),
            "refined": (accuracy_vs_cost_refined, (by_surface, modes, [s for s in surfaces if s in by_surface],
                                                   styles, axis, figdir, f"accuracy_vs_cost_refined{c.suffix}"))}


def _combination_section(i, c: Combination, combos, modes, targets, flip, theory, axis, surfaces, surface0, n_lights,
                         warn, decimation, charts: dict) -> str:
    """The HTML of a combination's section; ``charts``: the futures of ``_combination_charts``."""
    unit = axis[:-1]
    parts = [f"<section id='combo-{i}'><h2>{c.label}</h2>"]
    if len(combos) > 1 or len(surfaces) > 1:
        parts.append(f"<p class='cap'>{c.label}, surface {html.escape(surface0)}"
                     + (f" (the chart of error against cost including the refinement shows all "
                        f"{len(surfaces)} surfaces)" if len(surfaces) > 1 else "") + ".</p>")
    # error against facets
    chart = charts["error"].result()
    co = chart.notes["coincide"]
    cap = ("Each mode has its own colour, marker and line style, and the markers shrink from one mode to the next, "
           "so a curve drawn over another leaves it visible."
           + _coincide_caption(co.get("surface mask PSNR"), f"surface PSNR (within {COINCIDE_DB:g} dB at every "
                                                            f"{unit} count)", "{:.2f} dB")
           + _coincide_caption(co.get("full-frame PSNR"), f"full-frame PSNR (within {COINCIDE_DB:g} dB)", "{:.2f} dB")
           + (_coincide_caption(co.get("surface mask FLIP"), "surface FLIP (within 0.003)", "{:.4f}") if flip else "")
           + " The surface mask scores the pixels both the mesh and the true surface cover; the full frame adds "
             "the silhouette, where the polygon's outline is not the curve's, which caps every mode near "
             "+6 dB per doubling."
           + (f" Scores are averaged over {n_lights} lights (in MSE)." if n_lights > 1 else "")
           + ("" if flip else " FLIP not computed in this sweep."))
    parts.append(f"<h3>Error against {axis}</h3>" + _figure(chart, cap))
    # fitted convergence order
    trs = []
    def fmt(v, spec="{:.2f}"):
        return "-" if v is None else spec.format(v)

    for m in modes:
        fit = c.fits[m]
        rng = fit["range"]
        trs.append(f"<tr><td>{m}</td><td>{fmt(fit['db_per_doubling'])}</td><td>{fmt(fit['order'])}</td>"
                   f"<td>{rng[0] if rng else '-'}&ndash;{rng[1] if rng else '-'}</td>"
                   f"<td>{fmt(theory[m], '{:.1f}')}</td></tr>")
    parts.append("<h3>Convergence order</h3><table><tr><th>mode</th><th>dB per doubling</th><th>order in h</th>"
                 f"<th>fit range ({axis})</th><th>2D theory</th></tr>" + "".join(trs) + "</table>"
                 "<p class='cap'>"
                 + ("The slope of surface PSNR against log2(triangles), and the power of the facet size h it implies: "
                    "h ~ triangles^-1/2, so 3.01 dB per doubling per order; the full-resolution level, scored "
                    "against itself, is left out. " if decimation else
                    "The slope of surface PSNR against log2(facets), fitted from 16 facets up when the sweep has "
                    "three such counts, and the power of the facet size h it implies (6.02 dB per order); the 2D "
                    "theory is 6.02 dB per doubling per order of the mode's theoretical order, as the shading "
                    "registry gives it. ")
                 + f"Gouraud converges more slowly where the shadow boundary falls inside {axis}, because clipping "
                   "puts a kink there.</p>")
    # accuracy against time
    chart = charts["time"].result()
    n = chart.notes
    cap = (f"One marker per (mode, {unit} count), joined in {unit} order and labelled with the count where a label "
           "fits" + (f" ({n['left_out']} labels left out; every point is in figures/{chart.figure.name}.csv)"
                     if n["left_out"] else "")
           + "; the grey band joins the Pareto front, the combinations no other one beats on both time and "
             "accuracy. Exact results (PSNR = inf) are drawn 10 dB above the best finite score."
           + (f" <b>The time axis is compressed beyond {n['split']:.3g} ms</b> (the right-hand panel), where "
              f"{html.escape(', '.join(n['slow']))} lie, so that the other modes keep the width."
              if n["split"] else "") + warn)
    parts.append("<h3>Accuracy against time</h3>" + _figure(chart, cap))
    chart = charts["refined"].result()
    parts.append("<h3>Error against cost including the refinement</h3>" + _figure(
        chart, "Surface PSNR (filled markers, solid lines) and full-frame PSNR (open markers, dashed) against the "
               "mode's standalone time plus the curved-patch refinement's (0 for the surface 'mesh'): one marker "
               f"per surface, one colour per mode, one point per {unit} count, joined in {unit} order. The "
               "standalone time already holds the raster of the refined surface's 4^L times more triangles."
               + (f" <b>The time axis is compressed beyond {chart.notes['split']:.3g} ms</b> (the right-hand "
                  f"panel), where {html.escape(', '.join(chart.notes['slow']))} lie." if chart.notes["split"] else "")
               + warn))
    # the cheapest way to reach each target, per mode
    head = "<tr><th>target</th><th>cheapest</th>" + "".join(f"<th>{html.escape(m)}</th>" for m in modes) + "</tr>"
    trs = []
    for t in targets:
        ans = cheapest_to_reach(c.points, t)
        b = ans["best"]
        cells = [f"{p.facets}, {_ms(p.ms)}" + (f" ({p.ms / b.ms:.1f}x)" if b and b.ms > 0 and p is not b else "")
                 if p else "not reached" for p in (ans["per_mode"].get(m) for m in modes)]
        trs.append(f"<tr><th>{t:g} dB</th><td>{html.escape(b.mode) if b else 'none'}</td>"
                   + "".join(f"<td>{x}</td>" for x in cells) + "</tr>")
    parts.append("<h3>The cheapest way to reach a target, mode by mode</h3><table>" + head + "".join(trs)
                 + f"</table><p class='cap'>Each cell: the fewest {axis} at which the mode reaches the target, its "
                   "standalone time, and that time over the cheapest way's. Only measured combinations count.</p>")
    # FLIP against PSNR
    parts.append("<h3>Where FLIP and PSNR disagree</h3>" + _disagreements(c, modes, flip, axis))
    if i > 0:
        sentences = mode_sentences(c.agg, modes, c.fits, _orders(theory), targets, axis)
        parts.append("<h3>Where each mode stands</h3><ul>" + "".join(f"<li>{html.escape(s)}</li>"
                                                                    for s in sentences.values()) + "</ul>")
    parts.append("<h3>Error by region</h3>" + _regions(c, modes))
    parts.append("</section>")
    return "\n".join(parts)


def _disagreements(c: Combination, modes, flip: bool, axis: str, limit: int = 30) -> str:
    if not flip:
        return ("<p class='cap'>FLIP not computed in this sweep, so there is no second ranking of the modes to set "
                "against PSNR's.</p>")
    found = ranking_disagreements(c.agg, modes)
    if not found:
        return ("<p class='cap'>Surface PSNR and surface FLIP rank every pair of modes the same way at every "
                "count (differences under 0.1 dB or 0.001 FLIP count as ties).</p>")
    rows = []
    for d in found[:limit]:
        a, b = d["psnr_better"], d["flip_better"]
        dp = d["psnr"][a] - d["psnr"][b]
        rows.append(f"<tr><td>{d['facets']}</td><td>{html.escape(a)} over {html.escape(b)}</td>"
                    f"<td>{'exact' if math.isinf(dp) else f'{dp:+.2f}'}</td>"
                    f"<td>{html.escape(b)} over {html.escape(a)}</td>"
                    f"<td>{d['flip'][a] - d['flip'][b]:+.4f}</td></tr>")
    more = f" The first {limit} of {len(found)} are shown." if len(found) > limit else ""
    return (f"<table><tr><th>{axis}</th><th>PSNR prefers</th><th>by (dB)</th><th>FLIP prefers</th>"
            "<th>by (FLIP)</th></tr>" + "".join(rows) + "</table>"
            "<p class='cap'>The counts where surface PSNR and surface FLIP (a perceptual difference, lower is "
            "better) rank two modes the other way round, beyond ties of 0.1 dB and 0.001 FLIP. PSNR weighs every "
            "pixel's squared error; FLIP weighs what a viewer sees, such as a kink in the shading near the "
            f"terminator at low counts.{more}</p>")


def _regions(c: Combination, modes) -> str:
    reg_rows = []
    counts = sorted({r.facets for r in c.base})
    for m in modes:
        for f in counts:
            rs = [r for r in c.base if r.mode == m and r.facets == f and r.region_rms]
            if not rs:
                continue
            cells = []
            for region in ("interior", "terminator", "silhouette"):
                vals = [r.region_rms[region]["rms"] for r in rs if region in r.region_rms]
                cells.append(f"{np.sqrt(np.mean(np.square(vals))):.2e}" if vals else "-")
            reg_rows.append(f"<tr><td>{m}</td><td>{f}</td>" + "".join(f"<td>{x}</td>" for x in cells) + "</tr>")
    return ("<div class='wide'><table><tr><th>mode</th><th>count</th><th>interior RMS</th>"
            "<th>terminator band RMS</th><th>silhouette band RMS</th></tr>" + "".join(reg_rows) + "</table></div>"
            "<p class='cap'>Interior: the surface mask away from the limb and the terminator. Terminator band: "
            "|N&middot;L| &lt; 0.1 on the true surface, where clipping makes Gouraud kink. Silhouette band: within "
            "3 pixels of the shared mask's edge, where every mode's error is O(h).</p>")


# ---------------------------------------------------------------- contact sheet, all results


def _chosen_contact(entries: list[dict], levels) -> list[dict]:
    """The contact entries to show: all the sweep wrote, or those of ``levels``."""
    if levels is None:
        return entries
    have = {e["level"]: e for e in entries}
    missing = [lv for lv in levels if lv not in have]
    if missing:
        raise InputError(f"contact_facets: the sweep wrote contact images at {sorted(have) or 'no level'}, "
                         f"not at {missing}; choose among those", "contact_facets")
    return [have[lv] for lv in dict.fromkeys(levels)]


def _contact_modes(loaded: list, modes) -> list:
    """The modes every level of the contact sheet has images of."""
    return [m for m in modes if all(f"image_{m}" in a for _, a in loaded)]


def _contact_section(loaded: list, sheet: Future | None) -> str:
    """The contact sheet from the images the sweep wrote (``store.read_contact``, ``load_contact``:
    (entry, arrays) per level), drawn by ``sheet``."""
    if not loaded:
        return ("<p>No contact images in this directory: the sweep writes them once its jobs are done "
                "(run it again to finish it).</p>")
    chart = sheet.result()
    h, w = loaded[0][1]["reference"].shape[:2]
    cap = (f"One row per mode, an image and its error image at each level the sweep chose, from the {w}&times;{h} "
           "images it wrote to contact/ (upsampled to the thumbnails, nearest pixel). "
           + ("The reference is the same image at every level, so it is shown once. " if chart.notes["one_reference"]
              else "Each level has its own reference. ")
           + "Each level's error maps share the colour bar above them (square-root ramp, 0 to that level's largest "
             "error over the surface mask; dark grey: outside the mask), so the modes of a level compare directly.")
    # the alt text stays "contact sheet" (the store's tests find the sheet by it)
    img = replace(chart, alt="contact sheet")
    return f"<figure>{_img(img)}<figcaption>{cap} {html.escape(chart.alt)}.</figcaption></figure>"


def _cell(value, fmt: str) -> str:
    """One cell of the table of all results: '-' for none, 'inf' for an exact result."""
    if value is None:
        return "-"
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return format(value, fmt) if fmt else str(value)


def _all_results(rows, meta: dict, info) -> str:
    cols = report_columns()
    head = "<tr>" + "".join(f"<th>{html.escape(c.heading)}</th>" for c in cols) + "</tr>"
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_cell(getattr(r, c.name), c.fmt))}</td>" for c in cols)
                   + "</tr>" for r in rows)
    lights = "; ".join("(" + ", ".join(f"{v:.3f}" for v in light) + ")" for light in meta.get("lights") or [])
    facts = [("jobs", meta.get("jobs")), ("repeats (timed frames per job, median)", meta.get("repeats")),
             ("lights (toward the light)", lights), ("shape parameters", meta.get("params") or "the shape's own"),
             ("mesh file", meta.get("mesh") or "-"), ("effects", meta.get("effects") or "-")]
    runs = "" if info is None else "".join(
        f"<tr><th>run {k + 1}</th><td>{html.escape(str(r.get('started', '?')))}, "
        f"{html.escape(_duration(float(r.get('duration_s') or 0.0)))}, {r.get('jobs_run', '?')} of "
        f"{r.get('jobs_total', '?')} jobs: <code>{html.escape(str(r.get('command', '')))}</code></td></tr>"
        for k, r in enumerate(info["runs"]))
    return ('<section id="all"><h2>All results</h2>'
            f"<div class='wide'><table>{head}{body}</table></div>"
            "<h3>The sweep</h3><table class='prov'>"
            + "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(v))}</td></tr>" for k, v in facts)
            + runs + "</table></section>")
