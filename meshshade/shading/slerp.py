"""Slerp shading in the scanline form: equal-angle interpolation of the vertex normals
along the two edges a scanline crosses, then along the span (the classic generalisation of
Phong's scanline walk with slerp in place of lerp; Glassner, "Situation Normal").

Intensities without vectors: a slerp of unit vectors is the combination c0 P + c1 R, so
its N . L is c0 (P . L) + c1 (R . L); the angle between the two edge normals of a span is
Kahan's atan2 form, with |P - R|^2 taken in the Gram form from the per-mesh versine
tables (``Mesh.edge_tables``), so no normal is gathered. The edge slerps are constant
along a span, so they are evaluated once per visible span (a run of pixels of one face on
one row); only the span slerp is per pixel. Spans whose edge or span angle is wider than
pi - 0.25 take the explicit vector path (``slerp_normals``; near pi the edge slerp's
coefficients grow like 1 / (pi - theta), and the Gram form squares them), which also
gives the per-pixel normals when a metric or output asks for them.

The pass reads the rasterizer's per-face set-up (``GBuffer.setup``, a
``meshshade.raster.FaceSetup``: raster coordinates and the corners' order by raster y),
so its corner sort is the rasterizer's own.
"""

from __future__ import annotations

import numpy as np

from ..kernels import inverse_or_zero, normalize, select_int, slerp, tan_terms
from .common import finish_fast, toward_viewer
from .registry import ModeResult, ModeSpec, PixelNormals, register

__all__ = ["shade_slerp", "slerp_normals", "scanline_parameters"]


def scanline_parameters(gbuf, idx=None):
    """Edge and span parameters of the classic scanline walk, per covered pixel.

    The scanline through a pixel centre crosses the long edge T->B (corners
    sorted by raster y) and one short edge, T->M above the middle corner and
    M->B below it. ``u`` and ``v`` are the positions along those edges and
    ``s`` the position along the span from the long-edge point to the
    short-edge point. For a perspective camera they are made
    perspective-correct with the screen-linear 1/w (Heckbert & Moreton 1991).

    Parameters
    ----------
    gbuf : GBuffer
    idx : (k,) intp, optional subset of the covered pixels.

    Returns
    -------
    ends : (4, k) intp
        Vertex indices (long_a, long_b, short_a, short_b).
    u, v, s : (k,) float64 in [0, 1]
    """
    sel = slice(None) if idx is None else idx
    c = gbuf.faces[gbuf.face[sel]].T                         # (3, k)
    xy = gbuf.xy
    order = np.argsort(xy[c, 1], axis=0, kind="stable")
    vT, vM, vB = np.take_along_axis(c, order, 0)             # T, M, B vertex ids
    px = gbuf.cols[sel] + 0.5
    py = gbuf.rows[sel] + 0.5
    upper = py < xy[vM, 1]
    sa = np.where(upper, vT, vM)
    sb = np.where(upper, vM, vB)
    u, v, s, x_long, x_short = _walk(px, py, xy[vT], xy[vB], xy[sa], xy[sb])
    if gbuf.perspective:
        q = gbuf.inv_w
        u, v, s = _perspective_params(u, v, s, q[vT], q[vB], q[sa], q[sb])
    return np.stack([vT, vB, sa, sb]), u, v, s


def _ratio(num, den):
    return np.clip(np.divide(num, den, out=np.zeros_like(num), where=den != 0), 0.0, 1.0)


def _walk(px, py, T, B, A, C):
    """Scanline positions: u on T->B, v on A->C at row py, s on the span at px."""
    u = _ratio(py - T[:, 1], B[:, 1] - T[:, 1])
    v = _ratio(py - A[:, 1], C[:, 1] - A[:, 1])
    x_long = T[:, 0] + u * (B[:, 0] - T[:, 0])
    x_short = A[:, 0] + v * (C[:, 0] - A[:, 0])
    s = _ratio(px - x_long, x_short - x_long)
    return u, v, s, x_long, x_short


def _perspective_params(u, v, s, qT, qB, qA, qC):
    q_long = (1 - u) * qT + u * qB
    q_short = (1 - v) * qA + v * qC
    return u * qB / q_long, v * qC / q_short, s * q_short / ((1 - s) * q_long + s * q_short)


