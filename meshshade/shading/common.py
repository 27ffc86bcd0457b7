"""What the shading passes share: the lighting of the article, two-sided drawing, and the
helpers that finish a pass.

Diffuse surface, one light at infinity: I = kd max(0, N . L) with kd = 1
(Glassner, "Situation Normal"). Interpolation uses t with (1 - t) P + t R
(docs/numerics.md); the article's alpha is 1 - t.

Two-sided drawing: on back-facing triangles (``GBuffer.face_sign == -1``)
every normal, and so every N . L, is negated toward the viewer. Nothing else
is flipped: an interpolated normal that faces away on a front-facing
triangle (near the limb) is simply clipped at 0.

Intensities and normals are computed separately, because an image needs only
N . L, and N . L is *linear* in the interpolated normal: the scalar fast paths
(``meshshade.shading.phong``, ``meshshade.shading.slerp``) compute intensities
without vectors, and their explicit vector paths (``phong_normals``,
``slerp_normals``) compute the per-pixel normals when a metric or output asks for
them; the tests hold the two paths to each other.

A pass sees the ``meshshade.raster.GBuffer`` (its fields, runs and per-face set-up) and a
``ShadeContext``, and nothing else of the rasterizer.
"""

from __future__ import annotations

import time

import numpy as np

from .registry import ModeResult

__all__ = [
    "PHONG_MIN_LENGTH",
    "clip_at_zero",
    "corner_normals",
    "finish",
    "finish_fast",
    "run_corner_light",
    "run_sign",
    "toward_viewer",
]

#: Lerped unit normals shorter than this have no reliable direction (exactly
#: antiparallel vertex normals give 0/0); the face normal is used instead.
PHONG_MIN_LENGTH = 1e-8

#: Read-only zeros, the second operand of ``clip_at_zero`` (512 KB: a block of it stays in cache)
_ZEROS = np.zeros(1 << 16)
_ZEROS.flags.writeable = False


def finish(name: str, gbuf, values: np.ndarray, normal: np.ndarray | None = None, **diagnostics) -> ModeResult:
    """The ``ModeResult`` of a pass: its per-pixel values scattered into the image.

    Parameters
    ----------
    name : str
        The mode's name.
    gbuf : meshshade.raster.GBuffer
    values : (n,) float64
        Intensity at the covered pixels (``GBuffer.pixel`` order).
    normal : (n, 3) float64 or None
        The per-pixel shading normal, when asked for.
    **diagnostics : int
        Counts of fallbacks taken.

    Returns
    -------
    ModeResult
    """
    return ModeResult(name=name, image=gbuf.scatter(values), values=values, normal=normal,
                      diagnostics=diagnostics)


def finish_fast(name: str, gbuf, ctx, values: np.ndarray, hard: np.ndarray, vector_path,
                fallback_key: str) -> ModeResult:
    """Complete a scalar fast pass: the ``hard`` pixels (where the scalar form loses
    digits) take the explicit vector path, whose fallbacks are counted; the per-pixel
    normals are computed by the vector path only when asked for.

    Parameters
    ----------
    name : str
    gbuf : meshshade.raster.GBuffer
    ctx : ShadeContext
    values : (n,) float64
        The fast path's intensities, unclipped; updated in place (hard pixels replaced,
        then clipped at 0).
    hard : (k,) intp
        Indices (into the covered pixels) of the pixels for the vector path.
    vector_path : callable ``(gbuf, ctx, idx=None) -> (normals, used)``
        The explicit normals (k, 3) float64 of pixels ``idx`` (all when None), flipped
        toward the viewer, and a (k,) bool of pixels where a fallback was used.
    fallback_key : str
        The diagnostics key of the fallback count.

    Returns
    -------
    ModeResult, with ``normal_time_s`` the time spent on the explicit normals.
    """
    fallbacks = 0
    # the hard pixels in chunks of ``GBuffer.pixel_chunk``, as the thin pixels of
    # ``GBuffer.interpolate_runs``: a sliver-heavy mesh can make most pixels hard, and the
    # vector path's temporaries are a few dozen float64 per pixel (every face of 1M triangles
    # at 2048^2 counted thin: peak RSS 0.92 GB instead of 1.38)
    chunk = gbuf.pixel_chunk
    for a in range(0, hard.size, chunk):
        idx = hard[a:a + chunk]
        n_hard, used = vector_path(gbuf, ctx, idx)
        values[idx] = n_hard @ ctx.light
        fallbacks += int(used.sum())
    clip_at_zero(values, out=values)
    normal, spent = None, 0.0
    if ctx.want_normals:
        t0 = time.perf_counter()
        normal, used = vector_path(gbuf, ctx)
        fallbacks = int(used.sum())
        spent = time.perf_counter() - t0
    res = finish(name, gbuf, values, normal, **{fallback_key: fallbacks})
    return ModeResult(res.name, res.image, res.values, res.normal, res.diagnostics, normal_time_s=spent)


