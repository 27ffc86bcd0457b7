"""meshshade benchmark suite: our renderer beside VTK, every shading pass against
its floors, and what accuracy costs.

Run from a checkout:  python benchmarks/run.py   (about 8 minutes on 2 cores)

It writes benchmarks/results/<date>.json and prints a table. The file also holds, under
``threads`` and ``quickstart``, the documents of its two companions, each run in a process
of its own with this run's ``--runs``: ``benchmarks/threads.py`` (every stage's speed-up
from 1 to 2 threads) and ``benchmarks/quickstart.py`` (the quickstart's wall time in 5 fresh
processes with its breakdown, and the README's sweep in jobs per second, both against the
commit before issue 22, ``BASE``); ``--skip-companions`` leaves them out. Every figure is
the median of at least 7 runs after warm-up, with min and max. Nothing is
asserted: the benchmark reports, and marks each target as met or missed.

Each pass is measured against two floors: the plain floor (one dense N . L pass
over an (H, W, 3) buffer, the same for every mode) and its own mode floor (the
mode's formula once per covered pixel, from inputs gathered beforehand from the
scene's G-buffer; ``mode_floor``), whose values are checked against the pass's image.
Most of the run time is the spherical mode's pass and floor at 2048^2 (seconds each).

The process re-executes itself once with glibc told to keep freed memory
(MALLOC_MMAP_THRESHOLD_, MALLOC_TRIM_THRESHOLD_), so steady-state frames reuse
warm pages instead of faulting in fresh ones (docs/performance.md: "keep buffers
alive across frames"); VTK runs in the same process under the same setting.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
MALLOC_ENV = {"MALLOC_MMAP_THRESHOLD_": str(4 << 30), "MALLOC_TRIM_THRESHOLD_": str(64 << 30)}
if os.environ.get("MESHSHADE_BENCH_CHILD") != "1" and __name__ == "__main__":
    env = dict(os.environ, MESHSHADE_BENCH_CHILD="1", **MALLOC_ENV)
    env.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    os.execve(sys.executable, [sys.executable, *sys.argv], env)

sys.path.insert(0, str(ROOT))
import numpy as np  # noqa: E402

from assets_gen import Sphere  # noqa: E402
from meshshade.camera import frame_camera  # noqa: E402
from meshshade.geometry.mesh import Mesh  # noqa: E402
from meshshade.studies.crosscheck import VTKScene  # noqa: E402
from meshshade.geometry.refine import SURFACES  # noqa: E402
from meshshade.request import DEFAULT_LIGHT, RenderRequest, unit_light  # noqa: E402
from meshshade.pipeline.frame import Clock as _Clock, shade_mesh  # noqa: E402
from meshshade.pipeline.render import render  # noqa: E402
from meshshade.shading.fast_phong import taylor_coefficients  # noqa: E402
from meshshade.shading.pn_normals import pn_mid_normals  # noqa: E402
from meshshade.shading.registry import ShadeContext  # noqa: E402
from meshshade.studies.sweeps.provenance import cpu_model  # noqa: E402
from meshshade.shading.slerp import scanline_parameters  # noqa: E402
from meshshade.shading.spherical import SPHERICAL_MAX_ITERATIONS, SPHERICAL_TOLERANCE  # noqa: E402

MODES4 = ("flat", "gouraud", "phong", "slerp")
SCENES = {"360": 20, "40k": 202, "1M": 1002}          # UV-sphere facets: f (f - 2) triangles
BIG = 2238                                             # 5 004 168 triangles: the memory bound
SIZES = (512, 2048)
BASE = "4c0dea0"                 # the commit before issue 22: the quickstart's and sweep's "before"


def spread(st: dict) -> str:
    """A timing as 'median ms (min-max)', from ``stats``."""
    return f"{st['median_ms']:.1f} ms ({st['min_ms']:.1f}-{st['max_ms']:.1f})"


def stats(samples) -> dict:
    a = np.asarray(samples) * 1e3
    return {"median_ms": float(np.median(a)), "min_ms": float(a.min()), "max_ms": float(a.max()), "runs": len(a)}


def timed(fn, runs: int, warmup: int = 2) -> dict:
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return stats(out)


def sphere_mesh(facets: int) -> Mesh:
    m = Sphere(1.0).tessellate(facets)
    mesh = Mesh(np.asarray(m.vertices), np.asarray(m.faces), np.asarray(m.vertex_normals))
    mesh.face_normals, mesh.edge_angles, mesh.closed  # per-mesh tables: once per mesh
    return mesh


# ---------------------------------------------------------------- ours
def our_frame(mesh, cam, modes):
    clock = _Clock()
    out = shade_mesh(mesh, cam, DEFAULT_LIGHT, modes, clock=clock)
    return out, clock.times


def bench_ours(mesh, cam, modes, runs):
    per_stage: dict[str, list] = {}
    totals = []
    our_frame(mesh, cam, modes)
    our_frame(mesh, cam, modes)
    for _ in range(runs):
        # the previous frame's result (G-buffer, runs, images) is released before the next
        # frame, as VTK's four images are between its timed calls (``bench_vtk``) and every
        # other timing here (``timed``) does; held alive, it made the next frame ~10% slower
        # at 40k triangles and 512^2 (its memory is not reused while it is alive)
        out = None
        t0 = time.perf_counter()
        out, times = our_frame(mesh, cam, modes)
        totals.append(time.perf_counter() - t0)
        for k, v in times.items():
            per_stage.setdefault(k, []).append(v)
        for m, v in out.mode_time_s.items():
            per_stage.setdefault(f"shade:{m}", []).append(v)
    return {"total": stats(totals), "stages": {k: stats(v) for k, v in per_stage.items()},
            "covered_pixels": int(out.gbuffer.pixel.size)}, out


def floor_pass(size, runs):
    """One NumPy pass over a dense (H, W, 3) normal buffer: dot product and normalisation."""
    rng = np.random.default_rng(0)
    n = rng.normal(size=(size, size, 3))
    light = np.asarray(DEFAULT_LIGHT)

    def once():
        d = n @ light
        s = np.sqrt(np.einsum("ijk,ijk->ij", n, n))
        return np.maximum(d / s, 0.0)

    return timed(once, runs)


# ---------------------------------------------------------------- per-mode floors
# A mode's floor is its formula evaluated once per covered pixel, from inputs gathered
# beforehand (untimed) from the scene's real G-buffer: no raster, run or chunk bookkeeping,
# no fallbacks, each pixel the fewest NumPy operations (docs/performance.md lists them).
# Each floor runs over consecutive slices of ``GBuffer.pixel_chunk`` pixels, the size the
# passes' own chunks have, so its temporaries stay in L2 as theirs do: over all pixels at
# once its dozens of (n,) temporaries spill to memory at 2048^2 (the slerp floor took 1.3x,
# the Phong floor 1.7x as long at 40k triangles), and the floor would flatter the passes.
# The floors are written for what the benchmark renders: orthographic views of closed
# meshes whose back faces are culled, so no normal is flipped.

#: Every registered mode, in the registry's order (what ``"all"`` renders).
ALL_MODES = RenderRequest(modes="all").modes
#: sinc's argument is floored here: sin(x) / x is exactly 1 at x = 1e-300, so sinc(0) = 1
#: and t sinc(t theta) / sinc(theta) = t at theta = 0 (the lerp), with no branch.
TINY = 1e-300


def _lerp3(table, c, w, sl):
    """sum_k w_k table[c_k] over the three corners of pixels ``sl``: 3 gathers, 3 products,
    2 sums. ``table`` (V,) per vertex; c, w (3, n) corner ids and weights."""
    out = table.take(c[0][sl])
    out *= w[0][sl]
    for k in (1, 2):
        t = table.take(c[k][sl])
        t *= w[k][sl]
        out += t
    return out


def _dot3(p, r):
    """p . r of vectors given as three (m,) components: 3 products, 2 sums."""
    d = p[0] * r[0]
    for a in (1, 2):
        t = p[a] * r[a]
        d += t
    return d


def _lit(components, light, out):
    """max(0, N . L / |N|) into ``out``, from N's components as they come (an iterable of
    three (m,) arrays, each consumed in place): N . L and |N|^2 (6 products, 4 sums), a
    square root, a division and the clip."""
    d = s2 = None
    for a, x in enumerate(components):
        if a == 0:
            d = x * light[0]
            s2 = np.multiply(x, x, out=x)
        else:
            t = x * light[a]
            d += t
            x *= x
            s2 += x
    np.sqrt(s2, out=s2)
    d /= s2
    return np.maximum(d, 0.0, out=out)


def _sinc_weight(t, theta, inv_sinc):
    """t sinc(t theta) / sinc(theta), the weight of the slerp's end at t = 1 (the sinc form
    of NUMERICS.md, exactly the lerp's t at theta = 0): 11 operations. sin is taken as
    2 tan(x/2) / (1 + tan^2(x/2)): NumPy's float64 tan costs 1.1 ns here, its sin 9.7 ns."""
    x = t * theta
    np.maximum(x, TINY, out=x)
    h = x * 0.5
    np.tan(h, out=h)
    r = h * h
    r += 1.0
    r *= x
    h *= 2.0
    h /= r                                            # sinc(x) = sin(x) / x
    h *= t
    h *= inv_sinc
    return h


