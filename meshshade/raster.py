"""Vectorised NumPy scanline rasterizer and the G-buffer it produces.

Design (``../shared/PERFORMANCE.md``): spans per (triangle, row), fragments per
span, both generated with ``np.repeat``/``cumsum`` and no Python loop over
triangles or pixels; z-resolve with one ``np.minimum.at`` into a packed
``uint64`` buffer (float32 depth bits high, face id low); interpolation
weights computed afterwards, for the winning pixels only (deferred shading).

Fill rule: pixel centres (i + 0.5, j + 0.5) are sampled. In raster
coordinates (x right, y down; world-CCW faces appear clockwise) the rule is
top-left: a centre exactly on a horizontal top edge or on a left edge is
inside, one on a bottom or right edge is outside. Rows are taken on the
half-open interval [y_min, y_max) and columns on [x_left, x_right); the column
bounds are fixed with each edge's exact edge function, evaluated from the
edge's upper endpoint, so two triangles that share an edge compute identical
values and neither double-cover nor leave a crack.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from functools import cached_property

import numexpr as ne
import numpy as np

__all__ = ["GBuffer", "rasterize", "fragments", "RasterStats"]

_EMPTY = np.uint64(0xFFFFFFFFFFFFFFFF)
_LOW32 = np.uint64(0xFFFFFFFF)

#: Triangles set up at once, and fragments generated at once: these bound the
#: rasterizer's temporary memory whatever the mesh size (PERFORMANCE.md:
#: batches of triangles, folded into one packed z-buffer, give the same image).
FACE_BATCH = 1 << 18
FRAGMENT_BATCH = 1 << 21


@dataclass(frozen=True)
class RasterStats:
    """Counts from one rasterization (for diagnostics and tests)."""

    faces_in: int
    faces_degenerate: int
    faces_culled: int
    spans: int
    fragments: int


@dataclass(frozen=True, eq=False)
class GBuffer:
    """Everything the shading passes need, and nothing they do not.

    Per-pixel fields are flat, over the ``n`` covered pixels only, sorted by
    pixel index (structure of arrays). Image-shaped fields are (H, W) and are
    built on first use only (the shading passes never need them).

    Attributes
    ----------
    face_id : (H, W) int64, lazy
        Triangle drawn at each pixel, -1 = background.
    depth : (H, W) float32, lazy
        View-space depth of the visible surface, ``inf`` for background.
    mask : (H, W) bool, lazy
        Coverage.
    pixel : (n,) intp
        Flat (row-major) indices of the covered pixels.
    rows, cols : (n,) intp
        Their row and column.
    face : (n,) intp
        Triangle per covered pixel.
    corners : (3, n) intp, lazy
        Vertex indices of that triangle (the fast shading passes gather
        per-face tables by ``face`` instead).
    weights : (3, n) float64
        Interpolation weights of the three corners: barycentric at the pixel
        centre, clamped to >= 0 and renormalised; perspective-correct for a
        perspective camera.
    face_sign : (F,) float64
        +1 for front-facing triangles, -1 for back-facing ones drawn two-sided
        (their normals are flipped toward the viewer).
    xy : (V, 2) float64
        Raster positions of the vertices (for scanline-form modes).
    inv_w : (V,) float64
        1 / view depth of the vertices (perspective), ones (orthographic).
    view_depth : (V,) float64
        View depth of the vertices.
    faces : (F, 3) intp
    perspective : bool
    size : (W, H)
    stats : RasterStats
    culled : bool
        Back faces were culled (so every drawn triangle is front-facing).
    """

    pixel: np.ndarray
    face: np.ndarray
    weights: np.ndarray
    face_sign: np.ndarray
    xy: np.ndarray
    inv_w: np.ndarray
    view_depth: np.ndarray
    faces: np.ndarray
    perspective: bool
    size: tuple
    rows: np.ndarray
    cols: np.ndarray
    stats: RasterStats
    culled: bool = False

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape (H, W)."""
        return self.size[1], self.size[0]

    @cached_property
    def face_id(self) -> np.ndarray:
        out = np.full(self.size[0] * self.size[1], -1, dtype=np.int64)
        out[self.pixel] = self.face
        return out.reshape(self.shape)

    @cached_property
    def corners(self) -> np.ndarray:
        ft = np.ascontiguousarray(self.faces.T)
        return np.stack([ft[0][self.face], ft[1][self.face], ft[2][self.face]])

    @cached_property
    def mask(self) -> np.ndarray:
        out = np.zeros(self.size[0] * self.size[1], dtype=bool)
        out[self.pixel] = True
        return out.reshape(self.shape)

    @cached_property
    def depth(self) -> np.ndarray:
        # the weights are perspective-correct when the camera is, so view depth
        # interpolates linearly with them in both projections
        w, c = self.weights, self.corners
        d = w[0] * self.view_depth[c[0]] + w[1] * self.view_depth[c[1]] + w[2] * self.view_depth[c[2]]
        out = np.full(self.size[0] * self.size[1], np.inf, dtype=np.float32)
        out[self.pixel] = d
        return out.reshape(self.shape)

    @cached_property
    def all_front(self) -> bool:
        """True when every drawn triangle is front-facing (no normal needs flipping)."""
        if self.culled or bool(np.all(self.face_sign > 0)):
            return True
        return bool(np.all(self.face_sign[self.face] > 0))

    def scatter(self, values: np.ndarray, background: float = 0.0) -> np.ndarray:
        """Place per-pixel ``values`` (n,) or (n, k) into an (H, W) or (H, W, k) float64 image."""
        h, w = self.shape
        out = np.full((h * w,) + values.shape[1:], background, dtype=np.float64)
        out[self.pixel] = values
        return out.reshape((h, w) + values.shape[1:])