def slerp_normals(gbuf, ctx, idx=None):
    """Explicit scanline-slerp normals (k, 3) for pixels ``idx`` (all when None).

    Slerp along the long edge and the short edge the scanline crosses, then
    along the span, each with ``meshshade.kernels.slerp`` (sinc form, face-normal
    arc for antiparallel ends). Returns the normals, flipped toward the viewer
    on back faces, and a (k,) bool of pixels where any slerp used the fallback.
    """
    ends, u, v, s = scanline_parameters(gbuf, idx)
    vn = ctx.vertex_normals
    face = gbuf.face if idx is None else gbuf.face[idx]

    def fb(rows):     # the face normal, for the (rare) antiparallel ends only
        return normalize(ctx.mesh.face_normals_of(face[rows]), fallback=np.array([0.0, 0.0, 1.0]))[0]

    n_long, a1 = slerp(np.take(vn, ends[0], axis=0), np.take(vn, ends[1], axis=0), u, fb)
    n_short, a2 = slerp(np.take(vn, ends[2], axis=0), np.take(vn, ends[3], axis=0), v, fb)
    n, a3 = slerp(n_long, n_short, s, fb)
    return toward_viewer(gbuf, n, idx), a1 | a2 | a3


def _slerp_coefficients(t, theta, inv_sin_theta, cos_theta):
    """c0, c1 with slerp = c0 P + c1 R: c1 = sin(t theta)/sin theta and
    c0 = sin((1-t) theta)/sin theta = cos(t theta) - cos theta * c1.

    ``inv_sin_theta`` is 0 where theta = 0, which gives c0 = 1, c1 = 0: exact,
    since then P = R. ``cos_theta`` is the caller's own temporary (it is overwritten);
    sin and cos are ``sin_cos``'s operations in its order, in place on one temporary each
    (the same bits, half the fresh arrays).
    """
    c1 = t * theta
    c1 *= 0.5
    c1, c0 = tan_terms(c1)                       # tan(t theta / 2), 1 / (1 + tan^2)
    c1 *= c0
    c1 *= 2.0                                    # sin(t theta) = 2 t r
    c0 *= 2.0
    c0 -= 1.0                                    # cos(t theta) = 2 r - 1
    c1 *= inv_sin_theta
    cos_theta *= c1
    c0 -= cos_theta
    return c0, c1


#: Span and edge angles above this take the explicit vector path. Near pi the Gram form's
#: |P + R|^2 (~ (pi - theta)^2, from terms of size 4) has an absolute error of a few ulp,
#: which moves the slerp by ~1e-16 / (pi - theta)^3; and an edge this wide gives its edge
#: slerp coefficients of size ~1 / (pi - theta), whose squares the Gram form sums, so
#: |P - R|^2 loses ~1e-16 / (pi - theta)^2 (1.5e-10 at pi - 1e-3, found by fuzzing against
#: an 80-bit reference). At pi - 0.25 both are under 1e-14.
_SLERP_GRAM_MAX_ANGLE = np.pi - 0.25

#: Bounds of |P - R|^2 for the span angle (see ``_slerp_chunk``): the floor keeps the
#: lerp limit of a span angle that rounds to 0, and the ceiling (the double below 4) keeps
#: sin theta > 0 on antiparallel spans, which take the vector path anyway.
_SPAN_MIN_D2 = 1e-200
_SPAN_MAX_D2 = float(np.nextafter(4.0, 0.0))

#: Span parameters this far outside [0, 1] (rounding at a span's ends) are left
#: unclipped: the slerp's value moves by about that much times the span angle.
_SPAN_TOLERANCE = 1e-13


#: Runs whose per-run set-up is done in one go: consecutive run chunks are grouped up to
#: this many runs (see ``_slerp_group``). Where runs are one or two pixels (fine meshes) a
#: chunk holds ``RUN_CHUNK_RUNS`` runs, and the set-up's ~150 NumPy calls a chunk on arrays
#: of that size cost as much in call overhead as in arithmetic.
_GROUP_RUNS = 1 << 14