def _slerp_weights(t, theta, inv_sinc):
    """(c0, c1) of the slerp c0 P + c1 R in the sinc form (NUMERICS.md): 23 operations."""
    return _sinc_weight(1.0 - t, theta, inv_sinc), _sinc_weight(t, theta, inv_sinc)


def _floor_flat(g, mesh, light):
    """One gather of the face's intensity max(0, N_f . L) (a per-face table, untimed)."""
    face = g.face
    table = np.maximum(g.face_sign * (mesh.face_normals @ light), 0.0)

    def kernel(sl, out):
        table.take(face[sl], out=out, mode="clip")
    return kernel


def _floor_gouraud(g, mesh, light, signed: bool = False):
    """Three gathers of the vertex intensities (clipped at the vertex, or with ``signed``
    not), weighted by the barycentrics, summed, clipped: 9 operations."""
    vl = mesh.vertex_normals @ light
    table = vl if signed else np.maximum(vl, 0.0)
    c, w = g.corners, g.weights

    def kernel(sl, out):
        np.maximum(_lerp3(table, c, w, sl), 0.0, out=out)
    return kernel


def _floor_phong(g, mesh, light):
    """Three gathers of the vertex normals (three components each: 9 gathers), weighted and
    summed (9 products, 6 sums), then normalised and dotted with L (``_lit``): 37 operations."""
    vn, c, w = mesh.vertex_normals_t, g.corners, g.weights

    def kernel(sl, out):
        _lit((_lerp3(vn[a], c, w, sl) for a in range(3)), light, out)
    return kernel