def _edge(ax, ay, bx, by, px, py):
    """Edge function of p against the edge a -> b (a = upper endpoint).

    Positive when p lies right of the edge (larger x at p's row). Always called
    with the edge's upper endpoint first, so shared edges agree bit for bit.
    """
    return (px - ax) * (by - ay) - (py - ay) * (bx - ax)


@dataclass(frozen=True)
class _FaceSetup:
    """Per-face raster set-up, float64: corner coordinates (3, F) and doubled signed area."""

    x: np.ndarray
    y: np.ndarray
    area2: np.ndarray


def _face_setup(xy, faces_t) -> _FaceSetup:
    x = np.stack([xy[:, 0][faces_t[k]] for k in range(3)])   # (3, F), 1-D gathers
    y = np.stack([xy[:, 1][faces_t[k]] for k in range(3)])
    # relative to vertex 0 (NUMERICS.md: float64 set-up relative to one vertex)
    area2 = (x[1] - x[0]) * (y[2] - y[0]) - (x[2] - x[0]) * (y[1] - y[0])
    return _FaceSetup(x, y, area2)


def _sort3(y, x):
    """Sort three (y, x) corner columns by y with a stable 3-element network."""
    (ya, yb, yc), (xa, xb, xc) = y, x
    s = ya > yb
    ya, yb, xa, xb = np.where(s, yb, ya), np.where(s, ya, yb), np.where(s, xb, xa), np.where(s, xa, xb)
    s = yb > yc
    yb, yc, xb, xc = np.where(s, yc, yb), np.where(s, yb, yc), np.where(s, xc, xb), np.where(s, xb, xc)
    s = ya > yb
    ya, yb, xa, xb = np.where(s, yb, ya), np.where(s, ya, yb), np.where(s, xb, xa), np.where(s, xa, xb)
    return (ya, yb, yc), (xa, xb, xc)


