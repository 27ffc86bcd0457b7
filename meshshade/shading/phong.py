"""Phong shading (Phong 1975): the vertex normals interpolated component by component,
then renormalised, and lit per pixel.

Intensities without vectors: I = (sum w_k N_k . L) / |sum w_k N_k| -- Duff's identity
(1979). Along a run (one face, one row) the lerped normal is N0 + x dN, so N . L is
linear and |N|^2 quadratic in the pixel offset x, both set up once per run. Pixels whose
lerped normal is short (s < 0.1, where that squared length loses digits) take the
explicit vector path (``phong_normals``), which also gives the per-pixel normals when a
metric or output asks for them.
"""

from __future__ import annotations

import numpy as np

from ..kernels import normalize
from .common import PHONG_MIN_LENGTH, corner_normals, finish_fast, toward_viewer
from .registry import ModeResult, ModeSpec, PixelNormals, register

__all__ = ["shade_phong", "phong_normal", "phong_normals"]

#: Below this squared length the run-quadratic form of |lerp|^2 loses more than
#: ~1e-14 relative accuracy, so those pixels use the explicit vector path.
_PHONG_GRAM_MIN_S2 = 1e-2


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


def phong_normals(gbuf, ctx, idx: np.ndarray | None = None):
    """Explicit Phong normals of the covered pixels ``idx`` (k,) intp (all when None).

    The lerp of the corner normals with the clamped weights (``GBuffer.weights_at``),
    renormalised (``phong_normal``), flipped toward the viewer on back faces; the face
    normal where the lerp is shorter than ``PHONG_MIN_LENGTH``.

    Returns
    -------
    normal : (k, 3) float64, unit.
    short : (k,) bool, where the face-normal fallback was used.
    """
    sel = slice(None) if idx is None else idx
    weights = gbuf.weights if idx is None else gbuf.weights_at(idx)
    # the face-normal fallback only where the lerp is short (rare): no per-mesh table for it
    n, short = phong_normal(corner_normals(gbuf, ctx, idx), weights, np.zeros(3))
    if short.any():
        n[short] = ctx.mesh.face_normals_of(gbuf.face[sel][short])
    return toward_viewer(gbuf, n, idx), short


#: Runs whose per-run set-up is done in one go: consecutive run chunks are grouped up to
#: this many runs. Where runs are one or two pixels (fine meshes), a chunk holds
#: ``RUN_CHUNK_RUNS`` runs and the set-up's ~50 NumPy calls a chunk on arrays of that size
#: cost about as much in call overhead as in arithmetic; four times as many runs keep the
#: set-up's few in-place temporaries in L2 and took 0.85x the time at 1M triangles.
_GROUP_RUNS = 1 << 15