def _floor_slerp(g, mesh, light):
    """Two edge slerps and a span slerp per pixel in the robust form (NUMERICS.md: Kahan's
    angle, the sinc weights), from the per-pixel scanline parameters u, v, s and edge ends
    (``scanline_parameters``, untimed). Per pixel: each edge's angle and 1 / sinc from the
    per-mesh pair tables (4 gathers), the edge weights (46), the two edge normals (12
    gathers, 18 operations), P . L and R . L (10), |P - R|^2 and |P + R|^2 (16), the span
    angle, sin and 1 / sinc (10), the span weights (23), the intensity and clip (4): 143
    operations, 16 of them gathers, 6 tan, 1 arctan2 and 2 square roots."""
    ends, u, v, s = scanline_parameters(g)
    vT, vB, vA, vC = (np.ascontiguousarray(e) for e in ends)
    face, ft = g.face, g.faces_t
    n_faces = ft.shape[1]

    def pair_row(a, b):
        # each edge's row in the per-mesh (3, F) pair tables: that of the corner opposite it
        idx = np.zeros(face.size, dtype=np.intp)
        for k in range(3):
            vk = ft[k][face]
            opposite = (vk != a) & (vk != b)
            idx[opposite] = k * n_faces + face[opposite]
        return idx

    i_long, i_short = pair_row(vT, vB), pair_row(vA, vC)
    angle = np.ascontiguousarray(mesh.edge_tables_for(g.runs.face).angle.ravel())
    x = np.maximum(angle, TINY)
    inv_sinc = x / np.sin(x)                          # per mesh, as the pass's inv_sin table
    vn = mesh.vertex_normals_t

    def kernel(sl, out):
        il, ish = i_long[sl], i_short[sl]
        a0, a1 = _slerp_weights(u[sl], angle.take(il), inv_sinc.take(il))
        b0, b1 = _slerp_weights(v[sl], angle.take(ish), inv_sinc.take(ish))
        for a in range(3):
            P = vn[a].take(vT[sl])
            P *= a0
            t = vn[a].take(vB[sl])
            t *= a1
            P += t                                    # the long edge's slerp
            R = vn[a].take(vA[sl])
            R *= b0
            t = vn[a].take(vC[sl])
            t *= b1
            R += t                                    # the short edge's
            if a == 0:
                pl, rl = P * light[0], R * light[0]
                d2 = P - R
                d2 *= d2
                s2 = np.add(P, R, out=P)
                s2 *= s2
            else:
                t = P * light[a]
                pl += t
                t = R * light[a]
                rl += t
                t = P - R
                t *= t
                d2 += t
                P += R
                P *= P
                s2 += P
        np.sqrt(d2, out=d2)
        np.sqrt(s2, out=s2)
        theta = np.arctan2(d2, s2)
        theta *= 2.0                                  # Kahan's 2 atan2(|P - R|, |P + R|)
        d2 *= s2
        d2 *= 0.5                                     # sin theta = |P - R| |P + R| / 2 for unit P, R
        np.maximum(d2, TINY, out=d2)
        isinc = np.maximum(theta, TINY)
        isinc /= d2                                   # 1 / sinc(theta)
        c0, c1 = _slerp_weights(s[sl], theta, isinc)
        c0 *= pl
        c1 *= rl
        c0 += c1                                      # (c0 P + c1 R) . L
        np.maximum(c0, 0.0, out=out)
    return kernel


def _drawn_faces(g):
    """The faces drawn (m,) and each covered pixel's row among them (n,) intp."""
    ids, row = np.unique(g.face, return_inverse=True)
    return ids, np.ascontiguousarray(row, dtype=np.intp)


def _floor_pn(g, mesh, light):
    """The PN quadratic field from 3 vertex normals and the face's 3 mid-normals (per mesh;
    computed here, untimed, for the faces drawn): 18 gathers, 6 weight products, 18
    products and 15 sums, then normalised and dotted with L (``_lit``): 70 operations."""
    ids, row = _drawn_faces(g)
    ft = g.faces_t
    cid = np.stack([ft[k][ids] for k in range(3)])
    mid, _ = pn_mid_normals(np.take(mesh.vertices, cid, axis=0), np.take(mesh.vertex_normals, cid, axis=0))
    mid = [[np.ascontiguousarray(mid[e][:, a]) for a in range(3)] for e in range(3)]   # [edge][axis] (m,)
    vn, c, w = mesh.vertex_normals_t, g.corners, g.weights

    def kernel(sl, out):
        w0, w1, w2 = w[0][sl], w[1][sl], w[2][sl]
        ww = (w0 * w0, w1 * w1, w2 * w2, w0 * w1, w1 * w2, w2 * w0)
        cs, rs = [ck[sl] for ck in c], row[sl]

        def components():
            for a in range(3):
                x = vn[a].take(cs[0])
                x *= ww[0]
                for k in (1, 2):
                    t = vn[a].take(cs[k])
                    t *= ww[k]
                    x += t
                for e in range(3):
                    t = mid[e][a].take(rs)
                    t *= ww[3 + e]
                    x += t
                yield x
        _lit(components(), light, out)
    return kernel


