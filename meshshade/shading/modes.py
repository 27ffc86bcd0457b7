"""The shading passes. Each is a pure function over the G-buffer.

Diffuse surface, one light at infinity: I = kd max(0, N . L) with kd = 1
(Glassner, "Situation Normal"). Interpolation uses t with (1 - t) P + t R
(NUMERICS.md); the article's alpha is 1 - t.

Two-sided drawing: on back-facing triangles (``GBuffer.face_sign == -1``)
every normal, and so every N . L, is negated toward the viewer. Nothing else
is flipped: an interpolated normal that faces away on a front-facing
triangle (near the limb) is simply clipped at 0.
"""

from __future__ import annotations

import numpy as np

from ..kernels import normalize, slerp
from . import ModeResult

__all__ = ["shade_flat", "shade_gouraud", "shade_gouraud_signed", "shade_phong", "shade_slerp",
           "gouraud_clipped", "gouraud_signed", "phong_normal", "scanline_parameters", "PHONG_MIN_LENGTH"]

#: Lerped unit normals shorter than this have no reliable direction (exactly
#: antiparallel vertex normals give 0/0); the face normal is used instead.
PHONG_MIN_LENGTH = 1e-8


def _lambert(normal: np.ndarray, light: np.ndarray) -> np.ndarray:
    return np.maximum(normal @ light, 0.0)


def _finish(name, gbuf, values, normal=None, **diagnostics):
    return ModeResult(name=name, image=gbuf.scatter(values), values=values, normal=normal,
                      diagnostics=diagnostics)


def _sign(gbuf) -> np.ndarray:
    return gbuf.face_sign[gbuf.face]


def shade_flat(gbuf, ctx) -> ModeResult:
    """Flat shading: the unit face normal, flipped toward the viewer on back faces.

    Returns a ``ModeResult`` whose values are constant per face.
    """
    n = ctx.face_normals[gbuf.face] * _sign(gbuf)[:, None]     # (n, 3)
    return _finish("flat", gbuf, _lambert(n, ctx.light), n)


def _corner_light(gbuf, ctx):
    s = _sign(gbuf)
    return np.stack([ctx.vertex_light[gbuf.corners[k]] * s for k in range(3)])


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
    c = np.maximum(corner_light, 0.0)
    return weights[0] * c[0] + weights[1] * c[1] + weights[2] * c[2]