def _phong_group(gbuf, ctx, group, values) -> list[np.ndarray]:
    """Phong intensities of a group of consecutive run chunks by Duff's identity, into
    ``values`` (n,) float64 (the covered pixels of the G-buffer); returns a list of (k,) intp
    indices (into the covered pixels) of pixels whose lerped normal is too short for the
    quadratic form.

    The per-run set-up is done once for the group's runs, the per-pixel expansion chunk by
    chunk (its ``offset`` and ``index`` are the chunk's); every value is computed from its own
    run and pixel alone, so the grouping does not change a bit.
    """
    runs, vnt, light = gbuf.runs, ctx.mesh.vertex_normals_t, ctx.light
    ra, rb = group[0].a, group[-1].b
    vid = runs.vid[:, ra:rb]
    w1, w2 = runs.w1[ra:rb], runs.w2[ra:rb]
    q = [gbuf.inv_w.take(vid[k]) for k in range(3)] if gbuf.perspective else None
    # per run: N0 + x dN by axis, and the dot products |N0|^2, 2 N0 . dN, |dN|^2,
    # L . N0, L . dN summed axis by axis; one-pixel runs (unit chunks) need only N0's.
    # Every step is RunFields.lerp's operation in its order, in place where an input is
    # this function's own temporary (the same bits, fewer fresh arrays)
    step = not runs.unit
    if step:
        dw1, dw2 = runs.dw1[ra:rb], runs.dw2[ra:rb]
    for axis in range(3):
        c0, c1, c2 = (vnt[axis].take(vid[k]) for k in range(3))
        if q is not None:
            c0 *= q[0]
            c1 *= q[1]
            c2 *= q[2]
        e1 = np.subtract(c1, c0, out=c1)
        e2 = np.subtract(c2, c0, out=c2)
        n0 = e1 * w1
        n0 += c0
        n0 += np.multiply(e2, w2, out=c0)
        if step:
            e1 *= dw1
            e2 *= dw2
            dn = np.add(e1, e2, out=e1)
        la = light[axis]
        if axis == 0:                                # the sums start from the first axis
            d0 = la * n0
            if step:
                dd, b2 = la * dn, n0 * dn
                cc = np.multiply(dn, dn, out=dn)
            a = np.multiply(n0, n0, out=n0)
            continue
        d0 += np.multiply(n0, la, out=e2)
        if step:
            dd += np.multiply(dn, la, out=c2)
            b2 += np.multiply(n0, dn, out=c2)
            dn *= dn
            cc += dn
        n0 *= n0
        a += n0
    if not gbuf.all_front:
        sign = gbuf.face_sign.take(runs.face[ra:rb])
        d0 *= sign
        if step:
            dd *= sign
    if step:
        b2 *= 2.0
    hard = []
    # on unit chunks a run is a pixel: the group's pixels are its runs, in one go
    for c in group if step else [group[0]]:
        lo, hi = (c.lo, c.hi) if step else (c.lo, group[-1].hi)
        out = values[lo:hi]
        r = slice(c.a - ra, c.b - ra)
        if not step:
            v, s2 = d0, a
        elif c.unit:                                  # one-pixel runs: x = 0, D0 and a alone
            v, s2 = d0[r], a[r]
        else:
            # N . L = D0 + x dD and s^2 by Horner in the offset x, per pixel
            v = c.repeat(dd[r])
            v *= c.offset
            v += c.repeat(d0[r])
            s2 = c.repeat(cc[r])
            s2 *= c.offset
            s2 += c.repeat(b2[r])
            s2 *= c.offset
            s2 += c.repeat(a[r])
        threshold = _PHONG_GRAM_MIN_S2
        if gbuf.perspective:                              # compare the true s^2 = |M|^2 / Q^2
            threshold = _PHONG_GRAM_MIN_S2 * gbuf.perspective_q[lo:hi] ** 2
            short = s2 < threshold
        else:
            # one reduction finds the (rare) chunks with a short normal; a NaN fails the
            # test too, so such a chunk takes the per-pixel comparison
            short = None if s2.min() >= threshold else s2 < threshold
        if short is not None and short.any():
            hard.append(np.flatnonzero(short) + lo)
            np.maximum(s2, threshold, out=s2)
        np.divide(v, np.sqrt(s2, out=s2), out=out)
    return hard


def _phong_values(gbuf, ctx) -> tuple[np.ndarray, np.ndarray]:
    """Phong intensities (n,) float64 of the covered pixels by the run form, unclipped, and
    the indices (k,) intp of the pixels it leaves to the vector path."""
    values = np.empty(gbuf.runs.n)
    hard = [np.zeros(0, dtype=np.intp)]
    for group in gbuf.runs.groups(_GROUP_RUNS):
        hard += _phong_group(gbuf, ctx, group, values)
    return values, np.concatenate(hard)


def shade_phong(gbuf, ctx) -> ModeResult:
    """Phong normal interpolation: lerp the vertex normals, renormalise, light.

    Intensities use Duff's identity, I = I_G_signed / s, with s the lerped
    normal's length. Along a run the lerped normal is N0 + x dN (x the pixel's
    offset in the run), so per pixel N . L = D0 + x dD and s^2 = a + x (2b + c x)
    with a = |N0|^2, b = N0 . dN, c = |dN|^2, all set up once per run. In
    perspective, sum_k w_k N_k / z_k is screen-linear and has the same direction.
    Pixels with s < 0.1 (where s^2 would lose digits), and pixels of thin faces
    (``meshshade.raster.THIN_FACE``, whose plane weights are ill-conditioned), use the
    explicit lerp with the clamped weights. Where
    the lerped normal is shorter than ``PHONG_MIN_LENGTH`` (exactly antiparallel
    vertex normals), the face normal is used; the count is in
    ``diagnostics["short_normal_fallback"]``.
    """
    values, hard = _phong_values(gbuf, ctx)
    if gbuf.thin_pixels.size:              # thin faces: per pixel, with the clamped weights
        hard = np.union1d(hard, gbuf.thin_pixels)
    return finish_fast("phong", gbuf, ctx, values, hard, phong_normals, "short_normal_fallback")


def _normals_under_effects(gbuf, ctx):
    normal, short = phong_normals(gbuf, ctx)
    return normal, {"short_normal_fallback": int(short.sum())}


register(ModeSpec(
    name="phong", summary="Phong normal interpolation: components interpolated, then renormalised",
    shade=shade_phong, needs={"runs"}, per_pixel_normal=True,
    normal_needs={"weights"},                    # the explicit normals use the per-pixel weights
    effects=PixelNormals(_normals_under_effects, needs={"weights"}), order=2.0, default=True))