def clip_at_zero(x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """max(0, x) elementwise, bit for bit ``np.maximum(x, 0.0)`` (NaN kept, -0.0 made +0.0),
    about 3 times as fast on cache-resident arrays.

    NumPy's ``maximum`` runs its SIMD loop only when both operands are arrays; against the
    scalar 0.0 it takes a generic loop (0.52 ns per float64 here against 0.17 for two
    arrays of 65 536), so the scalar is replaced by blocks of a zero array.

    Parameters
    ----------
    x : (n,) float64
    out : (n,) float64 or None
        Where to write (``x`` itself for in place); a new array when None.

    Returns
    -------
    (n,) float64, ``out``
    """
    if x.ndim != 1:                            # the blocks are of a 1-D array
        return np.maximum(x, 0.0, out=out)
    if out is None:
        out = np.empty_like(x)
    block = _ZEROS.size
    for a in range(0, x.size, block):         # a loop over blocks of 65 536 values
        b = min(a + block, x.size)
        np.maximum(x[a:b], _ZEROS[:b - a], out=out[a:b])
    return out


def run_sign(gbuf) -> np.ndarray | None:
    """(R,) float64, +1/-1 per run (back faces drawn two-sided are flipped), or None if
    every drawn face is front-facing."""
    return None if gbuf.all_front else gbuf.face_sign[gbuf.runs.face]


def run_corner_light(gbuf, ctx, clip: bool = False) -> list[np.ndarray]:
    """Unclipped (or, with ``clip``, vertex-clipped) N . L at the three corners of each
    run's face, flipped on back faces: three (R,) float64 arrays (needs
    ``ctx.vertex_light``)."""
    vid = gbuf.runs.vid
    out = [ctx.vertex_light[vid[k]] for k in range(3)]
    sign = run_sign(gbuf)
    if sign is not None:
        out = [c * sign for c in out]
    return [np.maximum(c, 0.0) for c in out] if clip else out


def corner_normals(gbuf, ctx, idx: np.ndarray | None = None) -> np.ndarray:
    """(3, k, 3) float64 vertex normals at the corners of the covered pixels ``idx`` (k,)
    intp (all when None: the G-buffer's shared corner gather; a few: gathered for those
    alone)."""
    vn = ctx.vertex_normals
    if idx is None:
        # np.take gathers rows 2.5 to 6x as fast as fancy indexing (docs/performance.md: row gathers)
        return np.take(vn, gbuf.corners, axis=0)
    ft, face = ctx.mesh.faces_t, gbuf.face[idx]
    return np.take(vn, np.stack([ft[k][face] for k in range(3)]), axis=0)


def toward_viewer(gbuf, normals: np.ndarray, idx: np.ndarray | None = None) -> np.ndarray:
    """Flip the normals (k, 3) float64 of the covered pixels ``idx`` (all when None) that lie
    on back-facing triangles, in place; returns them."""
    if not gbuf.all_front:
        face = gbuf.face if idx is None else gbuf.face[idx]
        normals *= gbuf.face_sign[face][:, None]
    return normals
