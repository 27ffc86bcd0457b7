"""Write the benchmark tables of docs/performance.md from a benchmark results file.

    python benchmarks/readme.py [benchmarks/results/<date>.json]

Replaces the text between ``<!-- perf:begin -->`` and ``<!-- perf:end -->`` in
docs/performance.md with the tables and the lists of met and missed targets, and the blocks
``<!-- perf:quickstart:begin -->`` and ``<!-- perf:threads:begin -->`` (to their ``...:end -->``)
with the tables of the file's ``quickstart`` and ``threads`` documents, so that
the page states exactly what the committed results file holds (the newest one by
default). It only reads the results file: nothing is measured here. Nothing is
rounded in favour of a target: "met" is the benchmark's own verdict, value <= limit.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
PAGE = HERE.parent / "docs" / "performance.md"
BEGIN, END = "<!-- perf:begin -->", "<!-- perf:end -->"


def threads_table(results: dict) -> str:
    """The speed-up table of a ``benchmarks/threads.py`` document's ``scenes``: one row per
    stage (in the order measured), one column per scene (1-thread ms -> 2-thread ms, ratio)."""
    scenes = list(results)
    stages = list(dict.fromkeys(k for s in scenes for k in results[s]["stages"]))
    lines = ["| stage | " + " | ".join(scenes) + " |", "|---|" + "---|" * len(scenes)]
    for k in stages:
        cells = []
        for s in scenes:
            st = results[s]["stages"].get(k)
            cells.append("-" if st is None else
                         f"{st['1']['median_ms']:.1f} → {st['2']['median_ms']:.1f} ms, **×{st['speedup']:.2f}**")
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    loads = [f"{results[s]['load_before'][0]:.1f}–{results[s]['load_after'][0]:.1f}" for s in scenes]
    lines.append("| load average (1 min, ours included) | " + " | ".join(loads) + " |")
    others = [f"{results[s]['others_busy_cores']:.2f}" if results[s]["others_busy_cores"] is not None else "-"
              for s in scenes]
    lines.append("| cores busy with other processes | " + " | ".join(others) + " |")
    return "\n".join(lines)


def _threads_block(res: dict) -> str:
    th = res["threads"]
    return (f"From `benchmarks/results/{res['date']}.json` (`threads`): {th['runs']} runs of each thread count, "
            f"alternating, medians; modes {', '.join(th['modes'])}, no scores.\n\n" + threads_table(th["scenes"]))


def _s(v: float) -> str:
    return f"{v:.2f} s"


def _quickstart_block(res: dict) -> str:
    qs = res["quickstart"]
    base = qs["base"]
    cols = [(k, side) for k in ("quickstart_cold", "quickstart_cached") for side in ("base", "this")]
    name = {("quickstart_cold", "base"): f"{base}, no bytecode", ("quickstart_cold", "this"): "now, no bytecode",
            ("quickstart_cached", "base"): f"{base}, bytecode", ("quickstart_cached", "this"): "now, bytecode"}
    sides = [qs[k][side] for k, side in cols]

    def row(label, cell):
        return f"| {label} | " + " | ".join(cell(s) for s in sides) + " |"

    def ms(v):
        return "–" if v is None else f"{v * 1e3:,.0f}".replace(",", " ")

    lines = [f"`{qs['quickstart_command']}` from `benchmarks/results/{res['date']}.json` (`quickstart`): fresh "
             f"processes of {base} and of this checkout, alternately, {len(sides[0]['wall_s']['runs'])} of each "
             f"after a warm-up; load average {qs['load_before'][0]:.1f} before and {qs['load_after'][0]:.1f} after "
             "(medians, min–max in parentheses; ms unless marked):", "",
             "| | " + " | ".join(name[c] for c in cols) + " |", "|---|" + "---|" * len(cols),
             row("**wall time**", lambda s: f"**{_s(s['wall_s']['median'])}** ({s['wall_s']['min']:.2f}–"
                                            f"{s['wall_s']['max']:.2f})"),
             row("CPU time (user + system)", lambda s: _s(s["cpu_s"]["median"])),
             row("start, imports and exit", lambda s: ms(s["start_imports_exit_s"])),
             row("of which trimesh (cumulative import)", lambda s: ms(s["imports_s"].get("trimesh"))),
             row("render (all stages)", lambda s: ms(s["render_s"])),
             row("of which scores", lambda s: ms(s["stages_s"].get("scores"))),
             row("of which interpolate:normal / reference / rasterize", lambda s: " / ".join(
                 ms(s["stages_s"].get(k)) for k in ("interpolate:normal", "reference", "rasterize"))),
             row("write (every file)", lambda s: ms(s["write_s"]))]
    same = qs.get("same_results", {})
    if same:
        lines += ["", f"Same files on both sides: {'yes' if same['same_files'] else '**no**'}; EXR and grey PNG "
                  f"pixels that differ: {same['pixels_differ'] or 'none'}; `metrics.json` the same but for its "
                  f"timings, versions and git sha: {'yes' if same.get('metrics_same_untimed') else '**no**'}"
                  + (f" (it differs in: {', '.join(same['metrics_differ'])})" if same.get("metrics_differ") else "")
                  + "."]
    for key, label in (("sweep", "with FLIP (the default)"), ("sweep_no_flip", "with `--no-flip`")):
        if key in qs:
            b, t = qs[key]["base"], qs[key]["this"]
            lines += ["", f"**The README's sweep** {label}, {b['jobs']} jobs at 256², "
                      f"{len(t['wall_s']['runs'])} runs of each side alternately: {b['jobs_per_s']:.2f} → "
                      f"**{t['jobs_per_s']:.2f} jobs/s** (×{t['jobs_per_s'] / b['jobs_per_s']:.2f}; "
                      f"{b['wall_s']['median']:.1f} → {t['wall_s']['median']:.1f} s), {b['cpu_s_per_job']:.2f} → "
                      f"{t['cpu_s_per_job']:.2f} CPU s a job"
                      + (f"; the jobs alone (the sweep's recorded duration, without its start, report and "
                         f"exit): {b['jobs_phase_per_s']:.2f} → {t['jobs_phase_per_s']:.2f} jobs/s "
                         f"(×{t['jobs_phase_per_s'] / b['jobs_phase_per_s']:.2f})" if "jobs_phase_per_s" in t else "")
                      + "."]
    lines += ["", f"`{qs['sweep_command']}`"]
    return "\n".join(lines)


#: the generated blocks of the page: (begin, end, what the results file must hold, renderer)
BLOCKS = (
    ("<!-- perf:quickstart:begin -->", "<!-- perf:quickstart:end -->", "quickstart", _quickstart_block),
    ("<!-- perf:threads:begin -->", "<!-- perf:threads:end -->", "threads", _threads_block),
)


def _value(t: dict) -> str:
    """A target's value with enough digits that a miss never prints as the limit."""
    v = t["value"]
    return f"{v:.3f}" if (round(v, 2) <= t["limit"]) != (v <= t["limit"]) else f"{v:.2f}"


