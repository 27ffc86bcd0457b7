"""Threads over image bands: the speed-up from 1 to 2 threads, per stage and for the frame.

Run from a checkout:  python benchmarks/threads.py [--runs N] [--wait-idle S]   (a few minutes on 2 cores)

The benchmark scenes of ``benchmarks/run.py`` (UV spheres of 360, 40k and 1M triangles filling
about 64% of a 512^2 and a 2048^2 frame, orthographic, the default light, the four modes flat,
Gouraud, Phong and slerp, no scores), each frame rendered by ``shade_mesh`` with 1 and with 2
threads, alternately (1, 2, 2, 1, 1, 2, ...: drift in the machine's load falls on both alike),
after two warm-up frames each; and the reference (the analytic sphere ray-cast on the same grid,
once per size: it does not depend on the mesh) the same way. Every figure is the median of ``--runs`` (at least 7) with min and max, and each
speed-up is a ratio of two medians measured in the same run, interleaved. How busy the machine
was is recorded for every scene: the load average before and after (``os.getloadavg()``, which
counts this benchmark's own threads too), and the cores other processes kept busy meanwhile (the
machine's busy time in /proc/stat less this process's CPU time): on a machine that other work
keeps busy, a second thread has no second core to run on.

It writes threads-<date>.json into ``--out`` (default benchmarks/results/; ``benchmarks/run.py``
runs it and keeps the document in its own results file) and prints the table docs/performance.md shows.

The process re-executes itself once with glibc told to keep freed memory (as benchmarks/run.py
does), so steady-state frames reuse warm pages instead of faulting in fresh ones.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
MALLOC_ENV = {"MALLOC_MMAP_THRESHOLD_": str(4 << 30), "MALLOC_TRIM_THRESHOLD_": str(64 << 30)}
if os.environ.get("MESHSHADE_BENCH_CHILD") != "1" and __name__ == "__main__":
    os.execve(sys.executable, [sys.executable, *sys.argv], dict(os.environ, MESHSHADE_BENCH_CHILD="1", **MALLOC_ENV))

sys.path.insert(0, str(ROOT))
import numpy as np  # noqa: E402

from assets_gen import Sphere  # noqa: E402
from meshshade.camera import frame_camera  # noqa: E402
from meshshade.geometry.mesh import Mesh  # noqa: E402
from meshshade.pipeline.frame import Clock, shade_mesh  # noqa: E402
from meshshade.pipeline.reference import render_reference  # noqa: E402
from meshshade.request import DEFAULT_LIGHT, unit_light  # noqa: E402
from readme import threads_table  # noqa: E402

MODES4 = ("flat", "gouraud", "phong", "slerp")
SCENES = {"360": 20, "40k": 202, "1M": 1002}          # UV-sphere facets: f (f - 2) triangles
SIZES = (512, 2048)
THREADS = (1, 2)
#: the stages reported, in frame order (``frame`` is the whole of ``shade_mesh``)
STAGES = ("rasterize", "runs", "edge-angles", "vertex-light", "face-light", *(f"shade:{m}" for m in MODES4),
          "frame", "reference")


def sphere_mesh(facets: int) -> Mesh:
    m = Sphere(1.0).tessellate(facets)
    mesh = Mesh(np.asarray(m.vertices), np.asarray(m.faces), np.asarray(m.vertex_normals))
    mesh.face_normals, mesh.edge_angles, mesh.closed  # per-mesh tables: once per mesh
    return mesh


def frame_times(mesh, cam, threads: int, reference: bool) -> dict:
    """One frame's stage times (s) and its total, and (``reference``) the reference's."""
    clock = Clock()
    t0 = time.perf_counter()
    out = shade_mesh(mesh, cam, DEFAULT_LIGHT, MODES4, clock=clock, threads=threads)
    total = time.perf_counter() - t0
    times = dict(clock.times)
    times.update({f"shade:{m}": v for m, v in out.mode_time_s.items()})
    times["frame"] = total
    out = None
    if reference:
        t0 = time.perf_counter()
        render_reference(Sphere(1.0), cam, np.asarray(unit_light(DEFAULT_LIGHT)), threads=threads)
        times["reference"] = time.perf_counter() - t0
    return times


def _cpu_jiffies() -> tuple[int, int]:
    """(busy, total) jiffies of the whole machine, from /proc/stat."""
    with open("/proc/stat") as fh:
        v = [int(x) for x in fh.readline().split()[1:]]
    return sum(v) - v[3] - v[4], sum(v)


def others_busy(since: tuple, cpu0: float, wall0: float) -> float | None:
    """Cores kept busy by other processes on average since ``since`` (``_cpu_jiffies()``), ``cpu0``
    (``time.process_time()``) and ``wall0`` (``time.perf_counter()``): the machine's busy time
    less this process's own CPU time, over the wall time. None where /proc/stat cannot be read."""
    try:
        busy, _ = _cpu_jiffies()
    except OSError:
        return None
    hz = os.sysconf("SC_CLK_TCK")
    wall = time.perf_counter() - wall0
    return max(0.0, ((busy - since[0]) / hz - (time.process_time() - cpu0)) / wall) if wall > 0 else None


