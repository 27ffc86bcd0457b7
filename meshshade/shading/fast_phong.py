"""Fast Phong shading (Bishop & Weimer, "Fast Phong Shading", SIGGRAPH 1986): the
second-order Taylor expansion, in screen coordinates, of Phong's normalised diffuse term
over each triangle, evaluated along each span by forward differences.

With the lerped (unnormalised) vertex normal affine in screen coordinates,
N(x, y) = N_c + A x + B y (x, y relative to the expansion point, in pixels), the diffuse
term is I = n / sqrt(s) with n = N . L linear and s = |N|^2 quadratic:

    n = c + a x + b y                       c = L . N_c, a = L . A, b = L . B
    s = i + g x + h y + d x^2 + e x y + f y^2
                                            i = N_c . N_c, g = 2 A . N_c, h = 2 B . N_c,
                                            d = A . A, e = 2 A . B, f = B . B

and s^(-1/2) = i^(-1/2) (1 - u/2 + 3 u^2 / 8 + O(u^3)), u = (s - i) / i, so to second order
(Bishop & Weimer's T0..T5, as transcribed in Foley, van Dam, Feiner & Hughes, "Computer
Graphics: Principles and Practice", 2nd ed., section 16.2.5):

    I ~ T5 x^2 + T4 x y + T3 y^2 + T2 x + T1 y + T0
    T0 = c / sqrt(i)
    T1 = (2 b i - c h) / (2 i sqrt(i))          T2 = (2 a i - c g) / (2 i sqrt(i))
    T3 = (3 c h^2 - 4 c f i - 4 b h i) / (8 i^2 sqrt(i))
    T4 = (3 c g h - 2 c e i - 2 b g i - 2 a h i) / (4 i^2 sqrt(i))
    T5 = (3 c g^2 - 4 c d i - 4 a g i) / (8 i^2 sqrt(i))

(some transcriptions print T5's first term as 3 i g^2: the expansion gives 3 c g^2, the
mirror of T3's 3 c h^2, and the tests check it against the series.)

The expansion point is the triangle's centroid on screen (``fast-phong``), where N_c is the
mean of the three vertex normals: it does not depend on how the triangle sits on the
screen, and it halves the worst distance to a corner compared with expanding at a vertex.
``fast-phong-vertex`` expands at the face's corner 0 (N_c = N_0, a unit vector, so i = 1), the
origin of the paper's (x, y) as the transcription sets the normal there to C.

The affine normal holds in orthographic views only (in perspective the lerp is affine in
the world, not on screen), so both modes declare ``projections=("orthographic",)``.

Along a run the polynomial is a quadratic in the pixel offset k: with its value P0 at the
first pixel, its first difference D1 = I(1) - I(0) and its constant second difference
D2 = 2 T5, the forward-difference recurrence (Bishop & Weimer: two additions per pixel)
Delta_{k+1} = Delta_k + D2, I_{k+1} = I_k + Delta_k is stepped over the offset k along the
runs, all the runs longer than k at once (``forward_differences``): every run's sums start
from its own values, so the image does not depend on the run chunking or the bands. The
per-face set-up is vectorised over the faces drawn (``face_rows``, ``taylor_coefficients``),
the per-run one over the runs (``run_differences``).

Pixels whose face has a short centre normal (|N_c|^2 < 1e-2, where the series in u does not
converge over the face) and the pixels of thin faces (``meshshade.raster.THIN_FACE``, whose
screen gradients A, B are ill-conditioned) take Phong's explicit per-pixel path
(``meshshade.shading.phong.phong_normals``), counted in ``diagnostics["phong_fallback"]``.
"""

from __future__ import annotations

import numpy as np

from .common import clip_at_zero, finish
from .phong import phong_normals
from .registry import ModeResult, ModeSpec, register

__all__ = ["EXPANSION_POINTS", "face_rows", "fast_phong_values", "forward_differences", "run_differences", "shade",
           "shade_fast_phong", "shade_fast_phong_vertex", "taylor_coefficients"]

#: Where the expansion is taken: the face's centroid on screen, or its corner 0.
EXPANSION_POINTS = ("centroid", "vertex")

#: Below this squared length of the centre normal the series in u = (s - i) / i is not
#: reliable over the face (u reaches O(1)), as Phong's scalar path's ``s^2 < 1e-2``.
MIN_CENTRE_S2 = 1e-2