def _floor_fast_phong(g, mesh, light, at: str):
    """Bishop & Weimer's quadratic T5 x^2 + T4 x y + T3 y^2 + T2 x + T1 y + T0 from the
    face's six coefficients (per-face set-up, ``taylor_coefficients``, untimed): 8 gathers
    (T0..T5 and the expansion point), 2 differences for x, y, 5 products and 5 sums in
    the pass's association, and the clip: 21 operations."""
    ids, row = _drawn_faces(g)
    T, px, py, _ = taylor_coefficients(g, ShadeContext(light=light, mesh=mesh), ids, at)
    T = [np.ascontiguousarray(t) for t in T]
    xc, yc = g.cols + 0.5, g.rows + 0.5

    def kernel(sl, out):
        rs = row[sl]
        x = px.take(rs)
        np.subtract(xc[sl], x, out=x)
        y = py.take(rs)
        np.subtract(yc[sl], y, out=y)
        # (T5 x + (T4 y + T2)) x + (T3 y + T1) y + T0, associated as the pass's
        # ``run_differences``: on sub-pixel faces the terms are large and cancel
        lin = T[4].take(rs)
        lin *= y
        lin += T[2].take(rs)
        i = T[5].take(rs)
        i *= x
        i += lin
        i *= x
        t = T[3].take(rs)
        t *= y
        t += T[1].take(rs)
        t *= y
        i += t
        i += T[0].take(rs)
        np.maximum(i, 0.0, out=out)
    return kernel


def _normalise3(q):
    """q / |q| in place, for three (m,) components: 9 operations."""
    s = np.sqrt(_dot3(q, q))
    for x in q:
        x /= s
    return q


def _spherical_step(q, nk, w):
    """One step q <- exp_q(sum_k w_k log_q(n_k)) of Buss & Fillmore's fixed point, for
    three (m,) components of q, the corner normals nk[k][axis] and weights w[k]; the angle
    of each log by atan2(|q x n_k|, q . n_k) (NUMERICS.md), |q x n_k| being the length of
    n_k's tangent part: 78 operations for the three logs, 35 for the exponential and the
    renormalisation (113, with 3 arctan2, 1 tan and 5 square roots). Returns the new q and
    |step|."""
    step = None
    for k in range(3):
        d = _dot3(nk[k], q)
        perp = [nk[k][a] - d * q[a] for a in range(3)]          # tangent part of n_k at q
        length = np.sqrt(_dot3(perp, perp))
        theta = np.arctan2(length, d)
        np.maximum(length, TINY, out=length)
        theta *= w[k]
        theta /= length
        if step is None:
            step = [p * theta for p in perp]
        else:
            for a in range(3):
                perp[a] *= theta
                step[a] += perp[a]
    length = np.sqrt(_dot3(step, step))
    sin = length * 0.5
    np.tan(sin, out=sin)
    cos = sin * sin
    cos += 1.0
    np.divide(1.0, cos, out=cos)
    sin *= cos
    sin *= 2.0                                        # sin |step| = 2 t / (1 + t^2), t = tan(|step| / 2)
    cos *= 2.0
    cos -= 1.0                                        # cos |step|
    sin /= np.maximum(length, TINY)
    q = [cos * q[a] + sin * step[a] for a in range(3)]
    return _normalise3(q), length


def _floor_spherical(g, mesh, light):
    """The spherical average (Buss & Fillmore) from the normalised lerp (9 gathers, 15
    operations for the lerp, 9 to normalise it), each pixel stepped exactly as often as it
    needs (``_spherical_step``, and 3 copies to write the still-iterating prefix back) to the
    pass's tolerance, then dotted with L and clipped (6). How often each pixel needs is
    found beforehand (untimed) by the same iteration, and the pixels of each slice are
    sorted by it, so the pixels still iterating are always a prefix of the slice: no
    compaction. Returns the kernel and the permutation of the covered pixels it uses."""
    vn, c, w = mesh.vertex_normals_t, g.corners, g.weights
    n, chunk = g.face.size, g.pixel_chunk
    nk = [[vn[a].take(c[k]) for a in range(3)] for k in range(3)]
    q = _normalise3([_dot3((nk[0][a], nk[1][a], nk[2][a]), w) for a in range(3)])
    count = np.zeros(n, dtype=np.intp)
    active, wk = np.arange(n), list(w)
    for _ in range(SPHERICAL_MAX_ITERATIONS):
        if not active.size:
            break
        q, length = _spherical_step(q, nk, wk)
        count[active] += 1
        keep = ~(length < SPHERICAL_TOLERANCE)
        active, q, wk = active[keep], [x[keep] for x in q], [x[keep] for x in wk]
        nk = [[x[keep] for x in y] for y in nk]
    slices = [slice(a, min(a + chunk, n)) for a in range(0, n, chunk)]
    order = np.concatenate([sl.start + np.argsort(-count[sl], kind="stable") for sl in slices])
    cs, ws, count = c[:, order], w[:, order], count[order]
    schedule = {sl.start: [int(np.count_nonzero(count[sl] > j)) for j in range(int(count[sl].max()))]
                for sl in slices}

    def kernel(sl, out):
        cc, wc = [x[sl] for x in cs], [x[sl] for x in ws]
        nk = [[vn[a].take(cc[k]) for a in range(3)] for k in range(3)]
        q = [_dot3((nk[0][a], nk[1][a], nk[2][a]), wc) for a in range(3)]      # the lerp
        q = _normalise3(q)
        for m in schedule[sl.start]:                  # the first m pixels are still iterating
            qm, _ = _spherical_step([x[:m] for x in q], [[x[:m] for x in y] for y in nk], [x[:m] for x in wc])
            for a in range(3):
                q[a][:m] = qm[a]
        np.maximum(_dot3(q, light), 0.0, out=out)
    return kernel, order