def gouraud_signed(corner_light: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The article's Gouraud per pixel: max(0, sum_k w_k I_k). Shapes as ``gouraud_clipped``."""
    return np.maximum(weights[0] * corner_light[0] + weights[1] * corner_light[1]
                      + weights[2] * corner_light[2], 0.0)


def phong_normal(corner_normals: np.ndarray, weights: np.ndarray, fallback: np.ndarray):
    """Phong's interpolated normal per pixel: the lerp of the corner normals, renormalised.

    Parameters
    ----------
    corner_normals : (3, n, 3) float64 unit normals at the corners.
    weights : (3, n) float64
    fallback : (n, 3) float64, used where the lerp is shorter than ``PHONG_MIN_LENGTH``.

    Returns
    -------
    normal : (n, 3) float64, unit.
    short : (n,) bool, where the fallback was used.
    """
    lerp = (weights[0][:, None] * corner_normals[0] + weights[1][:, None] * corner_normals[1]
            + weights[2][:, None] * corner_normals[2])
    return normalize(lerp, fallback=fallback, min_length=PHONG_MIN_LENGTH)


def shade_gouraud(gbuf, ctx) -> ModeResult:
    """Classic (vertex-clipped) Gouraud: I = sum_k w_k max(0, N_k . L).

    This is fixed-function OpenGL's per-vertex lighting. Within a face it stays
    in the range of its three vertex intensities. Duff's identity
    I_Phong * s = I_G holds only on faces with no clipped vertex; elsewhere
    I_Phong * s <= I_G (NUMERICS.md).
    """
    return _finish("gouraud", gbuf, gouraud_clipped(_corner_light(gbuf, ctx), gbuf.weights))


def shade_gouraud_signed(gbuf, ctx) -> ModeResult:
    """The article's Gouraud: I = max(0, sum_k w_k N_k . L), clipped after interpolating.

    Only this form can split a facet's linear piece at the shadow boundary
    (the article's sine profile "is five facets, not four"). Duff (1979):
    I_Phong = max(0, I_G / s) exactly, with s the lerped normal's length.
    """
    return _finish("gouraud-signed", gbuf, gouraud_signed(_corner_light(gbuf, ctx), gbuf.weights))


def shade_phong(gbuf, ctx) -> ModeResult:
    """Phong normal interpolation: lerp the vertex normals, renormalise, light.

    Where the lerped normal is shorter than ``PHONG_MIN_LENGTH`` (exactly
    antiparallel vertex normals), the face normal is used; the count is in
    ``diagnostics["short_normal_fallback"]``.
    """
    vn = ctx.vertex_normals
    corners = np.stack([vn[gbuf.corners[k]] for k in range(3)])
    n, short = phong_normal(corners, gbuf.weights, ctx.face_normals[gbuf.face])
    n *= _sign(gbuf)[:, None]
    return _finish("phong", gbuf, _lambert(n, ctx.light), n, short_normal_fallback=int(short.sum()))


def scanline_parameters(gbuf):
    """Edge and span parameters of the classic scanline walk, per covered pixel.

    The scanline through a pixel centre crosses the long edge T->B (corners
    sorted by raster y) and one short edge, T->M above the middle corner and
    M->B below it. ``u`` and ``v`` are the positions along those edges and
    ``s`` the position along the span from the long-edge point to the
    short-edge point. For a perspective camera they are made
    perspective-correct with the screen-linear 1/w (Heckbert & Moreton 1991).

    Returns
    -------
    ends : (4, n) intp
        Vertex indices (long_a, long_b, short_a, short_b).
    u, v, s : (n,) float64 in [0, 1]
    """
    c = gbuf.corners
    xy = gbuf.xy
    ys = xy[c, 1]                                            # (3, n)
    order = np.argsort(ys, axis=0, kind="stable")
    srt = np.take_along_axis(c, order, 0)                    # T, M, B vertex ids
    vT, vM, vB = srt
    xT, yT = xy[vT, 0], xy[vT, 1]
    xM, yM = xy[vM, 0], xy[vM, 1]
    xB, yB = xy[vB, 0], xy[vB, 1]
    width = gbuf.shape[1]
    px = gbuf.pixel % width + 0.5
    py = gbuf.pixel // width + 0.5
    upper = py < yM
    sa = np.where(upper, vT, vM)
    sb = np.where(upper, vM, vB)
    sax, say = xy[sa, 0], xy[sa, 1]
    sbx, sby = xy[sb, 0], xy[sb, 1]

    def ratio(num, den):
        return np.clip(np.divide(num, den, out=np.zeros_like(num), where=den != 0), 0.0, 1.0)

    u = ratio(py - yT, yB - yT)
    v = ratio(py - say, sby - say)
    x_long = xT + u * (xB - xT)
    x_short = sax + v * (sbx - sax)
    s = ratio(px - x_long, x_short - x_long)
    if gbuf.perspective:
        q = gbuf.inv_w
        qa, qb, qsa, qsb = q[vT], q[vB], q[sa], q[sb]
        q_long = (1 - u) * qa + u * qb
        q_short = (1 - v) * qsa + v * qsb
        u = u * qb / q_long
        v = v * qsb / q_short
        s = s * q_short / ((1 - s) * q_long + s * q_short)
    return np.stack([vT, vB, sa, sb]), u, v, s


def shade_slerp(gbuf, ctx) -> ModeResult:
    """Equal-angle (slerp) interpolation in the scanline form.

    Slerp along the two edges the scanline crosses, then along the span,
    with the sinc form of ``meshshade.kernels.slerp`` (no 0/0 for equal
    normals, exact lerp at theta = 0).

    This form depends on the triangle's orientation on screen: rotating a
    triangle on screen changes which edges a scanline crosses, and so the
    result (by up to ~1e-2 rad for vertex normals ~1 rad apart; NUMERICS.md).
    It is the classic generalisation of Phong's scanline walk, not the
    orientation-independent spherical average of Buss & Fillmore (2001).

    Antiparallel ends take an arc through the face normal; the count is in
    ``diagnostics["antiparallel_fallback"]`` (pixels where any of the three
    slerps used it).
    """
    ends, u, v, s = scanline_parameters(gbuf)
    vn = ctx.vertex_normals
    face_n = ctx.face_normals[gbuf.face]
    fb, _ = normalize(face_n, fallback=np.array([0.0, 0.0, 1.0]))
    n_long, a1 = slerp(vn[ends[0]], vn[ends[1]], u, fb)
    n_short, a2 = slerp(vn[ends[2]], vn[ends[3]], v, fb)
    n, a3 = slerp(n_long, n_short, s, fb)
    n *= _sign(gbuf)[:, None]
    return _finish("slerp", gbuf, _lambert(n, ctx.light), n, antiparallel_fallback=int((a1 | a2 | a3).sum()))
