"""Spherical shading: the weighted spherical average of the vertex normals (Buss &
Fillmore, "Spherical averages and applications to spherical splines and interpolation",
ACM TOG 2001), an equal-angle interpolation that, unlike the scanline ``slerp``, does not
depend on the triangle's orientation on screen. Explicit vectors at every pixel, solved
by a fixed-point iteration: slower than slerp.
"""

from __future__ import annotations

import numpy as np

from ..kernels import dot_soa, sin_cos
from .common import PHONG_MIN_LENGTH, clip_at_zero, finish, toward_viewer
from .registry import ModeResult, ModeSpec, PixelNormals, register

__all__ = ["shade_spherical", "spherical_average", "spherical_normals", "SPHERICAL_TOLERANCE",
           "SPHERICAL_MAX_ITERATIONS"]

#: The spherical average iterates each pixel until its step is shorter than this (radians):
#: the iteration converges linearly, so the error left is about the step / (1 - rate), under
#: 1e-13 rad even for the slowest pixels found (rate ~0.97).
SPHERICAL_TOLERANCE = 1e-15
#: At most this many fixed-point steps. Buss & Fillmore report 3 to 20 for typical spreads;
#: three vertex normals 1 to 3 rad apart took up to ~1500 on random tests (median 11 to 19),
#: so a fixed count (12 here before) left some pixels off by up to 0.65 rad. Pixels still
#: moving after the cap are counted (``diagnostics["unconverged"]``).
SPHERICAL_MAX_ITERATIONS = 2000


#: Pixels per slice of the iteration, each iterated and compacted on its own. A step has a
#: few dozen (m,) temporaries: at this size they stay in L2, where over all the covered pixels
#: at once every step would stream them through memory.
_SLICE = 1 << 14
#: The pixels still iterating are compacted (their state copied to fresh, shorter arrays)
#: only once this share of the slice's rows has converged: a compaction copies 16 arrays, a
#: step computes some 150 operations, so copying after every step that sees a pixel finish
#: cost more than carrying the finished ones along for a few steps (their results are taken
#: at the step they finish and the rest of their iterating is discarded).
_COMPACT_SHARE = 0.25


