"""One frame: rasterize once, build the planned G-buffer fields, shade every mode.

The part of the pipeline shared by analytic shapes, real meshes and the reference of a
real mesh: a ``Mesh`` and a ``Camera`` in, a ``ShadedMesh`` (G-buffer, one
``ModeResult`` per mode, times, diagnostics) out.

With threads, every stage runs over bands of the image (docs/performance.md, "Threads over
image bands"): the rasterizer draws a band of rows per thread, the G-buffer builds its runs and
weights band by band, and each mode's pass runs on every band of the G-buffer
(``GBuffer.bands``), the bands' results put end to end (``shade_bands``). No pass knows: it
shades whatever G-buffer it is given, and a band is one.
"""

from __future__ import annotations

import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from ..geometry.normals import winding_number
from ..raster import BANDS_PER_THREAD, rasterize, thread_map
from ..request import unit_light
from ..shading.lighting import effects_pass
from ..shading.registry import MODES, ModeResult, ShadeContext, resolve_modes
from .budget import single_threaded_blas
from .plan import stage_needs

__all__ = ["Clock", "ShadedMesh", "shade_mesh", "shade_bands", "require_finite"]


class Clock:
    """Accumulates wall time per stage name: ``with clock("rasterize"): ...``."""

    def __init__(self):
        self.times: dict[str, float] = {}

    @contextmanager
    def __call__(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - t0



@dataclass(frozen=True, repr=False)
class ShadedMesh:
    """What ``shade_mesh`` returns: the G-buffer, one ``ModeResult`` per mode, times, diagnostics."""

    gbuffer: object
    modes: dict
    mode_time_s: dict
    diagnostics: dict

    def __repr__(self) -> str:
        g = self.gbuffer
        ms = sum(self.mode_time_s.values()) * 1e3
        modes = f"{len(self.modes)} mode{'s' if len(self.modes) != 1 else ''}"
        return (f"<ShadedMesh {g.size[0]}x{g.size[1]}, {len(g.pixel)} px covered, {modes} "
                f"({', '.join(self.modes)}), shaded in {ms:.1f} ms>")


def shade_mesh(mesh, camera: Camera, light, modes, may_cull: bool = True, want_normals: bool = False,
               clock=None, effects=None, threads: int = 1) -> ShadedMesh:
    """Rasterize a triangle mesh once and shade it in every requested mode.

    The part of the pipeline shared by analytic shapes and any other mesh.

    Parameters
    ----------
    mesh : meshshade.mesh.Mesh
        Vertices, faces and unit vertex normals; its per-mesh tables are
        cached on it, so rendering it again reuses them.
    camera : Camera
    light : (3,) direction toward the light (normalised here).
    modes : tuple of registered mode names, or "all".
    may_cull : bool
        Allow back-face culling; it then happens only if the mesh is closed,
        consistently wound and outward, and the eye is outside it.
    want_normals : bool
        Also compute each mode's per-pixel normal.
    clock : optional timer used by ``render`` to time the stages.
    effects : meshshade.scene.Effects, optional
        Lights and material beyond the article's single directional diffuse light
        (then ``light`` is ignored and the general lighting path runs).
    threads : int
        Threads for the frame (``RenderRequest.max_threads``, resolved by
        ``pipeline.budget.frame_threads``); 1, the default, uses no pool at all. Any count
        gives the same G-buffer and images, bit for bit.

    Raises
    ------
    ValueError if geometry lies behind a perspective camera's near plane.
    """
    with single_threaded_blas():            # the bands are the frame's threads
        return _shade_mesh(mesh, camera, light, modes, may_cull, want_normals, clock, effects, threads)


def _shade_mesh(mesh, camera, light, modes, may_cull, want_normals, clock, effects, threads) -> ShadedMesh:
    clock = clock or Clock()
    modes = resolve_modes(modes)
    light = np.asarray(unit_light(light))
    needs = stage_needs(modes, effects, want_normals=want_normals, projection=camera.projection)
    proj = camera.project(mesh.vertices)
    if camera.projection == "perspective" and np.any(proj.depth <= camera.near):
        raise ValueError(
            f"geometry lies behind the perspective camera's near plane (nearest vertex at depth "
            f"{proj.depth.min():.4g}, near plane at {camera.near:.4g}); move --eye further from the shape")
    # per-mesh tables: computed on first use and cached on the mesh; the face normals
    # first, so that closedness (for culling) reuses their cross products for the volume
    if "face-normals" in needs:
        with clock("face-normals"):
            mesh.face_normals
    with clock("rasterize"):
        closed = may_cull and mesh.closed
        eye = np.asarray(camera.eye)
        lo, hi = mesh.bounds
        # outside the bounding box the eye is outside; only inside it is the winding number needed
        eye_inside = closed and bool(np.all((eye >= lo) & (eye <= hi))) and \
            winding_number(eye, mesh.vertices, mesh.faces) > 0.5
        cull = closed and not eye_inside
        gbuf = rasterize(proj.xy, proj.depth01, proj.inv_w, proj.depth, mesh.faces, camera.size,
                         cull_back=cull, perspective=camera.projection == "perspective", faces_t=mesh.faces_t,
                         threads=threads)
        if modes:
            # the coverage mask, which every pass's image is scattered through: part of the
            # rasterizer's output, built here rather than by whichever pass scatters first
            gbuf.mask
    diagnostics = dict(back_face_culling=bool(cull), eye_inside_closed_mesh=bool(eye_inside),
                       degenerate_faces=gbuf.stats.faces_degenerate, culled_faces=gbuf.stats.faces_culled,
                       covered_pixels=int(gbuf.pixel.size))
    # deferred G-buffer fields, built once for every pass that reads them
    if "runs" in needs:
        with clock("runs"):
            gbuf.runs.chunks
            gbuf.thin_pixels                # the runs of thin faces, which the run passes take per pixel
    if "weights" in needs:
        with clock("weights"):
            gbuf.weights
    tables = None
    if "edge-angles" in needs:
        with clock("edge-angles"):
            # the rows of the faces drawn: a fresh mesh's first frame computes no others
            tables = mesh.edge_tables_for(gbuf.runs.face)
    vlight = None
    for stage in ("vertex-light", "vertex-dot-light"):       # one table, timed as the stage planned
        if stage in needs:
            with clock(stage):
                vlight = mesh.vertex_normals @ light
            break
    flight = None
    if "face-light" in needs:
        with clock("face-light"):
            # once per frame for every band (a band computing it for itself would repeat it)
            flight = mesh.face_normals @ light
    ctx = ShadeContext(light=light, mesh=mesh, vertex_light=vlight, want_normals=want_normals,
                       edge_tables=tables, face_light=flight)
    results, mode_times = {}, {}
    # the bands every pass runs on (none with one thread); made after the runs, so that they
    # are cut between the runs' chunks
    bands = gbuf.bands(threads * BANDS_PER_THREAD) if threads > 1 else ()
    for m in modes:
        spec = MODES[m]
        t0 = time.perf_counter()
        if effects is None or effects.simple:
            results[m] = shade_bands(lambda g, spec=spec: spec.shade(g, ctx), gbuf, bands, threads)
        else:
            results[m] = shade_bands(effects_pass(spec, gbuf, ctx, effects, camera), gbuf, bands, threads)
        # the explicit per-pixel normals (for metrics) are their own stage, not the pass's cost
        normal_s = results[m].normal_time_s
        mode_times[m] = time.perf_counter() - t0 - normal_s
        clock.times["interpolate:normal"] = clock.times.get("interpolate:normal", 0.0) + normal_s
        for k, v in results[m].diagnostics.items():
            diagnostics[f"{m}:{k}"] = v
        require_finite(f"shade:{m}", results[m].values)
    return ShadedMesh(gbuffer=gbuf, modes=results, mode_time_s=mode_times, diagnostics=diagnostics)


def shade_bands(shade, gbuf, bands, threads: int) -> ModeResult:
    """One pass over a G-buffer, band by band: ``shade`` on each band (``GBuffer.bands``) on
    ``threads`` threads, the bands' results put end to end into the G-buffer's.

    Every pass computes each pixel from that pixel's own data and its run chunk, and the bands
    are cut between chunks, so the result is the one ``shade(gbuf)`` gives, bit for bit.

    Parameters
    ----------
    shade : callable ``(gbuf) -> ModeResult``
        The pass, thread-safe (it reads shared tables and writes only its own arrays).
    gbuf : meshshade.raster.GBuffer
    bands : tuple of meshshade.raster.GBufferBand
        ``gbuf``'s bands; with none, ``shade(gbuf)`` itself.
    threads : int

    Returns
    -------
    ModeResult
        Values, normals and the image of the bands put together; the diagnostics (counts)
        summed over the bands; ``normal_time_s`` the wall time times the share of the bands'
        time their explicit normals took.
    """
    if not bands:
        return shade(gbuf)
    n = gbuf.pixel.size
    h, w = gbuf.shape
    image = np.empty(h * w)
    out: dict = {}
    allocating = threading.Lock()

    def run(band):
        t0 = time.perf_counter()
        res = shade(band)
        spent = time.perf_counter() - t0
        with allocating:                  # the first band to finish allocates the whole result
            if not out:
                out["values"] = np.empty(n, dtype=res.values.dtype)
                out["normal"] = None if res.normal is None else \
                    np.empty((n,) + res.normal.shape[1:], dtype=res.normal.dtype)
        if (res.normal is None) != (out["normal"] is None):
            raise RuntimeError(f"pass {res.name!r} returned normals on some bands of the G-buffer and not on others")
        out["values"][band.lo:band.hi] = res.values
        if res.image.base is not image:  # the band's scatter wrote its segment in place, or here
            image[band.segment[0]:band.segment[1]] = res.image
        if res.normal is not None:
            out["normal"][band.lo:band.hi] = res.normal
        return res.name, res.diagnostics, res.normal_time_s, spent

    t0 = time.perf_counter()
    with bands[0].canvas(image):
        parts = thread_map(run, bands, threads)
    wall = time.perf_counter() - t0
    diagnostics: dict = {}
    for _, diag, _, _ in parts:                       # counts: summed, in band order
        for k, v in diag.items():
            diagnostics[k] = diagnostics.get(k, 0) + v
    spent = sum(p[3] for p in parts)
    normal_s = wall * sum(p[2] for p in parts) / spent if spent > 0 else 0.0
    return ModeResult(name=parts[0][0], image=image.reshape(h, w), values=out["values"],
                      normal=out["normal"], diagnostics=diagnostics, normal_time_s=normal_s)


def require_finite(stage: str, values: np.ndarray) -> None:
    """Internal invariant: no stage may emit NaN or Inf. A violation is a bug, not bad input."""
    bad = ~np.isfinite(values)
    if bad.any():
        raise RuntimeError(f"stage {stage} produced {int(bad.sum())} non-finite values")