def wait_idle(limit_s: float, busy: float = 0.15) -> float:
    """Wait, up to ``limit_s`` seconds, until other processes have kept less than ``busy`` of a
    core busy for 5 seconds (this machine is shared); returns the seconds waited."""
    t0 = time.perf_counter()
    quiet = 0
    while quiet < 5 and time.perf_counter() - t0 < limit_s:
        a = _cpu_jiffies()
        time.sleep(1.0)
        b = _cpu_jiffies()
        used = (b[0] - a[0]) / os.sysconf("SC_CLK_TCK")           # this process is asleep meanwhile
        quiet = quiet + 1 if used < busy else 0
    return time.perf_counter() - t0


def stats(samples) -> dict:
    a = np.asarray(samples) * 1e3
    return {"median_ms": float(np.median(a)), "min_ms": float(a.min()), "max_ms": float(a.max()), "runs": len(a)}


def bench_scene(mesh, cam, runs: int, reference: bool) -> dict:
    samples: dict[int, dict[str, list]] = {t: {} for t in THREADS}
    for t in THREADS:                                   # warm-up: pools started, pages touched
        for _ in range(2):
            frame_times(mesh, cam, t, reference)
    load_before = os.getloadavg()
    since, cpu0, wall0 = _cpu_jiffies(), time.process_time(), time.perf_counter()
    for i in range(runs):
        for t in (THREADS if i % 2 == 0 else THREADS[::-1]):
            for k, v in frame_times(mesh, cam, t, reference).items():
                samples[t].setdefault(k, []).append(v)
    out = {"load_before": list(load_before), "load_after": list(os.getloadavg()),
           "others_busy_cores": others_busy(since, cpu0, wall0), "stages": {}}
    for k in STAGES:
        if k not in samples[1]:
            continue
        one, two = stats(samples[1][k]), stats(samples[2][k])
        out["stages"][k] = {"1": one, "2": two,
                            "speedup": one["median_ms"] / two["median_ms"] if two["median_ms"] > 0 else None}
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=9, help="timed runs per figure and thread count (>= 7)")
    ap.add_argument("--scenes", default=",".join(SCENES), help="comma-separated subset of " + ", ".join(SCENES))
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)), help="comma-separated image sizes")
    ap.add_argument("--wait-idle", type=float, default=0.0, metavar="S",
                    help="before each scene, wait up to S seconds for other processes to leave the cores")
    ap.add_argument("--out", type=Path, default=HERE / "results", help="directory of the results file")
    args = ap.parse_args()
    if args.runs < 7:
        ap.error("--runs must be at least 7")
    t_start = time.perf_counter()
    results = {}
    cast: set[int] = set()
    for name in args.scenes.split(","):
        mesh = sphere_mesh(SCENES[name])
        for size in map(int, args.sizes.split(",")):
            cam = frame_camera(np.zeros(3), 1.0, (size, size))
            tag = f"{name} @ {size}²"
            waited = wait_idle(args.wait_idle) if args.wait_idle > 0 else 0.0
            # the reference is the analytic sphere whatever the mesh: cast once per size
            results[tag] = bench_scene(mesh, cam, args.runs, reference=size not in cast)
            results[tag]["waited_for_idle_s"] = waited
            cast.add(size)
            st = results[tag]["stages"]["frame"]
            print(f"{tag}: frame {st['1']['median_ms']:.1f} -> {st['2']['median_ms']:.1f} ms (x{st['speedup']:.2f}), "
                  f"other processes {results[tag]['others_busy_cores'] or 0:.2f} cores", flush=True)
    doc = {"date": _dt.date.today().isoformat(),
           "machine": {"cpus": os.cpu_count(), "affinity": len(os.sched_getaffinity(0)),
                       "processor": platform.processor() or platform.machine(), "python": platform.python_version(),
                       "numpy": np.__version__},
           "runs": args.runs, "modes": list(MODES4), "threads": list(THREADS), "scenes": results,
           "wall_s": time.perf_counter() - t_start}
    out = args.out / f"threads-{doc['date']}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=1))
    print(threads_table(results))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