def _divide_or_zero(x: np.ndarray, length: np.ndarray) -> np.ndarray:
    """``x / length`` in place in ``x``, and 0 where ``length`` is not > 0: the values of
    ``np.divide(x, length, out=zeros, where=length > 0)``, bit for bit, without the masked
    divide (``length`` is a square root, so > 0 fails only where it is 0 or NaN: rare)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        np.divide(x, length, out=x)
    if not length.min() > 0:                   # a 0 (or NaN) length somewhere
        x[~(length > 0)] = 0.0
    return x


def _start(corner, w, fallback):
    """The normalised lerp of one slice, in structure of arrays: three (m,) float64
    components and the (m,) bool of rows that took ``fallback``.

    The same values, bit for bit, as ``np.einsum("kn,knd->nd", weights, normals)`` and then
    ``kernels.normalize(..., min_length=PHONG_MIN_LENGTH)`` gave on (m, 3) rows (this pass
    computed them so before): that einsum sums ((0 + w0 n0) + w1 n1) + w2 n2, and
    normalize's row dot ``einsum("ij,ij->i")`` sums (u0^2 + u2^2) + u1^2 (both checked on
    millions of rows, zeros and signed zeros included); the max of |v| is exact in any order.
    """
    lerp = []
    for c in range(3):
        x = w[0] * corner[0][c]
        x += 0.0                               # einsum's sum starts from 0 (so -0 becomes +0)
        x += w[1] * corner[1][c]
        x += w[2] * corner[2][c]
        lerp.append(x)
    m = np.maximum(np.abs(lerp[0]), np.abs(lerp[1]))
    np.maximum(m, np.abs(lerp[2]), out=m)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        u = [x / m for x in lerp]
        n = u[0] * u[0]
        n += u[2] * u[2]
        n += u[1] * u[1]
        np.sqrt(n, out=n)
        length = m * n
        q = [np.divide(x, n, out=x) for x in u]
    ok = np.isfinite(length)
    ok &= length > PHONG_MIN_LENGTH
    for x in q:
        ok &= np.isfinite(x)
    short = ~ok
    if short.any():
        idx = np.flatnonzero(short)
        fb = fallback(idx)
        for c in range(3):
            q[c][idx] = fb[:, c]
    return q, short


def _iterate(q, corner, w, fallback, max_iterations: int, tolerance: float):
    """Buss & Fillmore's fixed point for one slice, from ``q`` (three (m,) float64, updated in
    place to the limit); returns the (m,) bool of rows still moving after ``max_iterations``.

    Each row is iterated until its step is shorter than ``tolerance`` (or its iterate has no
    direction, when it takes ``fallback``), and its result is the iterate of that step. Rows
    that have finished are carried along (their further iterates discarded) until a share
    ``_COMPACT_SHARE`` of the rows has, and then compacted away. Every operation is the one
    this pass did before on each row (``kernels.dot_soa``'s sums, Kahan's angle of
    ``kernels.angle_between_soa``, ``sin_cos``), in place where it can be.
    """
    m = q[0].size
    out = q
    active = np.arange(m)                     # the slice's row of each row iterated
    live = np.ones(m, dtype=bool)             # ... and whether it is still iterating
    n_live = m
    q = [x.copy() for x in q]
    for _ in range(max_iterations):
        if not n_live:
            break
        step = None
        for k in range(3):
            nk = corner[k]
            d = nk[0] * q[0]
            d += nk[1] * q[1]
            d += nk[2] * q[2]
            perp = []                                                    # tangent part at q
            for c in range(3):
                t = d * q[c]
                perp.append(np.subtract(nk[c], t, out=t))
            length = perp[0] * perp[0]
            length += perp[1] * perp[1]
            length += perp[2] * perp[2]
            np.sqrt(length, out=length)
            # log_q(n_k) = theta perp / |perp|, theta by Kahan's atan2 (accurate near 0 and
            # pi); where perp vanishes, n_k = q and the log is 0
            diff = q[0] - nk[0]
            dd = diff * diff
            for c in (1, 2):
                np.subtract(q[c], nk[c], out=diff)
                diff *= diff
                dd += diff
            np.add(q[0], nk[0], out=diff)
            ss = diff * diff
            for c in (1, 2):
                np.add(q[c], nk[c], out=diff)
                diff *= diff
                ss += diff
            np.sqrt(dd, out=dd)
            np.sqrt(ss, out=ss)
            theta = np.arctan2(dd, ss, out=dd)
            theta *= 2.0
            theta *= w[k]
            scale = _divide_or_zero(theta, length)
            if step is None:                  # the sum starts from 0 (0 + x: -0.0 becomes +0.0)
                step = [np.add(np.multiply(scale, perp[c], out=perp[c]), 0.0, out=perp[c]) for c in range(3)]
            else:
                for c in range(3):
                    perp[c] *= scale
                    step[c] += perp[c]
        length = dot_soa(step, step)
        np.sqrt(length, out=length)
        # exp_q(step) = cos|step| q + sin|step| step / |step|
        sin, cos = sin_cos(length)
        g = _divide_or_zero(sin, length)
        for c in range(3):
            q[c] *= cos
            step[c] *= g
            q[c] += step[c]
        norm = dot_soa(q, q)
        np.sqrt(norm, out=norm)
        # a step that finishes no row (the first few, usually) needs no test per row
        done = length < tolerance if length.min() < tolerance else None
        if norm.min() > 0 and np.isfinite(norm.max()):     # the common case: every iterate has a direction
            for x in q:
                x /= norm
        else:
            ok = np.isfinite(norm) & (norm > 0)
            with np.errstate(divide="ignore", invalid="ignore"):
                for x in q:
                    x /= norm
            bad = np.flatnonzero(~ok)
            fb = fallback(active[bad])
            for c in range(3):
                q[c][bad] = fb[:, c]
            done = ~ok if done is None else done | ~ok
        if done is None:
            continue
        done &= live
        finished = np.flatnonzero(done)
        if finished.size:
            rows = active[finished]
            for c in range(3):
                out[c][rows] = q[c][finished]
            live[finished] = False
            n_live -= finished.size
            if n_live and live.size - n_live >= _COMPACT_SHARE * live.size:
                keep = np.flatnonzero(live)
                active = active[keep]
                q = [x[keep] for x in q]
                corner = [[x[keep] for x in nk] for nk in corner]
                w = [x[keep] for x in w]
                live = np.ones(keep.size, dtype=bool)
    keep = np.flatnonzero(live)                      # the cap reached: the last iterate
    unconverged = np.zeros(m, dtype=bool)
    if keep.size:
        rows = active[keep]
        for c in range(3):
            out[c][rows] = q[c][keep]
        unconverged[rows] = True
    return unconverged


def _average(n: int, inputs, fallback, max_iterations: int, tolerance: float):
    """The spherical average of n rows, slice by slice: ``inputs(sl)`` gives a slice's corner
    normals ``[k][axis]`` and weights ``[k]``, each (m,) float64, and ``fallback(idx)`` the
    (k, 3) fallback of rows ``idx`` (k,) intp. Returns (n, 3) float64 and two (n,) bool
    (see ``spherical_average``)."""
    q = np.empty((n, 3))
    short = np.zeros(n, dtype=bool)
    unconverged = np.zeros(n, dtype=bool)
    for a in range(0, n, _SLICE):
        sl = slice(a, min(a + _SLICE, n))
        corner, w = inputs(sl)

        def fb(idx, a=a):
            return fallback(idx + a)

        qs, short[sl] = _start(corner, w, fb)
        unconverged[sl] = _iterate(qs, corner, w, fb, max_iterations, tolerance)
        for c in range(3):
            q[sl, c] = qs[c]
    return q, short, unconverged


def spherical_average(normals: np.ndarray, weights: np.ndarray, fallback: np.ndarray,
                      max_iterations: int = SPHERICAL_MAX_ITERATIONS, tolerance: float = SPHERICAL_TOLERANCE):
    """Weighted spherical average of unit vectors (Buss & Fillmore, "Spherical averages and
    applications to spherical splines and interpolation", ACM TOG 2001).

    Starting from the normalised lerp, iterate q <- exp_q(sum_k w_k log_q(n_k)) until the step
    is shorter than ``tolerance``, pixel by pixel (the converged pixels leave the iteration, so
    a few slow ones do not keep the rest going); for two vectors the limit is exactly slerp,
    and it depends only on the weights, not on how the triangle lies on screen.

    Parameters
    ----------
    normals : (3, n, 3) float64 unit vectors; weights : (3, n) float64; fallback : (n, 3) or (3,).

    Returns
    -------
    q : (n, 3) float64 unit
    short : (n,) bool, where the starting lerp had no direction
    unconverged : (n,) bool, where the step was still ``tolerance`` or longer after
        ``max_iterations`` steps
    """
    normals, weights = np.asarray(normals, dtype=np.float64), np.asarray(weights, dtype=np.float64)
    n = normals.shape[1]
    fb = np.broadcast_to(np.asarray(fallback, dtype=np.float64), (n, 3))

    def inputs(sl):                 # structure of arrays: components as contiguous rows
        return ([[np.ascontiguousarray(normals[k, sl, c]) for c in range(3)] for k in range(3)],
                [np.ascontiguousarray(weights[k, sl]) for k in range(3)])

    return _average(n, inputs, lambda idx: fb[idx], max_iterations, tolerance)


def spherical_normals(gbuf, ctx):
    """Spherical-average normals (n, 3) at every covered pixel, flipped on back faces; a (n,)
    bool of pixels whose starting lerp had no direction, and one of pixels that had not
    converged (see ``spherical_average``).

    The corner normals are gathered slice by slice as components (``Mesh.vertex_normals_t``),
    and the face normals only for the rare pixels that fall back to them."""
    vnt, corners, weights = ctx.mesh.vertex_normals_t, gbuf.corners, gbuf.weights
    face_normals, face = ctx.mesh.face_normals, gbuf.face

    def inputs(sl):
        return ([[vnt[c].take(corners[k, sl]) for c in range(3)] for k in range(3)],
                [np.ascontiguousarray(weights[k, sl]) for k in range(3)])

    n, short, unconverged = _average(face.size, inputs, lambda idx: np.take(face_normals, face[idx], axis=0),
                                     SPHERICAL_MAX_ITERATIONS, SPHERICAL_TOLERANCE)
    return toward_viewer(gbuf, n), short, unconverged


def shade_spherical(gbuf, ctx) -> ModeResult:
    """The spherical weighted average of the vertex normals (Buss & Fillmore 2001): an
    equal-angle interpolation that, unlike the scanline ``slerp``, does not depend on the
    triangle's orientation on screen. Explicit vectors at every pixel: slower than slerp."""
    n, short, unconverged = spherical_normals(gbuf, ctx)
    values = clip_at_zero(n @ ctx.light)
    return finish("spherical", gbuf, values, n if ctx.want_normals else None,
                   short_normal_fallback=int(short.sum()), unconverged=int(unconverged.sum()))


def _normals_under_effects(gbuf, ctx):
    normal, short, unconverged = spherical_normals(gbuf, ctx)
    return normal, {"short_normal_fallback": int(short.sum()), "unconverged": int(unconverged.sum())}


register(ModeSpec(
    name="spherical",
    summary="equal-angle interpolation as the spherical weighted average (Buss & Fillmore 2001), "
            "independent of the triangle's orientation on screen",
    shade=shade_spherical, needs={"face-normals", "weights"}, per_pixel_normal=True,
    effects=PixelNormals(_normals_under_effects, needs={"weights", "face-normals"}), order=2.0,
    default=False))                              # 20x the others' time: in "all", not in the default set
