"""Classic Gouraud shading (Gouraud 1971): vertex intensities clipped at 0, then
interpolated, I = sum_k w_k max(0, N_k . L).

This is fixed-function OpenGL's per-vertex lighting. Under a scene's effects the
vertices are lit by the whole illumination model and their total intensities are
interpolated, so a highlight inside a facet is lost.
"""

from __future__ import annotations

import numpy as np

from .common import clip_at_zero, finish, run_corner_light, run_sign
from .registry import ModeResult, ModeSpec, VertexLighting, register

__all__ = ["gouraud_clipped", "interpolate_total", "interpolate_vertex_light", "shade_gouraud"]

#: Runs set up together by ``interpolate_vertex_light`` (``Runs.groups``: whole ``Runs.chunks``,
#: at most ``RUN_CHUNK_RUNS`` runs each). Measured at 1M triangles: one chunk at a time (8192 runs) took
#: 1.1x as long as 65536 runs at 2048^2 and at 512^2, where a group's four float64
#: temporaries (2 MB) still sit in L2 and L3; 131072 and 262144 gained nothing more
_GROUP_RUNS = 1 << 16


def gouraud_clipped(corner_light: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Vertex-clipped Gouraud per pixel: sum_k w_k max(0, I_k).

    Parameters
    ----------
    corner_light : (3, n) float64, unclipped N . L at the three corners.
    weights : (3, n) float64, interpolation weights (>= 0, summing to 1).

    Returns
    -------
    (n,) float64
    """
    return np.einsum("kn,kn->n", weights, np.maximum(corner_light, 0.0))


def interpolate_vertex_light(gbuf, ctx, clip: bool) -> np.ndarray:
    """Per-pixel Gouraud interpolation (n,) float64 of the vertices' N . L (needs
    ``ctx.vertex_light``), flipped on back faces and, with ``clip``, clipped at each vertex;
    then clipped at 0 per pixel (``max(0, .)``).

    The same arithmetic as ``GBuffer.interpolate_runs`` of ``run_corner_light``, bit for bit
    (every step is elementwise per run, then per pixel, so neither depends on how the runs
    are batched), organised for speed:

    * the per-run set-up (three corner gathers, ``RunFields.lerp``'s nine operations) runs
      over groups of consecutive ``Runs.chunks`` of up to ``_GROUP_RUNS`` runs, in place on
      four temporaries: per chunk of at most ``RUN_CHUNK_RUNS`` runs, its dozen NumPy calls
      cost more than their work once runs are one or two pixels long, and over all R runs
      at once (1.3M at 1M triangles and 2048^2) its temporaries spill to memory;
    * the expansion ``v0 + dv * offset`` (``RunChunk.expand``) and the clip run chunk by
      chunk, the first spread gathered straight into the result and the clip done there (no
      copy of a chunk's values into place, no second pass to clip);
    * with no face flipped and more runs than vertices, classic Gouraud clips the vertex
      table once instead of the three gathered corners of every run;
    * every clip is ``clip_at_zero`` (NumPy's two-array maximum, 3 times as fast as
      ``np.maximum(x, 0.0)`` on cache-resident chunks, same bits).

    Perspective frames take ``GBuffer.interpolate_runs`` itself (its division by the
    interpolated 1/z).

    Parameters
    ----------
    gbuf : meshshade.raster.GBuffer
    ctx : ShadeContext
    clip : bool
        Clip each corner's N . L at 0 before interpolating (classic Gouraud).

    Returns
    -------
    (n,) float64
    """
    if gbuf.perspective:
        values = gbuf.interpolate_runs(*run_corner_light(gbuf, ctx, clip=clip))
        return clip_at_zero(values, out=values)
    runs, vl = gbuf.runs, ctx.vertex_light
    sign = run_sign(gbuf)
    if clip and sign is None and vl.size <= runs.face.size:
        # no face flipped: clipping the vertex table is clipping the gathered corners, with
        # fewer maxima when the runs outnumber the vertices
        vl, clip = clip_at_zero(vl), False

    def corners(vid, s):
        """The corner values, three (k,) float64, of runs with vertex ids ``vid`` (3, k) and
        signs ``s`` (k,) or None, as ``run_corner_light``."""
        c = [vl.take(vid[k]) for k in range(3)]
        for ck in c:
            if s is not None:
                ck *= s
            if clip:
                clip_at_zero(ck, out=ck)
        return c

    values = np.empty(runs.n)
    scratch = np.empty(min(runs.n, gbuf.pixel_chunk))      # every chunk's second spread, reused
    for group in runs.groups(_GROUP_RUNS):    # a loop over groups of chunks, not runs
        a, b = group[0].a, group[-1].b
        c0, e1, e2 = corners(runs.vid[:, a:b], None if sign is None else sign[a:b])
        # ``RunFields.lerp`` over the group's runs: its operations on the same operands, in
        # place (a sum is commutative in floating point, so v0 = e1 w1 + c0 is accumulated into c0)
        e1 -= c0
        e2 -= c0
        v0, tmp = c0, e1 * runs.w1[a:b]
        v0 += tmp
        v0 += np.multiply(e2, runs.w2[a:b], out=tmp)
        if runs.unit:                         # one-pixel runs: v0 is the pixels' value
            clip_at_zero(v0, out=values[group[0].lo:group[-1].hi])
            continue
        e1 *= runs.dw1[a:b]
        e2 *= runs.dw2[a:b]
        dv = e1
        dv += e2
        for ch in group:
            # ``RunChunk.expand``: v0 + dv * offset, the spreads gathered straight into place
            out = values[ch.lo:ch.hi]
            v0c, dvc = v0[ch.a - a:ch.b - a], dv[ch.a - a:ch.b - a]
            if ch.unit:
                clip_at_zero(v0c, out=out)
                continue
            if ch.index is None:
                val = np.repeat(dvc, ch.length)
                val *= ch.offset
                val += np.repeat(v0c, ch.length)
            else:
                # mode='clip': with out= and the default mode='raise', NumPy gathers through a
                # buffer (about 1.4x slower here); the run ids are valid, so nothing is clipped
                val = dvc.take(ch.index, out=out, mode="clip")
                val *= ch.offset
                m = ch.hi - ch.lo
                val += v0c.take(ch.index, out=scratch[:m], mode="clip") if m <= scratch.size else v0c.take(ch.index)
            clip_at_zero(val, out=out)
    # thin faces' pixels: per pixel, with the clamped, renormalised weights, as ``GBuffer.interpolate_runs``
    thin, thin_run = gbuf.thin_pixels, gbuf.thin_runs
    for a in range(0, thin.size, gbuf.pixel_chunk):
        p, run = thin[a:a + gbuf.pixel_chunk], thin_run[a:a + gbuf.pixel_chunk]
        c = corners(runs.vid[:, run], None if sign is None else sign[run])
        w = gbuf.weights_at(p)
        values[p] = clip_at_zero(w[0] * c[0] + w[1] * c[1] + w[2] * c[2])
    return values


def shade_gouraud(gbuf, ctx) -> ModeResult:
    """Classic (vertex-clipped) Gouraud: I = sum_k w_k max(0, N_k . L).

    This is fixed-function OpenGL's per-vertex lighting. Within a face it stays
    in the range of its three vertex intensities. Duff's identity
    I_Phong * s = I_G holds only on faces with no clipped vertex; elsewhere
    I_Phong * s <= I_G (docs/numerics.md).

    The interpolation is screen-linear along a run, so it is set up once per run
    (``interpolate_vertex_light``); the clip at 0 after it is because the run's plane may
    round a hair below 0 at its ends (>= 0 in exact arithmetic).
    """
    return finish("gouraud", gbuf, interpolate_vertex_light(gbuf, ctx, clip=True))


def interpolate_total(interpolate, n_lights: int) -> np.ndarray:
    """Under effects: each vertex's total intensity (every light clipped at that vertex,
    ambient and specular included), interpolated. ``VertexLighting.combine``: returns
    (n,) float64."""
    return interpolate(lambda parts: parts.total)


register(ModeSpec(
    name="gouraud", summary="classic Gouraud: vertex intensities clipped at 0, then interpolated",
    shade=shade_gouraud, needs={"vertex-light", "runs"}, per_pixel_normal=False,
    effects=VertexLighting(interpolate_total), order=2.0, default=True))