def fragments(xy: np.ndarray, depth01: np.ndarray, faces: np.ndarray, size, cull_back: bool = False,
              setup: _FaceSetup | None = None):
    """Generate fragments in bounded batches.

    Parameters
    ----------
    xy : (V, 2) float64 raster coordinates.
    depth01 : (V,) float64 depth in [0, 1], affine in screen space.
    faces : (F, 3) integer vertex indices.
    size : (W, H)
    cull_back : bool
        Drop triangles that are back-facing on the raster.

    Yields
    ------
    pixel : (k,) intp flat pixel index; face : (k,) intp; depth : (k,) float64
        One batch of fragments at a time. The final item yielded is a
        ``RasterStats``.
    """
    width, height = size
    faces = np.asarray(faces, dtype=np.intp)
    faces_t = np.ascontiguousarray(faces.T)
    if setup is None:
        setup = _face_setup(xy, faces_t)
    n_deg = n_cull = n_spans = n_frags = 0
    for start in range(0, len(faces), FACE_BATCH):
        stop = min(start + FACE_BATCH, len(faces))
        area2 = setup.area2[start:stop]
        x, y = setup.x[:, start:stop], setup.y[:, start:stop]
        d = np.stack([depth01[faces_t[k, start:stop]] for k in range(3)])
        finite = np.isfinite(area2) & np.all(np.isfinite(d), axis=0)
        degenerate = ~finite | (area2 == 0)
        keep = ~degenerate
        if cull_back:
            culled = keep & (area2 > 0)          # front-facing is area2 < 0 on the y-down raster
            n_cull += int(culled.sum())
            keep &= ~culled
        n_deg += int(degenerate.sum())
        # rows whose centres lie in [y_min, y_max): drop faces that cover no row first
        with np.errstate(invalid="ignore"):
            j0 = np.clip(np.ceil(np.minimum(np.minimum(y[0], y[1]), y[2]) - 0.5), 0, height)
            j1 = np.clip(np.ceil(np.maximum(np.maximum(y[0], y[1]), y[2]) - 0.5), 0, height)
        keep &= j1 > j0
        fid = np.flatnonzero(keep)
        if fid.size == 0:
            continue
        x, y, d = x[:, fid], y[:, fid], d[:, fid]
        j0, j1 = j0[fid].astype(np.intp), j1[fid].astype(np.intp)
        # sort corners by y: T (top), M (middle), B (bottom)
        (yT, yM, yB), (xT, xM, xB) = _sort3(y, x)
        # is M right of the long edge T->B? then the long edge bounds spans on the left
        long_left = _edge(xT, yT, xB, yB, xM, yM) > 0
        # depth plane, relative to vertex 0
        ex1, ey1 = x[1] - x[0], y[1] - y[0]
        ex2, ey2 = x[2] - x[0], y[2] - y[0]
        dd1, dd2 = d[1] - d[0], d[2] - d[0]
        den = area2[fid]
        gx = (ey2 * dd1 - ey1 * dd2) / den
        gy = (ex1 * dd2 - ex2 * dd1) / den
        tri = fid
        x, y, d = x.T, y.T, d.T                                    # (f, 3) views
        rows = j1 - j0
        total_rows = int(rows.sum())
        if total_rows == 0:
            continue
        # ---- spans: one per (triangle, row)
        s_tri = np.repeat(np.arange(len(tri)), rows)
        first = np.cumsum(rows) - rows
        s_row = j0[s_tri] + (np.arange(total_rows) - first[s_tri])
        yc = s_row + 0.5
        upper = yc < yM[s_tri]
        # short edge: T->M above the middle vertex, M->B below
        sax = np.where(upper, xT[s_tri], xM[s_tri])
        say = np.where(upper, yT[s_tri], yM[s_tri])
        sbx = np.where(upper, xM[s_tri], xB[s_tri])
        sby = np.where(upper, yM[s_tri], yB[s_tri])
        lax, lay, lbx, lby = xT[s_tri], yT[s_tri], xB[s_tri], yB[s_tri]
        ll = long_left[s_tri]
        Lax, Lay, Lbx, Lby = (np.where(ll, a, b) for a, b in ((lax, sax), (lay, say), (lbx, sbx), (lby, sby)))
        Rax, Ray, Rbx, Rby = (np.where(ll, b, a) for a, b in ((lax, sax), (lay, say), (lbx, sbx), (lby, sby)))
        with np.errstate(divide="ignore", invalid="ignore"):
            xl = Lax + (yc - Lay) * ((Lbx - Lax) / (Lby - Lay))
            xr = Rax + (yc - Ray) * ((Rbx - Rax) / (Rby - Ray))
        xl = np.nan_to_num(xl, nan=0.0, posinf=width + 1.0, neginf=-1.0)
        xr = np.nan_to_num(xr, nan=0.0, posinf=width + 1.0, neginf=-1.0)
        # first inside column: centre on or right of the left edge (E >= 0)
        i0 = np.ceil(np.clip(xl, -1.0, width + 1.0) - 0.5)
        i0 -= _edge(Lax, Lay, Lbx, Lby, i0 - 0.5, yc) >= 0         # pixel i0-1 is inside too
        i0 += _edge(Lax, Lay, Lbx, Lby, i0 + 0.5, yc) < 0          # pixel i0 is outside
        # first outside column: centre on or right of the right edge (E >= 0)
        i1 = np.ceil(np.clip(xr, -1.0, width + 1.0) - 0.5)
        i1 += _edge(Rax, Ray, Rbx, Rby, i1 + 0.5, yc) < 0          # pixel i1 is still inside
        i1 -= _edge(Rax, Ray, Rbx, Rby, i1 - 0.5, yc) >= 0         # pixel i1-1 is outside
        i0 = np.clip(i0, 0, width).astype(np.intp)
        i1 = np.clip(i1, 0, width).astype(np.intp)
        cols = np.maximum(i1 - i0, 0)
        n_spans += total_rows
        # ---- fragments, in bounded batches of spans
        ends = np.cumsum(cols)
        n_total = int(ends[-1])
        n_frags += n_total
        if n_total == 0:
            continue
        s_face = (fid + start)[s_tri]
        s_d0 = (d[:, 0][s_tri] + gx[s_tri] * (i0 + 0.5 - x[:, 0][s_tri]) + gy[s_tri] * (yc - y[:, 0][s_tri]))
        s_gx = gx[s_tri]
        s_pix0 = s_row * width + i0
        cut = np.searchsorted(ends, np.arange(FRAGMENT_BATCH, n_total, FRAGMENT_BATCH))
        bounds = np.unique(np.concatenate([[0], cut, [len(cols)]]))
        for a, b in zip(bounds[:-1], bounds[1:]):
            c = cols[a:b]
            k = int(c.sum())
            if k == 0:
                continue
            # fragment j of span i sits at offset j - first[i]; repeat per-span
            # values once each instead of gathering per fragment (PERFORMANCE.md)
            first = np.cumsum(c) - c
            ramp = np.arange(k, dtype=np.intp)
            pix = np.repeat(s_pix0[a:b] - first, c)
            pix += ramp
            step = np.repeat(s_gx[a:b], c)
            dep = np.repeat(s_d0[a:b] - s_gx[a:b] * first, c)
            dep += step * ramp
            yield pix, np.repeat(s_face[a:b], c), dep
    yield RasterStats(faces_in=len(faces), faces_degenerate=n_deg, faces_culled=n_cull,
                      spans=n_spans, fragments=n_frags)


