"""Phong without the renormalisation: the shortcut Duff discusses (Duff, "Smoothly Shaded
Renderings of Polyhedral Objects on Raster Displays", SIGGRAPH 1979; Glassner,
"Situation Normal"), I = max(0, N_lerp . L) with N_lerp = sum_k w_k N_k left unnormalised.

Under the article's model (diffuse, one directional light) N_lerp . L = sum_k w_k N_k . L,
so the mode equals ``gouraud-signed`` (the article's Gouraud, clipped after interpolating)
exactly in real arithmetic: Duff's identity I_Phong = max(0, I_G / s), with s = |N_lerp|,
read backwards. The pass here evaluates the definition itself (the lerped vector per pixel,
then its dot product with L), so that the identity is a test of two computations
(``tests/test_phong_unnormalized.py``), not one computation twice.

Under a scene's effects the lerped vector is lit as it is, without normalising
(``meshshade.shading.lighting.illuminate`` does not normalise the normals it is given):
the diffuse term is kd s max(0, n . L) (n = N_lerp / s), a Blinn-Phong highlight is
ks (s n . H)^e, and Phong's reflection R = 2 (N . L) N - L = 2 s^2 (n . L) n - L is not a
unit reflection. That is what a shader does that skips the renormalisation; it differs
from Phong where s < 1, inside every facet.

The per-pixel normal reported for scores and for the G-buffer file in the article's case
is the unit direction n of N_lerp (Phong's normal, so ``normal_error_deg`` measures the
direction, which is the same as Phong's); under effects the vector returned is the one
lit, N_lerp itself.
"""

from __future__ import annotations

import numpy as np

from ..kernels import normalize
from .common import PHONG_MIN_LENGTH, clip_at_zero, finish, toward_viewer
from .registry import ModeResult, ModeSpec, PixelNormals, register

__all__ = ["lerp_chunk", "lerped_normal", "shade_phong_unnormalized", "unnormalized_normals"]


def lerped_normal(corner_normal: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The linear interpolation of the corner normals, not normalised.

    Parameters
    ----------
    corner_normal : (3, n, 3) float64 unit vertex normals at the corners.
    weights : (3, n) float64 interpolation weights.

    Returns
    -------
    (n, 3) float64, of length s <= 1 (1 only where the corner normals agree).
    """
    return (weights[0][:, None] * corner_normal[0] + weights[1][:, None] * corner_normal[1]
            + weights[2][:, None] * corner_normal[2])


def lerp_chunk(gbuf, ctx, sl: slice, out: np.ndarray) -> np.ndarray:
    """``lerped_normal`` of the covered pixels ``sl`` into ``out``, not yet flipped.

    The same products and sums per element as ``lerped_normal`` (so the same bits), taken
    component by component: nine 1-D gathers from ``Mesh.vertex_normals_t`` and contiguous
    (k,) temporaries, where the (3, n, 3) row gather and the (n, 1) x (n, 3) broadcasts over
    every pixel at once cost 1.6 (360 triangles, 512^2) to 4 times (40k, 2048^2) as much;
    the corner ids come from the face ids of the slice, so the pass never builds the (3, n)
    ``GBuffer.corners``.

    Parameters
    ----------
    gbuf : meshshade.raster.GBuffer
    ctx : ShadeContext
    sl : slice
        Covered pixels a..b (k of them).
    out : (k, 3) float64
        Written with N_lerp = sum_j w_j N_j; returned.
    """
    ft, vn = gbuf.faces_t, ctx.mesh.vertex_normals_t
    face = gbuf.face[sl]
    corner = [ft[j].take(face) for j in range(3)]
    w0, w1, w2 = (gbuf.weights[j][sl] for j in range(3))
    for a in range(3):
        x = vn[a].take(corner[0])
        x *= w0
        t = vn[a].take(corner[1])
        t *= w1
        x += t
        t = vn[a].take(corner[2])
        t *= w2
        np.add(x, t, out=out[:, a])
    return out


def unnormalized_normals(gbuf, ctx):
    """``PixelNormals.normals`` of the mode: (n, 3) float64 lerped normals N_lerp, NOT unit
    (the lighting model lights them as they are), flipped toward the viewer on back faces;
    no diagnostics (nothing is normalised, so there is no short-normal fallback)."""
    n = gbuf.face.size
    lerp = np.empty((n, 3))
    for a in range(0, n, gbuf.pixel_chunk):      # bounded temporaries (chunks of GBuffer.pixel_chunk)
        sl = slice(a, a + gbuf.pixel_chunk)
        lerp_chunk(gbuf, ctx, sl, lerp[sl])
    return toward_viewer(gbuf, lerp), {}


def shade_phong_unnormalized(gbuf, ctx) -> ModeResult:
    """I = max(0, N_lerp . L), N_lerp = sum_k w_k N_k unnormalised (with the weights
    ``GBuffer.weights``, perspective-correct in perspective, as gouraud-signed's).

    With ``ctx.want_normals`` the normal returned is N_lerp's unit direction (Phong's
    normal; the face normal where N_lerp is shorter than ``PHONG_MIN_LENGTH``).
    """
    if ctx.want_normals:
        lerp, _ = unnormalized_normals(gbuf, ctx)
        values = np.maximum(lerp @ ctx.light, 0.0)
        normal, short = normalize(lerp, fallback=np.zeros(3), min_length=PHONG_MIN_LENGTH)
        if short.any():
            normal[short] = toward_viewer(gbuf, ctx.mesh.face_normals_of(gbuf.face[short]), np.flatnonzero(short))
        return finish("phong-unnormalized", gbuf, values, normal, short_normal_fallback=int(short.sum()))
    # the image alone: N_lerp per chunk into one (k, 3) buffer, dotted with L there. The
    # product with L stays the (k, 3) @ (3,) matmul of the definition (BLAS, whose bits do not
    # depend on the rows batched with a row, but differ from three products and two sums)
    n, chunk = gbuf.face.size, gbuf.pixel_chunk
    values = np.empty(n)
    buf = np.empty((min(n, chunk), 3))
    sign = None if gbuf.all_front else gbuf.face_sign
    for a in range(0, n, chunk):
        sl = slice(a, a + chunk)
        lerp = lerp_chunk(gbuf, ctx, sl, buf[:min(chunk, n - a)])
        if sign is not None:                      # toward the viewer, as ``toward_viewer`` flips
            lerp *= sign[gbuf.face[sl]][:, None]
        np.matmul(lerp, ctx.light, out=values[sl])
    clip_at_zero(values, out=values)
    return finish("phong-unnormalized", gbuf, values, None, short_normal_fallback=0)


register(ModeSpec(
    name="phong-unnormalized", summary="Phong without renormalising (Duff's shortcut): max(0, N_lerp . L)",
    shade=shade_phong_unnormalized, needs={"weights"}, per_pixel_normal=True,
    effects=PixelNormals(unnormalized_normals, needs={"weights"}, unit=False), interpolates=True, order=2.0, default=False))
