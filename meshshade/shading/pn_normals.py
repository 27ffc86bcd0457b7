"""The quadratic normal field of curved PN triangles (Vlachos, Peters, Boyd & Mitchell,
"Curved PN Triangles", I3D 2001, section 3.2), on the flat triangles drawn.

Per edge a mid-normal (the paper's n110, n011, n101): the average of the edge's two vertex
normals reflected across the plane perpendicular to the edge,

    h_ab = N_a + N_b - v_ab (P_b - P_a),   v_ab = 2 (P_b - P_a) . (N_a + N_b) / |P_b - P_a|^2,
    n_ab = h_ab / |h_ab|.

Over the triangle the paper writes the normal in w, u, v with w = 1 - u - v, its vertex
P1 at w = 1, P2 at u = 1, P3 at v = 1 (b300 = P1, b030 = P2, b003 = P3):

    n(u, v) = n200 w^2 + n020 u^2 + n002 v^2 + n110 w u + n011 u v + n101 w v,

with no factor 2 on the mixed terms (the paper's own form, not the Bernstein basis), then
normalised. Here the paper's P1, P2, P3 are the face's corners 0, 1, 2, so w, u, v are the
G-buffer's weights w_0, w_1, w_2 (``GBuffer.weights``, perspective-correct in a perspective
view, so they are the surface point's own barycentric coordinates), and n110, n011, n101
are the mid-normals of the edges (0, 1), (1, 2), (2, 0):

    N = w0^2 N0 + w1^2 N1 + w2^2 N2 + w0 w1 n01 + w1 w2 n12 + w2 w0 n20,   I = max(0, N . L / |N|).

The form is symmetric under relabelling the corners, so only the pairing of each
mid-normal with the product of its own edge's two weights matters.

On a sphere (and a cylinder) with the analytic normals, (P_b - P_a) . (N_a + N_b) = 0, so
v_ab = 0 and n_ab = (N_a + N_b) / |N_a + N_b|. Because the mixed terms carry no factor 2,
the field is not the linear interpolation even then: with n_ab ~ (N_a + N_b) / 2 it is
w0^2 N0 + w1^2 N1 + w0 w1 (N0 + N1) / 2 along an edge, whose direction moves along the
edge by (u^2 + w u / 2) / (w^2 + u^2 + w u) rather than u. docs/modes-pn.md measures what
that costs.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from ..kernels import normalize
from .common import PHONG_MIN_LENGTH, clip_at_zero, finish
from .registry import ModeResult, ModeSpec, PixelNormals, register

__all__ = ["PN_EDGES", "MidNormalTable", "mid_normal_table", "pn_mid_normals", "pn_normal", "pn_normal_chunk",
           "pn_normals", "pn_scratch", "shade_pn_normals"]

#: The face's edges (a, b) in the order of the mid-normals: the paper's n110 (P1 P2),
#: n011 (P2 P3) and n101 (P3 P1), with its P1, P2, P3 our corners 0, 1, 2.
PN_EDGES = ((0, 1), (1, 2), (2, 0))


def pn_mid_normals(corner_positions: np.ndarray, corner_normals: np.ndarray):
    """The PN triangle's mid-normals of the faces given by their corners (Vlachos et al. 2001).

    Parameters
    ----------
    corner_positions : (3, m, 3) float64
        Corner k's position of each of m faces.
    corner_normals : (3, m, 3) float64
        Corner k's unit vertex normal.

    Returns
    -------
    mid : (3, m, 3) float64
        Unit mid-normals of the edges ``PN_EDGES`` ((0, 1), (1, 2), (2, 0)): the paper's
        n110, n011, n101. Zero where h_ab vanishes (N_a + N_b parallel to the edge, or
        N_a = -N_b), so that the edge's term drops out of the field.
    degenerate : (m,) bool
        Faces with a zero-length edge (v_ab is then taken as 0) or a vanishing h_ab.
    """
    mid = np.empty_like(corner_normals)
    degenerate = np.zeros(corner_normals.shape[1], dtype=bool)
    for e, (a, b) in enumerate(PN_EDGES):            # three edges, each vectorised over the faces
        edge = corner_positions[b] - corner_positions[a]                     # (m, 3)
        total = corner_normals[a] + corner_normals[b]                        # (m, 3)
        length2 = np.einsum("ij,ij->i", edge, edge)
        short = ~(length2 > 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            v = np.where(short, 0.0, 2.0 * np.einsum("ij,ij->i", edge, total) / np.where(short, 1.0, length2))
        mid[e], vanished = normalize(total - v[:, None] * edge, min_length=PHONG_MIN_LENGTH)
        degenerate |= short | vanished
    return mid, degenerate


def pn_normal(corner_normals: np.ndarray, mid_normals: np.ndarray, weights: np.ndarray, fallback: np.ndarray):
    """The PN quadratic normal per pixel, normalised.

    Parameters
    ----------
    corner_normals : (3, n, 3) float64
        Unit vertex normals at the corners (the paper's n200, n020, n002).
    mid_normals : (3, n, 3) float64
        Mid-normals of the edges (0, 1), (1, 2), (2, 0) (n110, n011, n101), per pixel.
    weights : (3, n) float64
        Barycentric weights w0, w1, w2 (the paper's w, u, v).
    fallback : (n, 3) or (3,) float64
        Used where the field is shorter than ``PHONG_MIN_LENGTH``.

    Returns
    -------
    normal : (n, 3) float64, unit.
    short : (n,) bool, where the fallback was used.
    """
    w0, w1, w2 = (weights[k][:, None] for k in range(3))
    field = (w0 * w0 * corner_normals[0] + w1 * w1 * corner_normals[1] + w2 * w2 * corner_normals[2]
             + w0 * w1 * mid_normals[0] + w1 * w2 * mid_normals[1] + w2 * w0 * mid_normals[2])
    return normalize(field, fallback=fallback, min_length=PHONG_MIN_LENGTH)


@dataclass(eq=False)
class MidNormalTable:
    """A mesh's PN mid-normals, one row per face drawn so far (``mid_normal_table``).

    Rows are added as faces are first drawn, in that order, so the rows a frame reads lie
    together (as in a table of the faces drawn) and only they are ever written: ``mid`` is
    allocated for every face but touched only where rows are written (at 1M triangles and
    512^2 a frame draws about a sixth of them).

    Attributes
    ----------
    row : (F,) intp
        Each face's row, -1 where not yet computed.
    mid : (3, 3, F) float64
        ``mid[e, a, r]`` is component a of the mid-normal of edge e (``PN_EDGES``) of the face
        of row r, as ``pn_mid_normals`` gives it; rows 0 .. n_rows - 1 defined.
    degenerate : (F,) bool
        ``pn_mid_normals``'s degenerate flag per row.
    n_rows : int
    any_degenerate : bool
        Some row is degenerate (when not, a frame need not look for them).
    lock : threading.Lock
        Held while rows are added (the bands of a frame add rows from their threads).
    """

    row: np.ndarray
    mid: np.ndarray
    degenerate: np.ndarray
    n_rows: int = 0
    any_degenerate: bool = False
    lock: threading.Lock = field(default_factory=threading.Lock)

    def rows_of(self, mesh, faces: np.ndarray) -> np.ndarray:
        """The rows (k,) intp of the faces ``faces`` (k,) intp, computing those not yet done.

        Always under the lock, whose acquire and release order the memory accesses of the
        threads (a row index is then never seen before its mid-normals, on any CPU); one lock
        per chunk of pixels costs nothing beside the chunk."""
        with self.lock:
            rows = self.row.take(faces)
            if rows.size == 0 or rows.min() >= 0:
                return rows
            todo = np.unique(faces[rows < 0])
            if todo.size:
                ft = mesh.faces_t
                corner_ids = np.stack([ft[k].take(todo) for k in range(3)])            # (3, m)
                mid, degenerate = pn_mid_normals(np.take(mesh.vertices, corner_ids, axis=0),
                                                 np.take(mesh.vertex_normals, corner_ids, axis=0))
                new = slice(self.n_rows, self.n_rows + todo.size)
                for e in range(3):
                    self.mid[e][:, new] = mid[e].T
                self.degenerate[new] = degenerate
                self.any_degenerate = self.any_degenerate or bool(degenerate.any())
                self.row[todo] = np.arange(new.start, new.stop)     # last: a row is read once it is set
                self.n_rows = new.stop
                rows = self.row.take(faces)
        return rows


def mid_normal_table(mesh) -> MidNormalTable:
    """The mesh's ``MidNormalTable`` (empty at first; ``MidNormalTable.rows_of`` fills it),
    kept on the mesh (``Mesh.derived``) for its later frames.

    The mid-normals depend on the mesh alone, so they are computed once per face, for the
    faces drawn only, and kept as long as the mesh (72 bytes a face, plus an 8-byte row index
    for every face). Rows are ``pn_mid_normals``'s, whose arithmetic is per face, so a row
    has the same bits whichever faces it was computed with.
    """
    return mesh.derived("pn-normals", _empty_table)


def _empty_table(mesh) -> MidNormalTable:
    n_faces = mesh.faces_t.shape[1]
    return MidNormalTable(row=np.full(n_faces, -1, dtype=np.intp), mid=np.empty((3, 3, n_faces)),
                          degenerate=np.zeros(n_faces, dtype=bool))


#: Rows of a pass's float64 scratch block (``pn_scratch``): the six weight products, the
#: field's three components, one temporary, the largest |component| and the length.
_WW, _FIELD, _TMP, _MAX, _LEN, _ROWS = 0, 6, 9, 10, 11, 12


def pn_scratch(size: int) -> tuple[np.ndarray, np.ndarray]:
    """The temporaries of ``pn_normal_chunk`` for chunks of up to ``size`` pixels: a (12, size)
    float64 block and a (3, size) intp one for the corner ids.

    Allocated once per pass and reused by every chunk: fresh temporaries each chunk (a dozen
    of 512 kB at ``GBuffer.pixel_chunk``) cost the pass as much again as its arithmetic under
    glibc's default settings, which hand such blocks back to the system when freed.
    """
    return np.empty((_ROWS, size)), np.empty((3, size), dtype=np.intp)


def pn_normal_chunk(gbuf, ctx, mid: np.ndarray, rows: np.ndarray, sl: slice, out: np.ndarray, scratch=None):
    """``pn_normal`` of the covered pixels ``sl``, the face normal where the field is short,
    flipped toward the viewer on back faces, into ``out``.

    The same arithmetic per element as ``pn_normal`` followed by ``normalize`` (so the same
    bits), taken component by component on contiguous (k,) temporaries: 1-D gathers from
    ``Mesh.vertex_normals_t`` and the mesh's ``MidNormalTable``, where the (3, k, 3) row gathers, the (k, 1) x (k, 3) broadcasts and
    the reductions along rows of three cost several times as much.

    Parameters
    ----------
    gbuf : meshshade.raster.GBuffer
    ctx : ShadeContext
    mid : (3, 3, R) float64
        ``MidNormalTable.mid``.
    rows : (k,) intp
        The table's row of each pixel's face (``MidNormalTable.rows_of``).
    sl : slice
        Covered pixels a..b (k of them).
    out : (k, 3) float64
        Written with the unit normals; returned.
    scratch : (float64 (12, >= k), intp (3, >= k)) or None
        The temporaries (``pn_scratch``); allocated here when None.

    Returns
    -------
    out : (k, 3) float64
    short : (k,) bool
        Pixels given the face normal (the field no longer than ``PHONG_MIN_LENGTH``).
    """
    ft, vn = gbuf.faces_t, ctx.mesh.vertex_normals_t
    face = gbuf.face[sl]
    k = face.size
    block, index = pn_scratch(k) if scratch is None else scratch
    block, corner = block[:, :k], index[:, :k]
    for j in range(3):
        # mode='clip' with out=: NumPy's default mode='raise' gathers through a buffer then
        # (about 2x slower); the ids are valid, so nothing is clipped
        ft[j].take(face, out=corner[j], mode="clip")
    w0, w1, w2 = (gbuf.weights[j][sl] for j in range(3))
    ww = block[_WW:_WW + 6]
    for i, (p, q) in enumerate(((w0, w0), (w1, w1), (w2, w2), (w0, w1), (w1, w2), (w2, w0))):
        np.multiply(p, q, out=ww[i])                                 # pn_normal's weight products
    comps, t = block[_FIELD:_FIELD + 3], block[_TMP]
    for a in range(3):                  # pn_normal's six terms, summed in its order
        x = comps[a]
        vn[a].take(corner[0], out=x, mode="clip")
        x *= ww[0]
        for j in (1, 2):
            vn[a].take(corner[j], out=t, mode="clip")
            t *= ww[j]
            x += t
        for e in range(3):
            mid[e, a].take(rows, out=t, mode="clip")
            t *= ww[3 + e]
            x += t
    # ``normalize``'s steps: divided by the largest |component| (a maximum is exact in any
    # order), then by the length. Its row sum (einsum over a row of three) adds the squares
    # as (u0^2 + u2^2) + u1^2 here, so that order is kept.
    f0, f1, f2 = comps
    m, s2 = block[_MAX], block[_LEN]
    np.abs(f0, out=m)
    np.abs(f1, out=t)
    np.maximum(m, t, out=m)
    np.abs(f2, out=t)
    np.maximum(m, t, out=m)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        comps /= m
        np.multiply(f0, f0, out=s2)
        np.multiply(f2, f2, out=t)
        s2 += t
        np.multiply(f1, f1, out=t)
        s2 += t
        np.sqrt(s2, out=s2)
        for a in range(3):
            np.divide(comps[a], s2, out=out[:, a])
        m *= s2                                                      # |field|
    # ``normalize``'s test: a finite length above the minimum (NaN fails the comparison).
    # Its test of the components adds nothing: a finite length above 0 means a finite m > 0
    # and n >= 1, so finite components
    short = ~(m > PHONG_MIN_LENGTH)
    short |= np.isinf(m)
    if short.any():
        out[short] = ctx.mesh.face_normals_of(face[short])
    if not gbuf.all_front:
        out *= gbuf.face_sign[face][:, None]                         # as ``toward_viewer``
    return out, short


def _degenerate_count(gbuf, flagged: list) -> int:
    """Drawn faces with a degenerate edge that this G-buffer owns (``GBuffer.owns``), from the
    faces ``flagged`` (a list of (k,) intp) of its pixels flagged degenerate."""
    if not flagged:
        return 0
    ids = np.unique(np.concatenate(flagged))
    return int(gbuf.owns(ids).sum())


def _pn_pass(gbuf, ctx, normal: np.ndarray | None):
    """The PN normals chunk by chunk (``GBuffer.pixel_chunk`` covered pixels): into ``normal``
    (n, 3) when given, else each chunk into one scratch buffer and only N . L kept.

    Returns
    -------
    values : (n,) float64
        N . L, unclipped.
    diagnostics : dict
        As ``pn_normals``'s.
    """
    n, chunk = gbuf.face.size, gbuf.pixel_chunk
    values = np.empty(n)
    buf = None if normal is not None else np.empty((min(n, chunk), 3))
    scratch = pn_scratch(min(n, chunk))
    table = mid_normal_table(ctx.mesh)
    shorts, flagged = 0, []
    for a in range(0, n, chunk):
        sl = slice(a, a + chunk)
        face = gbuf.face[sl]
        rows = table.rows_of(ctx.mesh, face)
        out = normal[sl] if normal is not None else buf[:face.size]
        out, short = pn_normal_chunk(gbuf, ctx, table.mid, rows, sl, out, scratch)
        # the (k, 3) @ (3,) matmul of the unit normals, the product that fixes the images' bits
        # (BLAS: its bits do not depend on the rows batched together, but differ from three
        # products and two sums)
        np.matmul(out, ctx.light, out=values[sl])
        shorts += int(np.count_nonzero(short))
        if table.any_degenerate:
            d = table.degenerate.take(rows)
            if d.any():
                flagged.append(face[d])
    # faces are counted by the G-buffer that owns them (``GBuffer.owns``): each face once over
    # the bands of a frame
    return values, {"short_normal_fallback": shorts,
                    "degenerate_edge_faces": _degenerate_count(gbuf, flagged)}


def pn_normals(gbuf, ctx):
    """PN normals of every covered pixel, flipped toward the viewer on back faces.

    The mid-normals depend on the mesh only; they are computed once per face drawn and kept
    for the mesh (``mid_normal_table``), then gathered per pixel. Where the quadratic
    field vanishes (shorter than ``PHONG_MIN_LENGTH``) the face normal is used, as Phong's
    short-normal fallback.

    Parameters
    ----------
    gbuf : meshshade.raster.GBuffer
    ctx : ShadeContext

    Returns
    -------
    normal : (n, 3) float64, unit.
    diagnostics : dict
        ``short_normal_fallback``: pixels given the face normal; ``degenerate_edge_faces``:
        faces drawn with a zero-length edge or a vanishing mid-normal.
    """
    normal = np.empty((gbuf.face.size, 3))
    _, diagnostics = _pn_pass(gbuf, ctx, normal)
    return normal, diagnostics


def shade_pn_normals(gbuf, ctx) -> ModeResult:
    """PN normals lit by the article's light: I = max(0, N_PN . L).

    The explicit vector path for every pixel (the field is quadratic in the weights, so
    no per-run scalar form as Phong's is set up), chunk by chunk; the (n, 3) normals are
    kept only when asked for.
    """
    normal = np.empty((gbuf.face.size, 3)) if ctx.want_normals else None
    values, diagnostics = _pn_pass(gbuf, ctx, normal)
    clip_at_zero(values, out=values)
    return finish("pn-normals", gbuf, values, normal, **diagnostics)


register(ModeSpec(
    name="pn-normals", summary="curved PN triangles' quadratic normal field (Vlachos et al. 2001), normalised",
    shade=shade_pn_normals, needs={"weights"}, per_pixel_normal=True,
    effects=PixelNormals(pn_normals, needs={"weights"}), interpolates=True,
    # order 1, measured (docs/modes-pn.md): without the factor 2 the field has no linear
    # precision, so its direction is off by O(h) inside a face; Phong's is O(h^2)
    order=1.0, default=False))