def _ms(st: dict) -> str:
    """Median, with min and max below it (the spread of the 7 runs)."""
    return f"{st['median_ms']:.1f} ({st['min_ms']:.1f}–{st['max_ms']:.1f})"


def _scene_rows(res: dict) -> list[str]:
    rows = ["| scene | ours, 4 modes (ms) | VTK, 4 renders (ms) | ratio | ours Phong (ms) | VTK Phong (ms) "
            "| ratio | pass ÷ floor: flat / Gouraud / Phong / slerp | floor (ms) | cold ÷ steady |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for sc in res["scenes"]:
        r = sc["ratios"]
        passes = " / ".join(f"{r[f'{m}_pass_vs_floor']:.2f}" for m in ("flat", "gouraud", "phong", "slerp"))
        cold = f"{r['cold_vs_steady']:.2f}" if "cold_vs_steady" in r else "n/a"
        rows.append(f"| {sc['scene']} @ {sc['size'][0]}² | {_ms(sc['ours_4mode']['total'])} "
                    f"| {_ms(sc['vtk_4renders'])} | **{r['4mode_vs_vtk']:.2f}** "
                    f"| {_ms(sc['ours_phong']['total'])} | {_ms(sc['vtk_phong'])} "
                    f"| **{r['phong_vs_vtk']:.2f}** | {passes} | {_ms(sc['floor'])} | {cold} |")
    return rows


def _stage_rows(res: dict) -> list[str]:
    stages = ("rasterize", "runs", "shade:flat", "shade:gouraud", "shade:phong", "shade:slerp")
    rows = ["| scene | " + " | ".join(s.replace("shade:", "") for s in stages) + " |",
            "|---|" + "---|" * len(stages)]
    for sc in res["scenes"]:
        st = sc["ours_4mode"]["stages"]
        cells = [f"{st[s]['median_ms']:.1f}" if s in st else "–" for s in stages]
        rows.append(f"| {sc['scene']} @ {sc['size'][0]}² | " + " | ".join(cells) + " |")
    return rows


def _short(ms: float) -> str:
    """A time in ms with about three significant digits."""
    return f"{ms:.2f}" if ms < 10 else f"{ms:.1f}" if ms < 100 else f"{ms:.0f}"


def _floor_scenes(res: dict) -> tuple[list[dict], list[str]]:
    """The scenes that carry per-mode floors, and the modes, in the results file's order."""
    scenes = [sc for sc in res["scenes"] if "mode_floors" in sc]
    return scenes, (list(scenes[0]["mode_floors"]["modes"]) if scenes else [])


def _mode_floor_rows(res: dict) -> list[str]:
    """Each pass (in a frame of its own mode) against its own mode floor: the ratio, and the
    two medians it is made of."""
    scenes, modes = _floor_scenes(res)
    rows = ["| scene | " + " | ".join(modes) + " |", "|---|" + "---|" * len(modes)]
    for sc in scenes:
        pm = sc["mode_floors"]["modes"]
        cells = [f"**{sc['ratios'][f'{m}_pass_vs_mode_floor']:.2f}** ({_short(pm[m]['pass']['median_ms'])} / "
                 f"{_short(pm[m]['floor']['median_ms'])})" for m in modes]
        rows.append(f"| {sc['scene']} @ {sc['size'][0]}² | " + " | ".join(cells) + " |")
    return rows


def _per_pixel_rows(res: dict) -> list[str]:
    """Each pass (in a frame of its own mode) per covered pixel, in ns: its median time over the
    scene's covered pixels."""
    scenes, modes = _floor_scenes(res)
    rows = ["| scene (covered pixels) | " + " | ".join(modes) + " |", "|---|" + "---|" * len(modes)]
    for sc in scenes:
        mf = sc["mode_floors"]
        n = mf["covered_pixels"]
        cells = [f"{mf['modes'][m]['pass']['median_ms'] * 1e6 / n:.3g}" for m in modes]
        rows.append(f"| {sc['scene']} @ {sc['size'][0]}² ({n:,}) | " + " | ".join(cells) + " |")
    return rows


def _plain_floor_rows(res: dict) -> list[str]:
    """The same passes against the plain floor, with the plain floor, the image write and
    the covered pixels of each scene."""
    scenes, modes = _floor_scenes(res)
    rows = ["| scene | " + " | ".join(modes) + " | plain floor (ms) | image write (ms) | covered pixels |",
            "|---|" + "---|" * (len(modes) + 3)]
    for sc in scenes:
        mf = sc["mode_floors"]
        cells = [f"{sc['ratios'][f'{m}_standalone_pass_vs_floor']:.2f}" for m in modes]
        rows.append(f"| {sc['scene']} @ {sc['size'][0]}² | " + " | ".join(cells)
                    + f" | {_short(sc['floor']['median_ms'])} | {_short(mf['image_write']['median_ms'])} "
                    f"| {mf['covered_pixels']:,} |")
    return rows


def _floor_check_rows(res: dict) -> list[str]:
    """max |floor - pass| over the covered pixels; where the pixels of thin faces differ,
    the figure without them first and theirs in parentheses."""
    scenes, modes = _floor_scenes(res)
    rows = ["| scene | " + " | ".join(modes) + " | thin-face pixels |", "|---|" + "---|" * (len(modes) + 1)]
    for sc in scenes:
        pm = sc["mode_floors"]["modes"]
        cells = []
        for m in modes:
            regular, every = pm[m]["max_abs_diff_regular"], pm[m]["max_abs_diff"]
            cells.append(f"{regular:.1e}" + (f" (thin: {every:.1e})" if every > regular else ""))
        rows.append(f"| {sc['scene']} @ {sc['size'][0]}² | " + " | ".join(cells)
                    + f" | {sc['mode_floors']['thin_pixels']} |")
    return rows


def _mode_floor_verdicts(res: dict) -> list[str]:
    """Per mode, the scenes where pass ÷ mode floor meets its target and those where it
    misses, with the figures (the benchmark's own verdicts, from its targets)."""
    scenes, modes = _floor_scenes(res)
    verdict = {t["target"]: t for t in res["targets"]}
    out, n_met, n_all = [], 0, 0
    for m in modes:
        met, missed = [], []
        for sc in scenes:
            t = verdict.get(f"{m} pass / mode floor, {sc['scene']} tris @ {sc['size'][0]}^2")
            if t is None:
                continue
            (met if t["met"] else missed).append(f"{sc['scene']} @ {sc['size'][0]}² ({_value(t)})")
            n_met, n_all = n_met + t["met"], n_all + 1
        out.append(f"- **{m}**: met at " + (", ".join(met) or "no scene") + "; missed at "
                   + (", ".join(missed) or "no scene") + ".")
    return [f"Pass ÷ mode floor ≤ 1.5: met {n_met} times out of {n_all}."] + [""] + out


def _accuracy_rows(res: dict) -> list[str]:
    """One row per facet count, one column per mode the results file holds (in its order)."""
    by, modes = {}, []
    for row in res["accuracy_cost"]:
        by.setdefault(row["facets"], {})[row["mode"]] = row
        if row["mode"] not in modes:
            modes.append(row["mode"])
    rows = ["| facets | " + " | ".join(modes) + " |", "|---|" + "---|" * len(modes)]
    for f, have in sorted(by.items()):
        cells = [f"{have[m]['psnr_surface']:.1f} dB, {have[m]['standalone_ms']:.1f} ms" if m in have else "–"
                 for m in modes]
        rows.append(f"| {f} | " + " | ".join(cells) + " |")
    return rows


def render(res: dict) -> str:
    m = res["machine"]
    fresh = [sc for sc in res["scenes"] if "peak_rss_mb" in sc.get("fresh_process", {})]
    out = [f"Measured on {res['date']}: {m['cpu']} ({m['cores']} cores), Python {m['python']}, "
           f"NumPy {m['numpy']}, VTK {m['vtk']} (EGL), {m['platform']}. Median of {res['runs']} runs, min–max in parentheses"
           + (f"; the whole benchmark took {res['wall_s'] / 60:.0f} min." if "wall_s" in res else "."), ""]
    out += _scene_rows(res)
    out += ["", "Our stages in the 4-mode frame (median ms; `runs` builds the G-buffer's runs and chunks):", ""]
    out += _stage_rows(res)
    out += [""]
    if _floor_scenes(res)[0]:
        out += ["**Each pass against its own mode floor** (pass ÷ mode floor; in parentheses the pass and the "
                "floor, median ms). Each pass is timed in a frame of its own mode, alternately with its floor, "
                "within one run; the target is ≤ 1.5:", ""]
        out += _mode_floor_rows(res)
        out += [""] + _mode_floor_verdicts(res)
        out += ["", "**Each pass per covered pixel** (ns; the same medians over the scene's covered pixels):", ""]
        out += _per_pixel_rows(res)
        out += ["", "**The same passes against the plain floor** (pass ÷ plain floor), with the plain floor, the "
                "time to write one mode's values into its (H, W) image (`GBuffer.scatter`, what every pass ends "
                "with, included in the pass and not in any floor) and the covered pixels:", ""]
        out += _plain_floor_rows(res)
        out += ["", "**Each floor against its pass's image**: max |floor − pass| over the covered pixels (for the "
                "pixels of thin faces, which fast-phong gives Phong's value and not its polynomial's, the "
                "figure in parentheses includes them):", ""]
        out += _floor_check_rows(res)
        out += [""]
    if fresh:
        out.append("Fresh process (default allocator): " + "; ".join(
            f"{sc['scene']} @ {sc['size'][0]}²: import {sc['fresh_process'].get('import_ms', float('nan')):.0f} ms, "
            f"cold {sc['fresh_process']['cold_ms']:.0f} ms, steady {sc['fresh_process']['steady_ms']:.0f} ms, "
            f"peak RSS {sc['fresh_process']['peak_rss_mb'] / 1024:.2f} GB" for sc in fresh) + ".")
        out.append("")
    big = res.get("big_mesh")
    if big and "peak_rss_mb" in big:
        out.append(f"Largest mesh: {big['triangles']:,} triangles at {big['size'][0]}², 4 modes, in a fresh "
                   f"process: peak RSS {big['peak_rss_mb'] / 1024:.2f} GB (the loaded mesh alone "
                   f"{big['mesh_rss_mb'] / 1024:.2f} GB), frame {big['cold_ms'] / 1e3:.1f} s.")
        out.append("")
    g = res["growth"]
    out.append(f"Time growth over {g['sizes'][0]}²…{g['sizes'][-1]}² (40k triangles): exponent "
               f"{g['exponent']:.2f}. `meshshade --help`: {res['cli']['help']['median_ms']:.0f} ms; "
               f"`meshshade render sphere` end to end, with scores and files: "
               f"{res['cli']['render_sphere']['median_ms'] / 1e3:.1f} s.")
    out.append("")
    missed = [t for t in res["targets"] if not t["met"]]
    out.append("**Targets missed in this run:**" if missed else "**Every plain target is met in this run.**")
    out.append("")
    for t in missed:
        out.append(f"- {t['target']}: {_value(t)} (target ≤ {t['limit']:g})")
    if missed:
        out.append("")
    out += ["Every target of the run (value ≤ limit is met):", "",
            "| target | measured | limit | met | stretch |", "|---|---|---|---|---|"]
    for t in res["targets"]:
        stretch = "" if t["stretch"] is None else f"≤ {t['stretch']:g}: {'met' if t['stretch_met'] else 'missed'}"
        out.append(f"| {t['target']} | {_value(t)} | {t['limit']:g} | {'yes' if t['met'] else '**no**'} "
                   f"| {stretch} |")
    out += ["", "**What accuracy costs** (sphere at 512², standalone time = raster + one pass, surface PSNR), "
            "from the same run — the table the sweep report plots:", ""]
    out += _accuracy_rows(res)
    out += ["", "Read across a row for the cost of a mode, down a column for the cost of facets."]
    if res.get("refinement"):
        out += ["", "**What curved patches buy** (Phong on the sphere at 512², full-frame / surface PSNR; the "
                "refine stage's and the whole render's median time):", "",
                "| facets | surface | level | drawn triangles | PSNR full / surface | refine | render |",
                "|---|---|---|---|---|---|---|"]
        for row in res["refinement"]:
            level = "–" if row["level"] is None else row["level"]
            out.append(f"| {row['facets']} | {row['surface']} | {level} | {row['drawn_triangles']:,} | "
                       f"{row['psnr']:.1f} / {row['psnr_surface']:.1f} dB | {row['refine_ms']:.1f} ms | "
                       f"{row['total_ms']:.0f} ms |")
    return "\n".join(out)


def _fill(text: str, begin: str, end: str, body: str) -> str:
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return head + begin + "\n" + body + "\n" + end + tail


def main(argv: list[str]) -> int:
    if argv and argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        return 0
    if argv:
        path = Path(argv[0])
        if not path.is_file():
            print(f"no results file {path}; expected benchmarks/results/<date>.json", file=sys.stderr)
            return 2
    else:
        files = sorted((HERE / "results").glob("[0-9]*.json"))
        if not files:
            print("no results file in benchmarks/results; run python benchmarks/run.py first", file=sys.stderr)
            return 2
        path = files[-1]
    res = json.loads(path.read_text())
    shown = PAGE.relative_to(HERE.parent)
    text = PAGE.read_text()
    if BEGIN not in text or END not in text:
        print(f"{shown} has no {BEGIN} ... {END} block", file=sys.stderr)
        return 2
    text = _fill(text, BEGIN, END, render(res))
    for begin, end, key, block in BLOCKS:
        if key not in res:
            print(f"{path} has no {key!r} document (run without --skip-companions); {begin} left as it is")
        elif begin in text and end in text:
            text = _fill(text, begin, end, block(res))
        else:
            print(f"{shown} has no {begin} ... {end} block", file=sys.stderr)
            return 2
    PAGE.write_text(text)
    print(f"{shown}: benchmark tables written from {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