def _slerp_group(gbuf, ctx, group, values) -> np.ndarray:
    """Slerp intensities of a group of consecutive run chunks by the scalar run-length form,
    into ``values`` (n,) (the covered pixels of the G-buffer); returns the indices (into the
    covered pixels) of pixels that need the explicit vector path.

    The per-run set-up is done once for the group's runs and the per-pixel span slerp chunk
    by chunk, with each chunk's own choice of whether its span parameters are clipped (a
    chunk's pixels depend on its other pixels there, so the chunks stay what they are);
    every other value comes from its own run and pixel alone, so the grouping does not
    change a bit. Gathers are ``take`` (about twice as fast as indexing by an array here).
    """
    mesh, setup, runs = ctx.mesh, gbuf.setup, gbuf.runs
    ra, rb = group[0].a, group[-1].b
    rf, length = runs.face[ra:rb], runs.length[ra:rb]
    ry = runs.row[ra:rb] + 0.5
    # corners of each run's face sorted by raster y (T, M, B), as corner slots 0..2: the
    # rasterizer's own sort, kept per face. i* index the per-face (3, F) tables flat.
    X, Y, n_faces = setup.X, setup.Y, len(mesh.faces)                     # contiguous 1-D gathers
    oT, oB = setup.order[0].take(rf), setup.order[2].take(rf)
    oM = 3 - oT                             # the slots are a permutation of 0, 1, 2
    oM -= oB
    iT, iM, iB = (o.astype(np.intp) for o in (oT, oM, oB))
    for i in (iT, iM, iB):
        i *= n_faces
        i += rf
    # gathers, not selections among T's, M's and B's values: a select costs more here
    flat_ft = gbuf.faces_t.ravel()
    vT, vM, vB = flat_ft.take(iT), flat_ft.take(iM), flat_ft.take(iB)
    yM = Y.take(vM)
    upper = ry < yM
    # the short edge is T->M above the middle corner, M->B below it
    vA, vC = select_int(upper, vT, vM), select_int(upper, vM, vB)
    xT, yT, xB, yB = X.take(vT), Y.take(vT), X.take(vB), Y.take(vB)
    xA, yA, xC, yC = X.take(vA), Y.take(vA), X.take(vC), Y.take(vC)
    # edge positions at the row. Both denominators are > 0: a face covers the row centres
    # ry with yT <= ry < yB, and the short edge taken is the one whose y range holds ry;
    # so u, v lie in [0, 1] (rounding is monotonic) with no clip or zero guard
    u = ry - yT
    u /= np.subtract(yB, yT, out=yB)
    v = ry - yA
    v /= np.subtract(yC, yA, out=yC)
    x_long = xB - xT
    x_long *= u
    x_long += xT
    x_short = xC - xA
    x_short *= v
    x_short += xA
    if gbuf.perspective:
        q = gbuf.inv_w
        q_long = (1 - u) * q.take(vT) + u * q.take(vB)
        q_short = (1 - v) * q.take(vA) + v * q.take(vC)
        u, v = u * q.take(vB) / q_long, v * q.take(vC) / q_short
    # per-mesh pair tables (3, F) are indexed by the corner opposite the pair: M for the
    # long edge, B for T->M and T for M->B
    i_long, i_short = iM, select_int(upper, iB, iT)
    tables = mesh.edge_tables if ctx.edge_tables is None else ctx.edge_tables
    ang, ver_e, isin_e = tables.angle.ravel(), tables.versine.ravel(), tables.inv_sin.ravel()
    th_long, th_short = ang.take(i_long), ang.take(i_short)
    h_tb, h_tm, h_mb = ver_e.take(i_long), ver_e.take(iB), ver_e.take(iT)   # pairs opposite M, B, T
    a0, a1 = _slerp_coefficients(u, th_long, isin_e.take(i_long), np.subtract(1.0, h_tb))
    b0, b1 = _slerp_coefficients(v, th_short, isin_e.take(i_short), np.subtract(1.0, ver_e.take(i_short)))
    vl = ctx.vertex_light
    l_long = a0 * vl.take(vT)
    l_long += np.multiply(a1, vl.take(vB), out=xT)
    l_short = b0 * vl.take(vA)
    l_short += np.multiply(b1, vl.take(vC), out=xA)
    if not gbuf.all_front:
        sign = gbuf.face_sign.take(rf)
        l_long *= sign
        l_short *= sign
    # the span angle between the two edge normals P = a0 nT + a1 nB and R (b0 nT + b1 nM
    # above M, b0 nM + b1 nB below), by Kahan's 2 atan2(|P - R|, |P + R|): acos(P . R) would
    # lose every digit below ~1e-8 rad. For unit corner normals a combination
    # X = xT nT + xM nM + xB nB has |X|^2 = (xT + xM + xB)^2 - 2 sum_{i<j} x_i x_j h_ij, with
    # h = 1 - n_i . n_j the per-mesh versine tables (the Gram form: no normal is gathered),
    # and the h terms carry small angles without cancellation. P and R are unit, so
    # |P + R|^2 = 4 - |P - R|^2, sin theta = |P - R| |P + R| / 2, cos theta = 1 - |P - R|^2 / 2.
    up = upper.astype(np.float64)
    low = np.subtract(1.0, up, out=yT)
    rT, rB = b0 * up, b1 * low                      # R's coefficients on nT, nM, nB
    rM = np.multiply(b1, up, out=up)
    rM += np.multiply(b0, low, out=yA)
    np.subtract(a0, rT, out=rT)                     # P - R = (xT, -rM, xB)
    np.subtract(a1, rB, out=rB)
    d2 = a0 + a1                                    # xT - rM + xB = (a0 + a1) - (b0 + b1)
    d2 -= b0
    d2 -= b1
    d2 *= d2
    g = rT * h_tm
    g += np.multiply(rB, h_mb, out=h_mb)
    g *= rM
    rT *= rB
    rT *= h_tb
    g -= rT
    g *= 2.0
    d2 += g
    # a span angle that rounds to 0 while P != R would lose the span's lerp limit (the
    # pass would return I_long); a tiny floor keeps it, and is exact when P = R (then
    # I_short = I_long and K = 0). Spans near pi take the vector path (below).
    np.maximum(d2, _SPAN_MIN_D2, out=d2)            # np.clip's values, in two cheaper passes
    np.minimum(d2, _SPAN_MAX_D2, out=d2)
    d = np.sqrt(d2)
    s2 = np.subtract(4.0, d2, out=g)                # |P + R|^2
    s_len = np.sqrt(s2, out=s2)
    half = np.arctan2(d, s_len)                     # theta / 2
    d *= s_len
    d *= 0.5                                        # sin theta
    inv_sin_s = np.divide(1.0, d, out=d)
    cos_s = d2
    cos_s *= -0.5
    cos_s += 1.0
    inv_width = inverse_or_zero(np.subtract(x_short, x_long, out=x_short))
    hard_run = half > 0.5 * _SLERP_GRAM_MAX_ANGLE
    if tables.max_angle > _SLERP_GRAM_MAX_ANGLE:              # the mesh has such edges
        hard_run |= th_long > _SLERP_GRAM_MAX_ANGLE
        hard_run |= th_short > _SLERP_GRAM_MAX_ANGLE
    # ---- per pixel, only the span slerp. s = s0 + x ds along the span; with
    # t = tan(s theta / 2) and r = 1 / (1 + t^2): sin(s theta) = 2 t r, cos(s theta) = 2 r - 1,
    # so I = c0 I_long + c1 I_short = 2 r (I_long + t K) - I_long, K = (I_short - cos theta
    # I_long) / sin theta (c1 = sin(s theta) / sin theta, c0 = cos(s theta) - cos theta c1)
    s0 = runs.col[ra:rb] + 0.5
    s0 -= x_long
    s0 *= inv_width
    # a chunk's span parameters are clipped if any of its runs' first or last leaves [0, 1]
    # (beyond rounding): each chunk's least and greatest, as ``min(s0.min(), s_last.min())``
    # and ``max(...)`` would take them, for all the group's chunks in four calls
    starts = np.array([c.a - ra for c in group])
    if runs.unit:                           # one-pixel runs: the first pixel is the last
        s_last = s0
    else:
        s_last = inv_width * (length - 1)
        s_last += s0
        for c in group:
            if c.unit:                      # as the chunk would have it: its s0 alone
                s_last[c.a - ra:c.b - ra] = s0[c.a - ra:c.b - ra]
    lo0, hi0 = np.minimum.reduceat(s0, starts), np.maximum.reduceat(s0, starts)
    if s_last is not s0:
        lo1, hi1 = np.minimum.reduceat(s_last, starts), np.maximum.reduceat(s_last, starts)
        lo0, hi0 = np.where(lo1 < lo0, lo1, lo0), np.where(hi1 > hi0, hi1, hi0)
    clipped = (lo0 < -_SPAN_TOLERANCE) | (hi0 > 1 + _SPAN_TOLERANCE)
    clipped = clipped.tolist()
    k = cos_s
    k *= l_long
    np.subtract(l_short, k, out=k)
    k *= inv_sin_s
    k *= 2.0
    l_twice = l_long * 2.0
    # the span slerp of the chunks taking the run-linear form: s theta / 2 is linear along
    # the run itself (the same operations as the chunk would apply, on the group's runs)
    if not gbuf.perspective and not all(clipped):
        s0_half = s0 * half
        if not runs.unit:
            inv_width_half = inv_width * half
    # on unit chunks a run is a pixel: unclipped, the group's pixels in one go
    lump = runs.unit and not gbuf.perspective and not any(clipped)
    for c, clip in zip([group[0]] if lump else group, clipped):
        lo, hi = (c.lo, group[-1].hi) if lump else (c.lo, c.hi)
        r = slice(0, rb - ra) if lump else slice(c.a - ra, c.b - ra)
        if clip or gbuf.perspective:
            s = c.repeat(inv_width[r])
            s *= c.offset
            s += c.repeat(s0[r])
            np.clip(s, 0.0, 1.0, out=s)
            if gbuf.perspective:
                ql, qs = c.repeat(q_long[r]), c.repeat(q_short[r])
                s = s * qs / ((1 - s) * ql + s * qs)
            s *= c.repeat(half[r])
            t = s
        elif c.unit:
            t = s0_half[r]                  # the chunk's own runs: updated in place below
        else:
            t = c.repeat(inv_width_half[r])
            t *= c.offset
            t += c.repeat(s0_half[r])
        t, rr = tan_terms(t)
        out = c.repeat(k[r]) if not lump else k
        out *= t
        out += c.repeat(l_twice[r]) if not lump else l_twice
        out *= rr
        np.subtract(out, c.repeat(l_long[r]) if not lump else l_long, out=values[lo:hi])
    return runs.pixels_of(np.flatnonzero(hard_run) + ra)