def mode_floor(mode: str, g, mesh, light):
    """The floor of ``mode`` on the G-buffer ``g``: a function of no arguments returning the
    (n,) values it computes, and None or the permutation of the covered pixels they come
    in. Its inputs are gathered here, untimed."""
    if not g.all_front or g.perspective:
        raise ValueError("the per-mode floors are written for orthographic views of front faces")
    light = [float(x) for x in light]
    order = None
    if mode == "flat":
        kernel = _floor_flat(g, mesh, np.asarray(light))
    elif mode in ("gouraud", "gouraud-signed", "phong-unnormalized"):
        # phong-unnormalized's max(0, N_lerp . L) is the signed form, by linearity
        kernel = _floor_gouraud(g, mesh, np.asarray(light), signed=mode != "gouraud")
    elif mode == "phong":
        kernel = _floor_phong(g, mesh, light)
    elif mode == "slerp":
        kernel = _floor_slerp(g, mesh, light)
    elif mode == "pn-normals":
        kernel = _floor_pn(g, mesh, light)
    elif mode in ("fast-phong", "fast-phong-vertex"):
        kernel = _floor_fast_phong(g, mesh, np.asarray(light), "centroid" if mode == "fast-phong" else "vertex")
    elif mode == "spherical":
        kernel, order = _floor_spherical(g, mesh, light)
    else:
        raise KeyError(f"no floor is written for mode {mode!r}; add one to benchmarks/run.py")
    n, chunk = g.face.size, g.pixel_chunk

    def run():
        out = np.empty(n)
        for a in range(0, n, chunk):
            kernel(slice(a, min(a + chunk, n)), out[a:a + chunk])
        return out
    return run, order


def bench_mode_floors(mesh, cam, gbuf, runs) -> dict:
    """Every registered mode's pass against its floor, on the scene of ``gbuf``.

    The pass is timed as the pipeline times it (``ShadedMesh.mode_time_s``) in a frame of its
    own mode, and the floor right after it, alternately, ``runs`` times each after warm-up,
    so both see the same state of a noisy machine. The floor's values are checked against
    the pass's image on the covered pixels: the largest |difference| over all of them, and
    over those not drawn by thin faces (``GBuffer.thin_pixels``, which the run-based passes
    recompute per pixel; fast-phong gives them Phong's value, not its polynomial's).
    """
    light = np.asarray(unit_light(DEFAULT_LIGHT))
    pixel = gbuf.pixel
    regular = np.ones(pixel.size, dtype=bool)
    regular[gbuf.thin_pixels] = False
    res = {"covered_pixels": int(pixel.size), "thin_pixels": int(pixel.size - regular.sum()), "modes": {}}
    values = None
    for m in ALL_MODES:
        floor, order = mode_floor(m, gbuf, mesh, light)
        warmup = 1 if m == "spherical" else 2             # seconds per frame at 2048^2
        passes, floors, frame = [], [], None
        for i in range(warmup + runs):
            frame = None
            frame = shade_mesh(mesh, cam, DEFAULT_LIGHT, (m,))
            t0 = time.perf_counter()
            values = floor()
            t = time.perf_counter() - t0
            if i >= warmup:
                passes.append(frame.mode_time_s[m])
                floors.append(t)
        if not np.array_equal(frame.gbuffer.pixel, pixel):
            raise RuntimeError(f"{m}: the frame covers other pixels than the G-buffer the floor was built from")
        ref = frame.modes[m].image.reshape(-1)[pixel]
        keep = regular
        if order is not None:
            ref, keep = ref[order], regular[order]
        diff = np.abs(values - ref)
        res["modes"][m] = {"pass": stats(passes), "floor": stats(floors),
                           "max_abs_diff": float(diff.max(initial=0.0)),
                           "max_abs_diff_regular": float(diff[keep].max(initial=0.0))}
        frame = None
    # writing one mode's values into its (H, W) image (``GBuffer.scatter``, what every pass
    # ends with; the coverage mask it uses is built once per frame, not counted here)
    res["image_write"] = timed(lambda: gbuf.scatter(values), runs)
    return res


# ---------------------------------------------------------------- VTK
def bench_vtk(vtk: VTKScene, runs):
    four = timed(lambda: [vtk.render(i) for i in ("flat", "phong", "phong", "phong")], runs)
    phong = timed(lambda: vtk.render("phong"), runs)
    return four, phong


