"""Slow, obviously-correct per-pixel reference rasterizer for tests.

No spans or scanlines: every pixel centre in a triangle's bounding box is
tested against the three edge functions, with an explicit top-left fill rule.
Only meant for tiny images.

Conventions: x to the right, y DOWN, in pixels; pixel (row j, column i) has
its centre at (i + 0.5, j + 0.5); images are shaped (H, W).
"""
from fractions import Fraction

import numpy as np
from scipy.spatial import Delaunay


def edge(ax, ay, bx, by, px, py):
    """Edge function of the directed edge a->b at p (float64, exact for dyadic input).

    ``edge(v0, v1, v2)`` is the signed doubled area
    ``D = (x1-x0)*(y2-y0) - (x2-x0)*(y1-y0)``.
    """
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax)


def signed_area2(tri_xy):
    """Signed doubled area D of a (3, 2) triangle; D < 0 is front-facing."""
    (x0, y0), (x1, y1), (x2, y2) = np.asarray(tri_xy, dtype=np.float64)
    return edge(x0, y0, x1, y1, x2, y2)


def covers(tri_xy, px, py):
    """Which points ``(px, py)`` a triangle covers under the top-left rule.

    The vertices are first reordered so that D > 0; then every directed edge
    a->b has the interior where ``edge(a, b, p) > 0``.  With d = b - a, and
    y pointing down:

    * a *top* edge is horizontal with the interior below it: ``dy == 0 and dx > 0``;
    * a *left* edge has the interior to its right (larger x): ``dy < 0``.

    A point is covered if for all three edges ``e > 0``, or ``e == 0`` and
    the edge is top or left.  Points exactly on bottom or right edges are
    excluded, so triangles sharing an edge never double-cover nor leave gaps.

    Worked example: split the square (0,0)-(2,2) along its diagonal into
    A = (0,0),(2,0),(2,2) (above the diagonal, y < x) and
    B = (0,0),(2,2),(0,2).  For A the diagonal runs (2,2)->(0,0), dy = -2 < 0,
    a left edge, so A owns the centres (0.5,0.5) and (1.5,1.5) on it; for B
    it is a right edge, so B excludes them.  Edge y = 0 is top for A
    (included), edge x = 2 is right for A (excluded).

    Parameters
    ----------
    tri_xy : (3, 2) array_like of float64
        Raster vertex coordinates, either winding.
    px, py : array_like of float64
        Query points (same shape).

    Returns
    -------
    inside : ndarray of bool
        Same shape as ``px``; all False for a degenerate triangle.
    """
    v = np.asarray(tri_xy, dtype=np.float64)
    px = np.asarray(px, dtype=np.float64)
    py = np.asarray(py, dtype=np.float64)
    d = signed_area2(v)
    if not np.isfinite(d) or d == 0:
        return np.zeros(np.broadcast(px, py).shape, dtype=bool)
    if d < 0:
        v = v[[0, 2, 1]]
    inside = np.ones(np.broadcast(px, py).shape, dtype=bool)
    for k in range(3):
        (ax, ay), (bx, by) = v[k], v[(k + 1) % 3]
        dx, dy = bx - ax, by - ay
        top_left = (dy == 0 and dx > 0) or dy < 0
        e = edge(ax, ay, bx, by, px, py)
        inside &= (e >= 0) if top_left else (e > 0)
    return inside