def _slerp_values(gbuf, ctx) -> tuple[np.ndarray, np.ndarray]:
    """Slerp intensities (n,) float64 of the covered pixels by the scalar run-length form,
    unclipped, and the indices (k,) intp of the pixels it leaves to the vector path."""
    values = np.empty(gbuf.runs.n)
    hard = [np.zeros(0, dtype=np.intp)]
    hard += [_slerp_group(gbuf, ctx, group, values) for group in gbuf.runs.groups(_GROUP_RUNS)]
    return values, np.concatenate(hard)


def shade_slerp(gbuf, ctx) -> ModeResult:
    """Equal-angle (slerp) interpolation in the scanline form.

    Slerp along the two edges the scanline crosses, then along the span
    (``slerp_normals`` is the explicit form; see the module docstring for how
    intensities are computed from the same quantities without vectors).

    This form depends on the triangle's orientation on screen: rotating a
    triangle on screen changes which edges a scanline crosses, and so the
    result (by up to ~1e-2 rad for vertex normals ~1 rad apart; docs/numerics.md).
    It is the classic generalisation of Phong's scanline walk, not the
    orientation-independent spherical average of Buss & Fillmore (2001).

    Antiparallel ends take an arc through the face normal; the count is in
    ``diagnostics["antiparallel_fallback"]`` (pixels where any of the three
    slerps used it).
    """
    values, hard = _slerp_values(gbuf, ctx)
    return finish_fast("slerp", gbuf, ctx, values, hard, slerp_normals, "antiparallel_fallback")


def _normals_under_effects(gbuf, ctx):
    normal, anti = slerp_normals(gbuf, ctx)
    return normal, {"antiparallel_fallback": int(anti.sum())}


register(ModeSpec(
    name="slerp", summary="equal-angle interpolation, scanline form (edges, then span)",
    shade=shade_slerp, needs={"vertex-dot-light", "edge-angles", "runs"}, per_pixel_normal=True,
    effects=PixelNormals(_normals_under_effects), order=2.0, default=True))