# ---------------------------------------------------------------- fresh-process figures
CHILD = r"""
import json, sys, time
sys.path.insert(0, {root!r})
import numpy as np
t0 = time.perf_counter()
from meshshade.camera import frame_camera
from meshshade.geometry.mesh import Mesh
from meshshade.request import DEFAULT_LIGHT
from meshshade.pipeline.frame import shade_mesh
t_import = time.perf_counter() - t0
z = np.load({mesh!r})
mesh = Mesh(z["vertices"], z["faces"], z["normals"])
del z
hwm = lambda: int([l for l in open("/proc/self/status") if l.startswith("VmHWM:")][0].split()[1]) / 1024
mesh_rss = hwm()
cam = frame_camera(np.zeros(3), 1.0, ({size}, {size}))
modes = ("flat", "gouraud", "phong", "slerp")
t0 = time.perf_counter(); shade_mesh(mesh, cam, DEFAULT_LIGHT, modes); cold = time.perf_counter() - t0
steady = []
for _ in range({steady}):
    t0 = time.perf_counter(); shade_mesh(mesh, cam, DEFAULT_LIGHT, modes); steady.append(time.perf_counter() - t0)
# VmHWM, not ru_maxrss: ru_maxrss survives fork+exec from the (large) parent
print(json.dumps({{"import_ms": t_import * 1e3, "cold_ms": cold * 1e3,
                  "steady_ms": float(np.median(steady)) * 1e3 if steady else None,
                  "peak_rss_mb": hwm(), "mesh_rss_mb": mesh_rss}}))
"""


def mesh_file(mesh, facets: int) -> str:
    """The mesh as an .npz in the temp directory, so fresh processes load it in a fraction
    of a second instead of tessellating it again (the trimesh build is not part of a frame)."""
    path = Path(tempfile.gettempdir()) / f"meshshade-bench-sphere-{facets}.npz"
    np.savez(path, vertices=mesh.vertices, faces=mesh.faces, normals=mesh.vertex_normals)
    return str(path)


def one_fresh_process(mesh_path: str, size: int, steady: int) -> dict:
    # a user's process: the default allocator (no MALLOC_* settings), so RSS and the
    # cold frame are what they would see
    env = {k: v for k, v in os.environ.items() if k not in MALLOC_ENV}
    code = CHILD.format(root=str(ROOT), mesh=mesh_path, size=size, steady=steady)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
    if out.returncode:
        return {"error": out.stderr.strip().splitlines()[-1] if out.stderr else "failed"}
    return json.loads(out.stdout)


def fresh_process(mesh_path: str, size: int, runs: int) -> dict:
    """Cold first frame, steady frames and peak RSS, each the median over ``runs`` fresh
    processes (a single cold frame is one sample, at the mercy of the other core)."""
    got = [one_fresh_process(mesh_path, size, steady=3) for _ in range(runs)]
    ok = [g for g in got if "error" not in g]
    if not ok:
        return got[0]
    out = {k: float(np.median([g[k] for g in ok])) for k in ("import_ms", "cold_ms", "steady_ms", "peak_rss_mb",
                                                           "mesh_rss_mb")}
    out["cold_ratio_min_max"] = [min(g["cold_ms"] / g["steady_ms"] for g in ok),
                                 max(g["cold_ms"] / g["steady_ms"] for g in ok)]
    out["processes"] = len(ok)
    return out


def big_mesh() -> dict:
    """Peak RSS of one 4-mode frame of a 5M-triangle sphere at 2048^2 in a fresh process
    (a memory figure, so one process; its frame time is a single cold sample)."""
    from assets_gen import Sphere

    # cached across runs (the build takes seconds), keyed by the tessellation code
    tag = hashlib.sha256((ROOT / "assets_gen" / "surfaces.py").read_bytes()).hexdigest()[:12]
    path = Path(tempfile.gettempdir()) / f"meshshade-bench-sphere-{BIG}-{tag}.npz"
    if not path.exists():
        m = Sphere(1.0).tessellate(BIG)
        np.savez(path, vertices=np.asarray(m.vertices), faces=np.asarray(m.faces),
                 normals=np.asarray(m.vertex_normals))
        del m
    out = one_fresh_process(str(path), 2048, steady=0)
    out.update(triangles=BIG * (BIG - 2), size=[2048, 2048])
    return out


def wall(cmd, runs):
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run(cmd, capture_output=True, timeout=300, check=True, cwd="/tmp")
        ts.append(time.perf_counter() - t0)
    return stats(ts)


def cli() -> list[str]:
    exe = Path(sys.executable).with_name("meshshade")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "meshshade"]


# ---------------------------------------------------------------- accuracy against cost
def accuracy_cost(runs):
    """Surface PSNR and standalone time of every registered mode (the registry's "all") on
    the sphere at 512^2, 8 to 128 facets."""
    rows = []
    every = RenderRequest(modes="all").modes
    for facets in (8, 16, 32, 64, 128):
        res = render(RenderRequest(shape="sphere", facets=facets, size=(512, 512), modes=every))
        mesh = sphere_mesh(facets)
        cam = frame_camera(np.zeros(3), 1.0, (512, 512))
        for m in every:
            t = timed(lambda: shade_mesh(mesh, cam, DEFAULT_LIGHT, (m,)), runs, warmup=1)
            rows.append({"mode": m, "facets": facets, "standalone_ms": t["median_ms"],
                         "psnr_surface": res.scores[m].psnr_surface})
    return rows


def refinement_cost(runs):
    """What the curved-surface refinement (request.surface) buys and costs: full-frame and
    surface PSNR of Phong, and the median time of the refine stage and of the whole render,
    on the sphere at 512^2, 8 and 16 facets, for every surface at its default level."""
    rows = []
    for facets in (8, 16):
        for surface in SURFACES:
            req = RenderRequest(shape="sphere", facets=facets, size=(512, 512), modes=("phong",), surface=surface)
            res = render(req)
            refine, total = [], []
            for _ in range(runs):
                r = render(req)
                refine.append(r.time_s.get("refine", 0.0))
                total.append(r.time_s["total"])
            rows.append({"surface": surface, "facets": facets, "level": req.surface_level,
                         "drawn_triangles": int(len(res.shaded_mesh.faces)),
                         "psnr": res.scores["phong"].psnr, "psnr_surface": res.scores["phong"].psnr_surface,
                         "refine_ms": stats(refine)["median_ms"], "total_ms": stats(total)["median_ms"]})
    return rows