def rasterize(xy: np.ndarray, depth01: np.ndarray, inv_w: np.ndarray, view_depth: np.ndarray,
              faces: np.ndarray, size, cull_back: bool = False, perspective: bool = False) -> GBuffer:
    """Rasterize triangles into a ``GBuffer``.

    Parameters
    ----------
    xy : (V, 2) float64
        Raster coordinates (x right, y down, pixels).
    depth01 : (V,) float64
        Depth in [0, 1], affine in screen space; fragments outside [0, 1] are
        clipped (the near and far planes).
    inv_w : (V,) float64
        1 / view depth (perspective) or ones (orthographic).
    view_depth : (V,) float64
        View-space depth, interpolated into ``GBuffer.depth``.
    faces : (F, 3) int
    size : (W, H)
    cull_back : bool
        Cull back faces (only for closed, consistently wound meshes with the
        camera outside; everything else is drawn two-sided).
    perspective : bool
        Make the weights perspective-correct.

    Returns
    -------
    GBuffer
    """
    width, height = size
    faces = np.asarray(faces, dtype=np.intp)
    zbuf = np.full(width * height, _EMPTY, dtype=np.uint64)
    stats = None
    little = sys.byteorder == "little"
    ft = np.ascontiguousarray(faces.T)                          # (3, F): 1-D gathers are fastest
    setup = _face_setup(xy, ft)
    for item in fragments(xy, depth01, faces, size, cull_back, setup=setup):
        if isinstance(item, RasterStats):
            stats = item
            break
        pix, face, dep = item
        if dep.size and not (dep.min() >= 0.0 and dep.max() <= 1.0):
            inside = (dep >= 0.0) & (dep <= 1.0)          # near/far clipping, per fragment
            pix, face, dep = pix[inside], face[inside], dep[inside]
        # packed key: float32 depth bits high, face id low; + 0.0 turns -0.0 into +0.0,
        # since only non-negative floats order like their bit patterns
        bits = (dep.astype(np.float32) + np.float32(0.0)).view(np.uint32)
        key = np.empty(pix.size, dtype=np.uint64)
        halves = key.view(np.uint32).reshape(-1, 2)
        halves[:, 1 if little else 0] = bits
        halves[:, 0 if little else 1] = face
        np.minimum.at(zbuf, pix, key)
    pixel = np.flatnonzero(zbuf != _EMPTY)
    if width & (width - 1) == 0:                  # a power of two: shifts and masks, no division
        shift = width.bit_length() - 1
        rows, cols = pixel >> shift, pixel & (width - 1)
    else:
        rows, cols = np.divmod(pixel, width)
    # the face id is the key's low half: read it through a uint32 view, no mask pass
    face = zbuf.view(np.uint32)[0 if little else 1::2][pixel].astype(np.intp)
    # screen-space barycentrics at pixel centres from per-face planes, relative to corner 0 (float64)
    area2 = setup.area2
    with np.errstate(divide="ignore", invalid="ignore"):       # degenerate faces never win a pixel
        inv = 1.0 / area2
        env = {"x0": setup.x[0][face], "y0": setup.y[0][face], "col": cols, "row": rows,
               "a1": ((setup.y[2] - setup.y[0]) * inv)[face], "b1": (-(setup.x[2] - setup.x[0]) * inv)[face],
               "a2": (-(setup.y[1] - setup.y[0]) * inv)[face], "b2": ((setup.x[1] - setup.x[0]) * inv)[face]}
    env["qx"] = ne.evaluate("col + (0.5 - x0)", local_dict=env)
    env["qy"] = ne.evaluate("row + (0.5 - y0)", local_dict=env)
    weights = np.empty((3, pixel.size))
    ne.evaluate("a1 * qx + b1 * qy", local_dict=env, out=weights[1])
    ne.evaluate("a2 * qx + b2 * qy", local_dict=env, out=weights[2])
    w = {"w0": weights[0], "w1": weights[1], "w2": weights[2]}
    ne.evaluate("1.0 - w1 - w2", local_dict=w, out=weights[0])
    # clamp and renormalise; only pixels with a negative weight need it
    if pixel.size and min(weights[0].min(), weights[1].min(), weights[2].min()) < 0:
        low = np.flatnonzero(ne.evaluate("(w0 < 0) | (w1 < 0) | (w2 < 0)", local_dict=w))
        wl = np.maximum(weights[:, low], 0.0)
        weights[:, low] = wl / wl.sum(axis=0)
    if perspective:
        # perspective-correct: weight_k / w_k, renormalised (1/w is screen-linear)
        for k in range(3):
            weights[k] *= inv_w[ft[k][face]]
        q = weights.sum(axis=0)
        weights /= q
    face_sign = np.where(area2 > 0, -1.0, 1.0)
    return GBuffer(pixel=pixel, face=face, weights=weights, face_sign=face_sign,
                   xy=xy, inv_w=inv_w, view_depth=view_depth, faces=faces, perspective=perspective,
                   size=(width, height), rows=rows, cols=cols, stats=stats, culled=bool(cull_back))