def slow_rasterize(xy, depth, faces, width, height, cull_back=False):
    """Per-pixel reference rasterization with a depth test.

    Parameters
    ----------
    xy : (V, 2) float64
        Raster vertex coordinates (x right, y down, pixels).
    depth : (V,) float64
        Per-vertex depth; fragments interpolate it with screen-space
        barycentrics at the pixel centre.  Smallest depth wins; on an exact
        tie the lower face id is kept.
    faces : (F, 3) int
        Vertex indices of each triangle.
    width, height : int
        Image size W, H.
    cull_back : bool, optional
        If True, triangles with D > 0 (back-facing) draw nothing.

    Returns
    -------
    face_id : (H, W) int64
        Index of the visible face at each pixel, -1 where nothing is drawn.
    """
    xy = np.asarray(xy, dtype=np.float64)
    depth = np.asarray(depth, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    face_id = np.full((height, width), -1, dtype=np.int64)
    zbuf = np.full((height, width), np.inf)
    for f, tri in enumerate(faces):
        v = xy[tri]
        d = signed_area2(v)
        if not np.isfinite(d) or d == 0 or (cull_back and d > 0):
            continue
        # Columns i with i + 0.5 in [xmin, xmax], clipped to the image.
        i0 = int(np.clip(np.ceil(v[:, 0].min() - 0.5), 0, width))
        i1 = int(np.clip(np.floor(v[:, 0].max() - 0.5), -1, width - 1))
        j0 = int(np.clip(np.ceil(v[:, 1].min() - 0.5), 0, height))
        j1 = int(np.clip(np.floor(v[:, 1].max() - 0.5), -1, height - 1))
        if i1 < i0 or j1 < j0:
            continue
        jj, ii = np.mgrid[j0:j1 + 1, i0:i1 + 1]
        px, py = ii + 0.5, jj + 0.5
        inside = covers(v, px, py)
        (x0, y0), (x1, y1), (x2, y2) = v
        w0 = edge(x1, y1, x2, y2, px, py) / d
        w1 = edge(x2, y2, x0, y0, px, py) / d
        w2 = edge(x0, y0, x1, y1, px, py) / d
        z = w0 * depth[tri[0]] + w1 * depth[tri[1]] + w2 * depth[tri[2]]
        win = inside & (z < zbuf[jj, ii])
        zbuf[jj[win], ii[win]] = z[win]
        face_id[jj[win], ii[win]] = f
    return face_id


def _dyadic(a):
    """Round to the nearest multiple of 1/256."""
    return np.round(np.asarray(a, dtype=np.float64) * 256.0) / 256.0


def random_dyadic_mesh(rng, width, height, n_triangles, margin=2.0):
    """Random triangle soup for rasterizer tests.

    Vertex coordinates are multiples of 1/256 px (dyadic), spanning slightly
    beyond the image (from -margin to width+margin, and -margin to
    height+margin) so that clipping at the image border is exercised.
    Triangles are independent (3 fresh vertices each); each triangle gets a
    single constant depth, all distinct, separated by at least 1e-3 and in
    (0, 1) (multiples of 1/512, so at most 511 triangles).  Sizes are
    log-uniform from sub-pixel to image-sized; windings are random (both
    occur).

    Parameters
    ----------
    rng : numpy.random.Generator
    width, height : int
    n_triangles : int
        At most 511.
    margin : float, optional

    Returns
    -------
    xy : (3F, 2) float64
    depth : (3F,) float64
    faces : (F, 3) int64
    """
    if n_triangles > 511:
        raise ValueError("at most 511 triangles (depths are distinct k/512)")
    lo = np.array([-margin, -margin])
    hi = np.array([width + margin, height + margin])
    centre = rng.uniform(lo, hi, size=(n_triangles, 1, 2))
    scale = np.exp(rng.uniform(np.log(0.75), np.log(max(width, height, 1)),
                               size=(n_triangles, 1, 1)))
    pts = centre + scale * rng.uniform(-1.0, 1.0, size=(n_triangles, 3, 2))
    xy = np.clip(_dyadic(pts), _dyadic(lo), _dyadic(hi)).reshape(-1, 2)
    z = (rng.choice(511, size=n_triangles, replace=False) + 1) / 512.0
    depth = np.repeat(z, 3)
    faces = np.arange(3 * n_triangles, dtype=np.int64).reshape(-1, 3)
    return xy, depth, faces


def random_planar_triangulation(rng, width, height, n_points):
    """Delaunay triangulation of random dyadic points plus the image corners.

    Interior points are distinct multiples of 1/256 strictly inside the
    image; with the 4 corners the triangulation covers [0, W] x [0, H]
    exactly.  Shared edges are shared vertex indices.  Qhull may emit
    zero-area slivers for degenerate point sets; they draw nothing.

    Parameters
    ----------
    rng : numpy.random.Generator
    width, height : int
    n_points : int
        Number of random interior points (before de-duplication).

    Returns
    -------
    xy : (V, 2) float64
    depth : (V,) float64
        All 0.5.
    faces : (F, 3) int64
    """
    inner = np.stack([rng.integers(1, 256 * width, size=n_points),
                      rng.integers(1, 256 * height, size=n_points)], axis=1)
    inner = np.unique(inner, axis=0) / 256.0
    corners = np.array([[0, 0], [width, 0], [width, height], [0, height]],
                       dtype=np.float64)
    xy = np.concatenate([corners, inner])
    faces = Delaunay(xy).simplices.astype(np.int64)
    return xy, np.full(len(xy), 0.5), faces


def exact_rasterize(xy, depth, faces, width, height, cull_back=False):
    """``slow_rasterize`` in exact rational arithmetic: the same top-left rule, with every edge
    function evaluated on ``Fraction``s, so no coordinate is too large. Only for faces of one
    depth each (the depth of their first corner is used), and small images: it is slow."""
    face_id = np.full((height, width), -1, dtype=np.int64)
    zbuf = np.full((height, width), np.inf)
    for f, tri in enumerate(faces):
        v = [(Fraction(float(xy[i, 0])), Fraction(float(xy[i, 1]))) for i in tri]
        if not all(np.isfinite(xy[tri]).ravel()):
            continue
        (x0, y0), (x1, y1), (x2, y2) = v
        d = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
        if d == 0 or (cull_back and d > 0):
            continue
        if d < 0:
            v = [v[0], v[2], v[1]]
        xs = [float(p[0]) for p in v]; ys = [float(p[1]) for p in v]
        i0 = int(np.clip(np.floor(min(xs) - 1), 0, width)); i1 = int(np.clip(np.ceil(max(xs) + 1), 0, width))
        j0 = int(np.clip(np.floor(min(ys) - 1), 0, height)); j1 = int(np.clip(np.ceil(max(ys) + 1), 0, height))
        z = float(depth[tri[0]])
        edges = []
        for k in range(3):
            (ax, ay), (bx, by) = v[k], v[(k + 1) % 3]
            dx, dy = bx - ax, by - ay
            edges.append((ax, ay, dx, dy, (dy == 0 and dx > 0) or dy < 0))
        for j in range(j0, j1):
            py = Fraction(2 * j + 1, 2)
            for i in range(i0, i1):
                px = Fraction(2 * i + 1, 2)
                ok = True
                for ax, ay, dx, dy, tl in edges:
                    e = dx * (py - ay) - dy * (px - ax)
                    if not (e >= 0 if tl else e > 0):
                        ok = False
                        break
                if ok and z < zbuf[j, i]:
                    zbuf[j, i] = z
                    face_id[j, i] = f
    return face_id