def growth_exponent(mesh, runs):
    sizes = (256, 512, 1024, 2048)
    times = []
    for s in sizes:
        cam = frame_camera(np.zeros(3), 1.0, (s, s))
        times.append(timed(lambda: shade_mesh(mesh, cam, DEFAULT_LIGHT, MODES4), runs)["median_ms"])
    k = float(np.polyfit(np.log([s * s for s in sizes]), np.log(times), 1)[0])
    return {"sizes": list(sizes), "median_ms": times, "exponent": k}


# ---------------------------------------------------------------- main
def machine() -> dict:
    import vtk

    return {"cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "vtk": vtk.vtkVersion.GetVTKVersion(), "platform": platform.platform(),
            "env": {k: os.environ.get(k) for k in (*MALLOC_ENV, "OPENBLAS_CORETYPE", "VTK_DEFAULT_OPENGL_WINDOW")}}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7, help="timed runs per figure (>= 7)")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    ap.add_argument("--skip-companions", action="store_true",
                    help="leave out benchmarks/threads.py and benchmarks/quickstart.py")
    args = ap.parse_args()
    runs = max(7, args.runs)
    t_start = time.perf_counter()
    light = np.asarray(DEFAULT_LIGHT)
    results = {"date": _dt.date.today().isoformat(), "machine": machine(), "runs": runs, "scenes": []}
    for name, facets in SCENES.items():
        mesh = sphere_mesh(facets)
        for size in SIZES:
            cam = frame_camera(np.zeros(3), 1.0, (size, size))
            four, out = bench_ours(mesh, cam, MODES4, runs)
            phong, _ = bench_ours(mesh, cam, ("phong",), runs)
            vtk = VTKScene(mesh, cam, light)
            vtk_four, vtk_phong = bench_vtk(vtk, runs)
            img = vtk.render("phong")
            vtk.close()
            ours = np.clip(out.modes["phong"].image, 0, 1)
            cover = out.gbuffer.mask
            agree = float(np.mean(np.abs(img[cover] - ours[cover])))
            floor = floor_pass(size, runs)
            per_mode = bench_mode_floors(mesh, cam, out.gbuffer, runs)
            fresh = fresh_process(mesh_file(mesh, facets), size, runs)
            scene = {"scene": name, "triangles": int(len(mesh.faces)), "size": [size, size], "ours_4mode": four,
                     "ours_phong": phong, "vtk_4renders": vtk_four, "vtk_phong": vtk_phong, "floor": floor,
                     "mode_floors": per_mode, "fresh_process": fresh, "phong_vs_vtk_mean_abs": agree}
            r = scene["ratios"] = {
                "4mode_vs_vtk": four["total"]["median_ms"] / vtk_four["median_ms"],
                "phong_vs_vtk": phong["total"]["median_ms"] / vtk_phong["median_ms"],
            }
            for m in MODES4:
                r[f"{m}_pass_vs_floor"] = four["stages"][f"shade:{m}"]["median_ms"] / floor["median_ms"]
            for m, pm in per_mode["modes"].items():
                # the pass in a frame of its own mode, against its own floor and the plain one
                r[f"{m}_pass_vs_mode_floor"] = pm["pass"]["median_ms"] / pm["floor"]["median_ms"]
                r[f"{m}_standalone_pass_vs_floor"] = pm["pass"]["median_ms"] / floor["median_ms"]
            if "cold_ms" in fresh:
                r["cold_vs_steady"] = fresh["cold_ms"] / fresh["steady_ms"]
            results["scenes"].append(scene)
            print(f"{name:>4} tris @ {size}^2: ours 4-mode {spread(four['total'])}, "
                  f"VTK 4 renders {spread(vtk_four)} (ratio {r['4mode_vs_vtk']:.2f}); "
                  f"Phong {spread(phong['total'])} vs {spread(vtk_phong)} "
                  f"(ratio {r['phong_vs_vtk']:.2f}); |ours - VTK| {agree * 255:.2f}/255", flush=True)
            print("      pass / mode floor: " + ", ".join(
                f"{m} {r[f'{m}_pass_vs_mode_floor']:.2f}" for m in per_mode["modes"]), flush=True)
    results["big_mesh"] = big_mesh()
    results["growth"] = growth_exponent(sphere_mesh(SCENES["40k"]), runs)
    results["accuracy_cost"] = accuracy_cost(runs)
    results["refinement"] = refinement_cost(min(runs, 3))
    results["cli"] = {"help": wall([*cli(), "--help"], runs),
                      # a fresh directory: one that holds another source's results is refused
                      "render_sphere": wall([*cli(), "render", "sphere", "--out",
                                             str(Path(tempfile.mkdtemp(prefix="meshshade-bench-")) / "out")], 3)}
    if not args.skip_companions:
        results["threads"] = companion("threads.py", "--runs", str(runs), "--wait-idle", "120")
        results["quickstart"] = companion("quickstart.py", "--base", BASE, "--runs", "5", "--sweep-runs", "3")
    results["targets"] = evaluate_targets(results)
    results["wall_s"] = time.perf_counter() - t_start
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"{results['date']}.json"
    path.write_text(json.dumps(results, indent=2) + "\n")
    print_table(results)
    shown = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
    print(f"\nwrote {shown} in {results['wall_s']:.0f} s")