#: Faces per block of the Taylor set-up (``taylor_coefficients``), at most.
TAYLOR_BLOCK = 1 << 14

#: Runs per block of the per-run set-up (``fast_phong_values``), at most.
RUN_BLOCK = 1 << 16


def _blocks(count: int, most: int) -> list[slice]:
    """``count`` items cut into the fewest consecutive blocks of at most ``most`` items, of
    about equal size (so that no small last block pays a block's calls for a few items)."""
    blocks = max(1, -(-count // most))
    return [slice(i * count // blocks, (i + 1) * count // blocks) for i in range(blocks)]


def face_rows(face: np.ndarray, n_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """The distinct faces of ``face`` and each entry's row among them, by a direct index table.

    The result equals ``np.unique(face, return_inverse=True)`` but costs O(R + F) instead of
    a sort of the R entries (at a million triangles and 2048^2, 1.3 million runs: 3 ms
    instead of 54).

    Parameters
    ----------
    face : (R,) intp
        Face ids (the runs' faces), each in [0, n_faces).
    n_faces : int
        F, the mesh's face count.

    Returns
    -------
    faces : (k,) intp
        The distinct ids, ascending.
    row : (R,) intp
        ``faces[row] == face``.
    """
    drawn = np.zeros(n_faces, dtype=bool)
    drawn[face] = True
    faces = np.flatnonzero(drawn)
    # np.empty: only the drawn faces' entries are written and read, so the pages of the
    # others are never touched
    table = np.empty(n_faces, dtype=np.intp)
    table[faces] = np.arange(faces.size, dtype=np.intp)
    return faces, table.take(face)


def taylor_coefficients(gbuf, ctx, faces: np.ndarray, at: str = "centroid"):
    """Bishop & Weimer's six Taylor coefficients of the faces ``faces``.

    Parameters
    ----------
    gbuf : meshshade.raster.GBuffer
        Orthographic (the lerped normal is affine in raster coordinates).
    ctx : ShadeContext
    faces : (k,) intp
        Face ids (drawn faces: their ``FaceSetup`` planes are set).
    at : {"centroid", "vertex"}
        The expansion point: the face's raster centroid, or its corner 0.

    Returns
    -------
    T : (6, k) float64
        T0..T5 of I ~ T5 x^2 + T4 x y + T3 y^2 + T2 x + T1 y + T0, x, y in pixels from the
        expansion point, flipped (negated) on back faces drawn two-sided.
    px, py : (k,) float64
        The expansion point in raster coordinates (x right, y down, pixels).
    short : (k,) bool
        Faces whose centre normal is shorter than ``sqrt(MIN_CENTRE_S2)``.
    """
    k = faces.size
    T, px, py, short = np.empty((6, k)), np.empty(k), np.empty(k), np.empty(k, dtype=bool)
    sign = None if gbuf.all_front else gbuf.face_sign
    # in blocks of faces: the set-up's two dozen (k,) temporaries stay in cache (at a million
    # triangles, 160 000 faces drawn at 512^2: 11 ms instead of 16)
    for sl in _blocks(k, TAYLOR_BLOCK):
        _taylor_block(gbuf.setup, ctx.mesh.vertex_normals_t, ctx.light, sign, faces[sl], at,
                      T[:, sl], px[sl], py[sl], short[sl])
    return T, px, py, short


def _taylor_block(setup, vnt, light, sign, faces, at, T, px, py, short) -> None:
    """``taylor_coefficients`` of one block of faces (m,), into the views ``T`` (6, m),
    ``px``, ``py`` (m,) float64 and ``short`` (m,) bool; ``sign`` (F,) is the face sign, or
    None when every face drawn is front-facing.

    Every value is the same sequence of float64 operations as the expression in the comment
    above it, evaluated left to right (T1 = (2.0 * b * i - c * h) / (2.0 * i) * r, with r =
    1 / sqrt(i)), so neither the blocks nor the in-place forms (``out=``) change a bit; the
    products that several coefficients share (2 b, 3 c, 3 c g, ...) are formed once.
    """
    vid = setup.vid(faces)
    a1, b1, a2, b2, x0, y0 = setup.planes(faces, vid)       # w_j = a_j (x - x0) + b_j (y - y0)
    X, Y = setup.X, setup.Y
    if at == "centroid":                                      # ((x0 + x1) + x2) / 3
        np.add(x0, X.take(vid[1]), out=px)
        px += X.take(vid[2])
        px /= 3.0
        np.add(y0, Y.take(vid[1]), out=py)
        py += Y.take(vid[2])
        py /= 3.0
    else:
        px[:], py[:] = x0, y0
    m = faces.size
    t = np.empty(m)
    for axis in range(3):                         # dot products summed axis by axis, (m,) each
        row = vnt[axis]
        n0, n1, n2 = row.take(vid[0]), row.take(vid[1]), row.take(vid[2])
        if at == "centroid":
            nc = n0 + n1
            nc += n2
            nc /= 3.0
        else:
            nc = n0
        n1 -= n0                                  # E1, E2: N = N0 + w1 E1 + w2 E2
        n2 -= n0
        ga = a1 * n1                              # A = dN/dx = a1 E1 + a2 E2
        np.multiply(a2, n2, out=t)
        ga += t
        n1 *= b1                                  # B = dN/dy = b1 E1 + b2 E2
        n2 *= b2
        gb = n1
        gb += n2
        la = light[axis]
        ga2 = 2.0 * ga                            # (2 A) . N_c and (2 A) . B
        if axis == 0:                             # the first terms of the nine sums
            c, a, b = la * nc, la * ga, la * gb
            i, d, f = nc * nc, ga * ga, gb * gb
            g, e = ga2 * nc, ga2 * gb
            h = 2.0 * gb
            h *= nc
            continue
        np.multiply(la, nc, out=t)
        c += t
        np.multiply(la, ga, out=t)
        a += t
        np.multiply(la, gb, out=t)
        b += t
        np.multiply(nc, nc, out=t)
        i += t
        np.multiply(ga2, nc, out=t)
        g += t
        np.multiply(ga2, gb, out=t)
        e += t
        np.multiply(2.0, gb, out=t)
        t *= nc
        h += t
        np.multiply(ga, ga, out=t)
        d += t
        np.multiply(gb, gb, out=t)
        f += t
    # the sums were written as 0.0 + x + y + z, and 0.0 + (-0.0) is +0.0: adding 0.0 once at
    # the end gives the same signed zeros (i, d, f are sums of squares, never -0.0)
    for acc in (c, a, b, g, h, e):
        acc += 0.0
    if sign is not None:                          # n = N . L is negated on back faces
        s = sign.take(faces)
        c *= s
        a *= s
        b *= s
    np.less(i, MIN_CENTRE_S2, out=short)
    np.copyto(i, 1.0, where=short)                # those faces take Phong's explicit path
    r = np.sqrt(i)
    np.divide(1.0, r, out=r)                      # 1 / sqrt(i)
    ii = i * i
    q = t
    np.multiply(c, r, out=T[0])
    # T1 = (2 b i - c h) / (2 i) r and T2 = (2 a i - c g) / (2 i) r
    twice_b, twice_a, twice_i = 2.0 * b, 2.0 * a, 2.0 * i
    for out, lin2, grad in ((T[1], twice_b, h), (T[2], twice_a, g)):
        np.multiply(lin2, i, out=out)
        np.multiply(c, grad, out=q)
        out -= q
        out /= twice_i
        out *= r
    # T3 = (3 c h h - 4 c f i - 4 b h i) / (8 i^2) r
    c3, c4, ii8 = 3.0 * c, 4.0 * c, 8.0 * ii
    T3 = T[3]
    np.multiply(c3, h, out=T3)
    T3 *= h
    np.multiply(c4, f, out=q)
    q *= i
    T3 -= q
    np.multiply(4.0, b, out=q)
    q *= h
    q *= i
    T3 -= q
    T3 /= ii8
    T3 *= r
    # T4 = (3 c g h - 2 c e i - 2 b g i - 2 a h i) / (4 i^2) r
    c3g = c3 * g
    T4 = T[4]
    np.multiply(c3g, h, out=T4)
    np.multiply(2.0, c, out=q)
    q *= e
    q *= i
    T4 -= q
    np.multiply(twice_b, g, out=q)
    q *= i
    T4 -= q
    np.multiply(twice_a, h, out=q)
    q *= i
    T4 -= q
    np.multiply(4.0, ii, out=q)
    T4 /= q
    T4 *= r
    # T5 = (3 c g g - 4 c d i - 4 a g i) / (8 i^2) r
    T5 = T[5]
    np.multiply(c3g, g, out=T5)
    np.multiply(c4, d, out=q)
    q *= i
    T5 -= q
    np.multiply(4.0, a, out=q)
    q *= g
    q *= i
    T5 -= q
    T5 /= ii8
    T5 *= r


def run_differences(T: np.ndarray, px: np.ndarray, py: np.ndarray, face: np.ndarray, col: np.ndarray,
                    row: np.ndarray, p0: np.ndarray, d1: np.ndarray | None, d2: np.ndarray | None) -> None:
    """The quadratic along each run: its value, first and second forward differences.

    Along a run (one face, one row y, x = xs + k relative to the expansion point) the
    polynomial is a quadratic in the pixel offset k:

        p0 = (T5 xs + (T4 y + T2)) xs + (T3 y + T1) y + T0     (I(0))
        d1 = T5 (2 xs + 1) + (T4 y + T2)                        (I(1) - I(0))
        d2 = 2 T5                                               (I(k+2) - 2 I(k+1) + I(k))

    Parameters
    ----------
    T : (6, k) float64
        The faces' coefficients (``taylor_coefficients``).
    px, py : (k,) float64
        The faces' expansion points.
    face : (r,) intp
        Each run's face, as a row of ``T``.
    col, row : (r,) intp
        Each run's first column and its row.
    p0 : (r,) float64
        Written with I(0).
    d1, d2 : (r,) float64 or None
        Written with the differences (not computed when None: one-pixel runs).
    """
    xs = col + 0.5                                 # the first pixel's centre
    xs -= px.take(face)
    y = row + 0.5
    y -= py.take(face)
    t5 = T[5].take(face)
    lin = T[4].take(face)                          # the coefficient of x on this row
    lin *= y
    lin += T[2].take(face)
    np.multiply(t5, xs, out=p0)
    p0 += lin
    p0 *= xs
    q = T[3].take(face)
    q *= y
    q += T[1].take(face)
    q *= y
    p0 += q
    p0 += T[0].take(face)
    if d1 is not None:
        np.multiply(2.0, xs, out=d1)
        d1 += 1.0
        d1 *= t5
        d1 += lin
        np.multiply(2.0, t5, out=d2)


def forward_differences(length: np.ndarray, start: np.ndarray, p0: np.ndarray, d1: np.ndarray,
                        d2: np.ndarray, out: np.ndarray) -> None:
    """The quadratic of every run at its pixels, by Bishop & Weimer's forward differences,
    into ``out``.

    Delta_0 = D1, Delta_{j+1} = Delta_j + D2 and I_0 = P0, I_{j+1} = I_j + Delta_j, run by
    run: each run's sums start from its own first values, so the result does not depend on
    which runs are evaluated together (a cumulative sum running on across runs would carry
    their rounding into the next). The recurrence is stepped over the offset j along the
    runs, every run longer than j at once: taken in order of decreasing length, those runs
    are a prefix, and each step is two in-place additions over contiguous slices and a
    scatter of the new pixels. A loop over offsets (up to the longest run), not over runs or
    pixels. ``np.cumsum`` down per-run columns (padded tables, one per length class) does the
    same additions in the same order, but at about 3.5 ns each here, since each waits on the
    one before it through memory; a step's additions cost about 0.15 ns each once it holds a
    few thousand runs (at 40k triangles and 2048^2 the pass took 0.4 times as long).

    Parameters
    ----------
    length : (k,) intp
        Run lengths, at least 1.
    start : (k,) intp
        Each run's first pixel in ``out``.
    p0, d1, d2 : (k,) float64
        Per run: I(0), I(1) - I(0) and the constant second difference (``run_differences``).
    out : (n,) float64
        Written at ``start[r] + j`` for j < ``length[r]``.
    """
    k = length.size
    if k == 0:
        return
    out[start] = p0
    longest = int(length.max())
    if longest == 1:
        return
    # the runs by decreasing length (a stable radix sort of 16-bit keys), and active[j] the
    # number longer than j
    key = longest - length
    if longest < 1 << 16:
        key = key.astype(np.uint16)
    order = np.argsort(key, kind="stable")
    active = (k - np.cumsum(np.bincount(length, minlength=longest + 1))).tolist()
    longer = order[:active[1]]                     # the runs of 2 pixels or more
    cur = p0.take(longer)                          # I_j, then Delta_j, of each of them
    delta = d1.take(longer)
    step = d2.take(order[:active[2]]) if longest > 2 else None
    where = start.take(longer)
    for j in range(1, longest):                    # a loop over offsets along the runs
        m = active[j]
        now = cur[:m]
        now += delta[:m]                           # I_j = I_{j-1} + Delta_{j-1}
        at = where[:m]
        at += 1
        out[at] = now
        if j + 1 < longest:
            m = active[j + 1]
            nxt = delta[:m]
            nxt += step[:m]                        # Delta_j = Delta_{j-1} + D2


def fast_phong_values(gbuf, ctx, at: str = "centroid"):
    """Unclipped fast-Phong intensities (n,) float64 of the covered pixels, and the indices
    (k,) intp of the pixels whose face needs Phong's explicit path (short centre normal).

    The coefficients are set up once per face drawn, the differences once per run (in
    blocks of ``RUN_BLOCK`` runs, so that their temporaries stay in cache), and the pixels
    filled by ``forward_differences``."""
    runs = gbuf.runs
    faces, run_face = face_rows(runs.face, gbuf.faces_t.shape[1])
    T, px, py, short = taylor_coefficients(gbuf, ctx, faces, at)
    r = run_face.size
    p0 = np.empty(r)
    d1, d2 = (None, None) if runs.unit else (np.empty(r), np.empty(r))
    for sl in _blocks(r, RUN_BLOCK):               # a loop over blocks of runs
        run_differences(T, px, py, run_face[sl], runs.col[sl], runs.row[sl], p0[sl],
                        None if d1 is None else d1[sl], None if d2 is None else d2[sl])
    if runs.unit:
        values = p0                                # one pixel a run, in pixel order
    else:
        values = np.empty(runs.n)
        forward_differences(runs.length, runs.start, p0, d1, d2, values)
    hard = np.zeros(0, dtype=np.intp)
    if short.any():
        hard = runs.pixels_of(np.flatnonzero(short.take(run_face)))
    return values, hard


def shade(name: str, gbuf, ctx, at: str) -> ModeResult:
    """The pass of ``fast-phong`` (``at="centroid"``) or ``fast-phong-vertex``: the Taylor
    polynomial by forward differences, Phong's explicit path on the hard pixels, clipped at 0."""
    values, hard = fast_phong_values(gbuf, ctx, at)
    if gbuf.thin_pixels.size:
        hard = np.union1d(hard, gbuf.thin_pixels)
    chunk = gbuf.pixel_chunk
    for lo in range(0, hard.size, chunk):          # in batches, as ``common.finish_fast``
        idx = hard[lo:lo + chunk]
        values[idx] = phong_normals(gbuf, ctx, idx)[0] @ ctx.light
    clip_at_zero(values, out=values)
    return finish(name, gbuf, values, phong_fallback=int(hard.size))


def shade_fast_phong(gbuf, ctx) -> ModeResult:
    """Bishop & Weimer's fast Phong, expanded at each triangle's screen centroid."""
    return shade("fast-phong", gbuf, ctx, "centroid")


def shade_fast_phong_vertex(gbuf, ctx) -> ModeResult:
    """Bishop & Weimer's fast Phong, expanded at each triangle's corner 0."""
    return shade("fast-phong-vertex", gbuf, ctx, "vertex")


register(ModeSpec(
    name="fast-phong", summary="Bishop & Weimer's fast Phong: 2nd-order Taylor of Phong's N.L about the centroid",
    shade=shade_fast_phong, needs={"runs"}, per_pixel_normal=False, effects=None, interpolates=True,
    order=2.0, projections=("orthographic",)))
register(ModeSpec(
    name="fast-phong-vertex", summary="fast-phong expanded at a vertex (corner 0) instead of the centroid",
    shade=shade_fast_phong_vertex, needs={"runs"}, per_pixel_normal=False, effects=None, interpolates=True,
    order=2.0, projections=("orthographic",)))
