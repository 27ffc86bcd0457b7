"""The quickstart's wall time and the sweep's throughput, this checkout against another revision.

    python benchmarks/quickstart.py                 # against 4c0dea0; writes benchmarks/results/quickstart-<date>.json
    python benchmarks/quickstart.py --base REV --runs 5 --sweep-runs 3 --out /tmp/bench

It checks REV out into a temporary git worktree (as ``benchmarks/guard.py`` does) and runs
both sides with this interpreter, each from its own source tree (``PYTHONPATH``), in fresh
processes, alternating base and this checkout so that both see the same state of the machine:

* **the quickstart**: ``python -m meshshade render sphere --out DIR`` (512^2, the default modes,
  scores on, every file), timed from outside as the process's wall time, into an empty
  directory each time; ``--runs`` runs of each side after one warm-up of each. Its breakdown
  comes from the run's own ``metrics.json`` (each stage, ``write``, the render's ``total``):
  what is left of the wall time is the interpreter's start, the imports before the render and
  the exit. One more run of each side with ``-X importtime`` gives the heavy imports'
  cumulative times (trimesh, matplotlib, scipy, scikit-image, OpenImageIO, Pillow).
* **with and without a bytecode cache**: this machine sets ``PYTHONDONTWRITEBYTECODE=1``, so a
  fresh process compiles every module of the project from source; an installed package (or a
  checkout whose ``__pycache__`` can be written) loads compiled bytecode. Both are timed: "cold"
  as the environment has it, "cached" with ``PYTHONPYCACHEPREFIX`` pointing at a temporary
  directory that the warm-up fills.
* **the sweep**: the README's sweep at 256^2 (``meshshade sweep sphere --facets
  4,8,16,32,64,128 --modes all --normals analytic,angle --size 256 --jobs 2``, 12 jobs) into an
  empty directory, ``--sweep-runs`` runs of each side alternately; throughput is jobs per second
  of the whole command's wall time, and of its jobs alone (the duration ``sweep_info.json`` records;
  the rest is the start, the report and the exit). Then the same sweep with ``--no-flip``: FLIP, on by default
  in a sweep, is most of a job's time, and this shows what the rest costs.
* **the same results**: the two sides' quickstart directories hold the same files; every EXR
  and grey PNG has the same pixels, and ``metrics.json`` is the same but for its timings,
  versions and git sha; the error PNGs are compared pixel by pixel and their differing pixels
  counted (they are drawn differently: ``meshshade.io.images``).

Each run's CPU time (its process and children, user and system) is recorded beside its wall
time: on a machine that other work loads, CPU time moves less than wall time. The machine's
load average is recorded before and after. Nothing is asserted: it reports.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
QUICKSTART = ["render", "sphere"]
SWEEP = ["sweep", "sphere", "--facets", "4,8,16,32,64,128", "--modes", "all", "--normals", "analytic,angle",
         "--size", "256", "--jobs", "2"]
SWEEP_JOBS = 12                       # 6 facet counts x 2 normals kinds
HEAVY = ("trimesh", "matplotlib", "scipy", "skimage", "OpenImageIO", "PIL", "numpy", "click")
UNTIMED = ("time_s", "git_sha", "libraries", "meshshade_version")


def _env(tree: Path, cache: Path | None) -> dict:
    env = dict(os.environ, PYTHONPATH=f"{tree}{os.pathsep}{tree / 'cli'}", MPLBACKEND="Agg")
    if cache is None:
        env["PYTHONDONTWRITEBYTECODE"] = "1"
        env.pop("PYTHONPYCACHEPREFIX", None)
    else:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = str(cache)
    return env


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _run(args: list[str], env: dict, cwd: Path, extra: tuple = ()) -> tuple[float, str, float]:
    """Run ``python -m meshshade ARGS``: (wall seconds, its stderr, CPU seconds of it and its children)."""
    t0, c0 = time.perf_counter(), _cpu()
    proc = subprocess.run([sys.executable, *extra, "-m", "meshshade", *args], env=env, cwd=cwd,
                          capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return wall, proc.stderr, cpu


def _fresh(path: Path) -> Path:
    shutil.rmtree(path, ignore_errors=True)
    return path


def _stats(values: list[float]) -> dict:
    return {"median": statistics.median(values), "min": min(values), "max": max(values), "runs": values}


def _imports(stderr: str) -> dict:
    """Cumulative -X importtime seconds of each top-level heavy package (its first import)."""
    out = {}
    for line in stderr.splitlines():
        if not line.startswith("import time:") or "|" not in line:
            continue
        _, cumulative, name = line.split("|")
        name = name.strip()
        if name in HEAVY and name not in out and cumulative.strip().isdigit():
            out[name] = int(cumulative) / 1e6
    return out


def _quickstart(sides: dict, work: Path, runs: int, cache_root: Path | None) -> dict:
    results = {}
    envs = {}
    for side, tree in sides.items():
        cache = None if cache_root is None else cache_root / side
        envs[side] = _env(tree, cache)
        _run([*QUICKSTART, "--out", str(_fresh(work / f"qs-{side}"))], envs[side], work)        # warm-up
        results[side] = {"wall_s": [], "cpu_s": [], "stages": []}
    for _ in range(runs):
        for side in sides:
            out = _fresh(work / f"qs-{side}")
            wall, _, cpu = _run([*QUICKSTART, "--out", str(out)], envs[side], work)
            times = json.loads((out / "metrics.json").read_text())["time_s"]
            results[side]["wall_s"].append(wall)
            results[side]["cpu_s"].append(cpu)
            results[side]["stages"].append(times)
    summary = {}
    for side, r in results.items():
        stage_names = [k for k in r["stages"][0]]
        stages = {k: statistics.median(t.get(k, 0.0) for t in r["stages"]) for k in stage_names}
        rest = [w - t.get("total", 0.0) for w, t in zip(r["wall_s"], r["stages"])]
        summary[side] = {"wall_s": _stats(r["wall_s"]), "cpu_s": _stats(r["cpu_s"]), "stages_s": stages,
                         "render_s": statistics.median(t.get("total", 0.0) - t.get("write", 0.0)
                                                       for t in r["stages"]),
                         "write_s": stages.get("write"),
                         "start_imports_exit_s": statistics.median(rest)}
        _, stderr, _ = _run([*QUICKSTART, "--out", str(_fresh(work / f"qs-{side}-it"))], envs[side], work,
                            extra=("-X", "importtime"))
        summary[side]["imports_s"] = _imports(stderr)
    return summary


def _sweep(sides: dict, work: Path, runs: int, cache_root: Path | None, extra: tuple = ()) -> dict:
    walls = {side: [] for side in sides}
    cpus = {side: [] for side in sides}
    phases = {side: [] for side in sides}
    for _ in range(runs):
        for side, tree in sides.items():
            env = _env(tree, None if cache_root is None else cache_root / side)
            out = _fresh(work / f"sweep-{side}")
            wall, _, cpu = _run([*SWEEP, *extra, "--out", str(out)], env, work)
            walls[side].append(wall)
            cpus[side].append(cpu)
            # the jobs' own duration, as the sweep records it; the rest of the wall time is the
            # start, the report and the exit
            phases[side].append(json.loads((out / "sweep_info.json").read_text())["runs"][-1]["duration_s"])
    return {side: {"wall_s": _stats(w), "cpu_s": _stats(cpus[side]), "jobs": SWEEP_JOBS,
                   "jobs_per_s": SWEEP_JOBS / statistics.median(w),
                   "jobs_phase_s": _stats(phases[side]),
                   "jobs_phase_per_s": SWEEP_JOBS / statistics.median(phases[side]),
                   "cpu_s_per_job": statistics.median(cpus[side]) / SWEEP_JOBS} for side, w in walls.items()}


def _pixels(path: Path) -> np.ndarray:
    import OpenImageIO as oiio

    buf = oiio.ImageBuf(str(path))
    return buf.get_pixels(oiio.FLOAT if path.suffix == ".exr" else oiio.UINT8)


def _untimed(obj):
    if isinstance(obj, dict):
        return {k: _untimed(v) for k, v in obj.items() if k not in UNTIMED}
    if isinstance(obj, list):
        return [_untimed(v) for v in obj]
    return obj


def _same_results(a: Path, b: Path) -> dict:
    files_a, files_b = sorted(p.name for p in a.iterdir()), sorted(p.name for p in b.iterdir())
    report = {"same_files": files_a == files_b, "only_base": sorted(set(files_a) - set(files_b)),
              "only_this": sorted(set(files_b) - set(files_a)), "pixels_differ": {}, "error_png_pixels_differ": {},
              "bytes_same": []}
    for name in sorted(set(files_a) & set(files_b)):
        pa, pb = a / name, b / name
        if pa.read_bytes() == pb.read_bytes():
            report["bytes_same"].append(name)
        if name == "metrics.json":
            ua, ub = _untimed(json.loads(pa.read_text())), _untimed(json.loads(pb.read_text()))
            report["metrics_same_untimed"] = ua == ub
            # which top-level entries differ (a new stage in the plan, say)
            report["metrics_differ"] = sorted(k for k in set(ua) | set(ub) if ua.get(k) != ub.get(k))
            continue
        x, y = _pixels(pa), _pixels(pb)
        if name.endswith(".png"):
            # an opaque alpha channel adds nothing to a pixel: compare colours (the error images
            # were RGBA with alpha 255, and are RGB)
            x, y = (v[..., :3] if v.shape[-1] == 4 and np.all(v[..., 3] == 255) else v for v in (x, y))
        if x.shape != y.shape:
            differ = -1
        else:
            differ = int(np.count_nonzero((x != y).any(axis=-1)))
        if name.startswith("error_"):
            report["error_png_pixels_differ"][name] = {"pixels": differ, "of": int(x.shape[0] * x.shape[1])}
        elif differ:
            report["pixels_differ"][name] = differ
    return report


def _load() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--base", default="4c0dea0", help="the revision to compare with (default 4c0dea0)")
    ap.add_argument("--runs", type=int, default=5, help="quickstart runs of each side (median), default 5")
    ap.add_argument("--sweep-runs", type=int, default=3, help="sweep runs of each side, default 3 (0: none)")
    ap.add_argument("--out", type=Path, default=HERE / "results", help="directory of the results file")
    args = ap.parse_args(argv)
    started, load_before = time.perf_counter(), _load()
    with tempfile.TemporaryDirectory(prefix="meshshade-quickstart-") as tmp:
        tmp = Path(tmp)
        base = tmp / "base"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(base), args.base],
                       check=True, capture_output=True)
        try:
            sides = {"base": base, "this": ROOT}
            work = tmp / "work"
            work.mkdir()
            doc = {"date": dt.date.today().isoformat(), "base": args.base,
                   "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                               "python": platform.python_version(), "numpy": np.__version__,
                               "platform": platform.platform()},
                   "load_before": load_before, "quickstart_command": "meshshade " + " ".join(QUICKSTART),
                   "sweep_command": "meshshade " + " ".join(SWEEP)}
            doc["quickstart_cold"] = _quickstart(sides, work, args.runs, None)
            doc["same_results"] = _same_results(work / "qs-base", work / "qs-this")
            doc["quickstart_cached"] = _quickstart(sides, work, args.runs, tmp / "pycache")
            if args.sweep_runs:
                doc["sweep"] = _sweep(sides, work, args.sweep_runs, None)
                # FLIP is most of a job's time: the same sweep without it shows the rest
                doc["sweep_no_flip"] = _sweep(sides, work, args.sweep_runs, None, ("--no-flip",))
            doc["load_after"] = _load()
            doc["wall_s"] = time.perf_counter() - started
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)],
                           check=False, capture_output=True)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"quickstart-{doc['date']}.json"
    path.write_text(json.dumps(doc, indent=1) + "\n")
    for key in ("quickstart_cold", "quickstart_cached"):
        for side, s in doc[key].items():
            w = s["wall_s"]
            print(f"{key:<18} {side:<5} wall {w['median']:.2f} s ({w['min']:.2f}-{w['max']:.2f}), CPU "
                  f"{s['cpu_s']['median']:.2f} s; render "
                  f"{s['render_s']:.2f}, write {s['write_s']:.2f}, start+imports+exit {s['start_imports_exit_s']:.2f}; "
                  + ", ".join(f"{k} {v:.2f}" for k, v in s["imports_s"].items()))
    for key in ("sweep", "sweep_no_flip"):
        for side, s in doc.get(key, {}).items():
            print(f"{key:<18} {side:<5} {s['wall_s']['median']:.1f} s, {s['jobs_per_s']:.3f} jobs/s, "
                  f"{s['cpu_s_per_job']:.2f} CPU s a job")
    same = doc["same_results"]
    print(f"same files: {same['same_files']}; pixels differ in {same['pixels_differ'] or 'none'} (error PNGs "
          f"apart); metrics.json the same but for timings: {same.get('metrics_same_untimed')}")
    print(f"load average before {doc['load_before']}, after {doc['load_after']}; wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