def companion(script: str, *args: str) -> dict:
    """Run the companion benchmark ``script`` in a process of its own, with the environment
    this process was started with (its own allocator setting, not this run's), and return
    the results document it writes."""
    env = {k: v for k, v in os.environ.items() if k not in MALLOC_ENV and k != "MESHSHADE_BENCH_CHILD"}
    with tempfile.TemporaryDirectory(prefix="meshshade-bench-") as tmp:
        subprocess.run([sys.executable, str(HERE / script), *args, "--out", tmp], check=True, env=env, cwd=ROOT)
        (path,) = Path(tmp).glob("*.json")
        return json.loads(path.read_text())


def evaluate_targets(res) -> list[dict]:
    rows = []

    def add(name, value, limit, stretch=None):
        rows.append({"target": name, "value": value, "limit": limit, "met": value <= limit,
                     "stretch": stretch, "stretch_met": (value <= stretch) if stretch is not None else None})

    for sc in res["scenes"]:
        tag = f"{sc['scene']} tris @ {sc['size'][0]}^2"
        r = sc["ratios"]
        # issue 22: both cores against VTK's llvmpipe (which renders on both)
        add(f"4-mode / VTK, {tag}", r["4mode_vs_vtk"], 0.5)
        add(f"Phong / VTK Phong, {tag}", r["phong_vs_vtk"], 1.0 if sc["size"][0] == 512 else 1.3, 1.0)
        # pass / plain floor is reported (docs/performance.md), no longer a target: each
        # pass's target is its own mode floor (issue 22's decision)
        for m in sc.get("mode_floors", {}).get("modes", {}):
            add(f"{m} pass / mode floor, {tag}", r[f"{m}_pass_vs_mode_floor"], 1.5)
        if "cold_vs_steady" in r:
            add(f"cold / steady, {tag}", r["cold_vs_steady"], 3.0)
        if sc["triangles"] >= 1_000_000 and sc["size"][0] == 2048 and "peak_rss_mb" in sc["fresh_process"]:
            add(f"peak RSS (GB), {tag}", sc["fresh_process"]["peak_rss_mb"] / 1024, 1.0)
        add(f"Phong vs VTK mean |diff| (/255), {tag}", sc["phong_vs_vtk_mean_abs"] * 255, 1.0)
    big = res.get("big_mesh", {})
    if "peak_rss_mb" in big:
        add(f"peak RSS (GB), {big['triangles'] / 1e6:.0f}M tris @ 2048^2", big["peak_rss_mb"] / 1024, 2.0)
    add("meshshade --help (s)", res["cli"]["help"]["median_ms"] / 1e3, 0.3)
    add("time growth exponent, 256^2..2048^2", res["growth"]["exponent"], 1.2, 1.1)
    qs = res.get("quickstart")
    if qs:
        # an installed package loads compiled bytecode ("cached"), as the README's quickstart has it
        add("quickstart wall time (s), installed (bytecode)", qs["quickstart_cached"]["this"]["wall_s"]["median"],
            1.5, 1.0)
        if "sweep" in qs:
            add(f"README sweep wall time, this / {qs['base']} (2x the throughput)",
                qs["sweep"]["this"]["wall_s"]["median"] / qs["sweep"]["base"]["wall_s"]["median"], 0.5)
    return rows


def print_table(res):
    print("\n{:<60}{:>10}{:>8}{:>8}".format("target", "measured", "limit", "met"))
    for t in res["targets"]:
        st = "" if t["stretch"] is None else f" (stretch {t['stretch']}: {'yes' if t['stretch_met'] else 'no'})"
        print(f"{t['target']:<60}{t['value']:>10.2f}{t['limit']:>8.2f}{'yes' if t['met'] else 'NO':>8}{st}")
    print("\nwhat accuracy costs (sphere, 512^2): mode, facets -> standalone ms, surface PSNR dB")
    for row in res["accuracy_cost"]:
        print(f"  {row['mode']:<20}{row['facets']:>5}{row['standalone_ms']:>9.2f} ms{row['psnr_surface']:>8.2f} dB")
    print(f"\nmeshshade render sphere (end to end): {res['cli']['render_sphere']['median_ms'] / 1e3:.2f} s; "
          f"--help {res['cli']['help']['median_ms']:.0f} ms")
    if "threads" in res:
        print("\nthreads, 1 -> 2 (frame): " + ", ".join(
            f"{tag} x{sc['stages']['frame']['speedup']:.2f}" for tag, sc in res["threads"]["scenes"].items()))
    qs = res.get("quickstart")
    if qs:
        for key in ("quickstart_cold", "quickstart_cached"):
            print(f"{key}: " + ", ".join(f"{side} {s['wall_s']['median']:.2f} s" for side, s in qs[key].items()))
        for key in ("sweep", "sweep_no_flip"):
            if key in qs:
                print(f"{key}: " + ", ".join(f"{side} {s['jobs_per_s']:.2f} jobs/s" for side, s in qs[key].items()))


if __name__ == "__main__":
    main()
