"""A triangle mesh prepared for shading, with its per-mesh tables computed once.

Derived arrays are computed on first use and cached (after trimesh's cached
``vertex_normals``), so a sweep or benchmark that renders the same mesh many
times pays for them once (docs/performance.md: per-mesh tables are cached per
mesh, not per frame).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..kernels import corners_soa, inverse_or_zero
from .normals import TABLE_BATCH, face_normals_and_volume, face_normals_soa, is_closed

__all__ = ["Mesh", "EdgeTables"]


@dataclass(frozen=True, eq=False)
class EdgeTables:
    """For each face and each pair of its corners (indexed by the corner k opposite the
    pair), the angle theta between the pair's vertex normals, and the slerp's constants.

    Attributes
    ----------
    angle : (3, F) float64
        theta in [0, pi], by Kahan's ``2 atan2(|P - R|, |P + R|)`` (accurate near 0 and
        pi; no acos).
    versine : (3, F) float64
        1 - cos theta = 1 - P . R, accurate for small theta where 1 - cos would cancel;
        the Gram form of a combination of corner normals needs only these
        (|sum c_k n_k|^2 = (sum c_k)^2 - 2 sum_{i<j} c_i c_j h_ij for unit n_k).
    inv_sin : (3, F) float64
        1 / sin theta, and 0 where theta = 0 (equal normals, where slerp is exact with
        c0 = 1, c1 = 0).
    max_angle : float
        The largest theta among the rows computed (every row for ``Mesh.edge_tables``; at
        least the faces asked for from ``Mesh.edge_tables_for``; 0 for none): a pass can
        skip per-run tests for nearly antiparallel pairs that none of its faces has.
    """

    angle: np.ndarray
    versine: np.ndarray
    inv_sin: np.ndarray
    max_angle: float


@dataclass(eq=False)
class _EdgeRows:
    """``Mesh``'s edge tables as they are filled, face by face (an internal cache).

    angle, versine, inv_sin : (3, F) float64, as in ``EdgeTables`` where ``done``.
    done : (F,) bool, the faces whose rows are computed; n_done of them.
    """

    angle: np.ndarray
    versine: np.ndarray
    inv_sin: np.ndarray
    done: np.ndarray
    n_done: int = 0
    max_angle: float = 0.0

    @property
    def complete(self) -> bool:
        return self.n_done == self.done.size


@dataclass(frozen=True, eq=False, repr=False)
class Mesh:
    """Vertices, faces and unit vertex normals, plus cached per-mesh tables.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) intp
    vertex_normals : (V, 3) float64, unit.
    """

    vertices: np.ndarray
    faces: np.ndarray
    vertex_normals: np.ndarray

    def __post_init__(self):
        # the tables of ``derived``: made here, not on first use, so that two threads never
        # make two of them
        object.__setattr__(self, "_derived", {})

    def __getstate__(self) -> dict:
        # the derived tables are caches, rebuilt where needed (and may hold locks)
        return {k: v for k, v in self.__dict__.items() if k != "_derived"}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.__post_init__()

    def __repr__(self) -> str:
        return f"<Mesh {len(self.vertices)} vertices, {len(self.faces)} faces>"

    def derived(self, key: str, build):
        """A table derived from this mesh alone that a shading mode keeps for its later frames,
        as the mesh keeps its own (face normals, edge tables): ``build(mesh)`` the first time
        ``key`` is asked for, the same object every time after.

        A mode's pass runs on the bands of a frame on several threads: two first calls at once
        may both build, and both get the one kept (``dict.setdefault`` is atomic), so ``build``
        must only allocate; a table that fills itself in later guards that itself.

        Parameters
        ----------
        key : str, one per kind of table (the mode's name, say).
        build : callable ``(Mesh) -> object``.
        """
        table = self._derived.get(key)
        if table is None:
            table = self._derived.setdefault(key, build(self))
        return table

    @classmethod
    def from_arrays(cls, vertices, faces, vertex_normals) -> "Mesh":
        """Build from array-likes, validating them (the public boundary): shapes, index
        range, finite values, and unit vertex normals (every mode assumes |N| = 1: Gouraud
        lights N as given, Phong renormalises, so a non-unit normal would make them disagree)."""
        v = np.ascontiguousarray(vertices, dtype=np.float64)
        f = np.ascontiguousarray(faces, dtype=np.intp)
        n = np.ascontiguousarray(vertex_normals, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"vertices must be (V, 3), got shape {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"faces must be (F, 3) triangles, got shape {f.shape}")
        if n.shape != v.shape:
            raise ValueError(f"vertex_normals must match vertices {v.shape}, got {n.shape}")
        if f.size and (f.min() < 0 or f.max() >= len(v)):
            raise ValueError(f"face indices must lie in [0, {len(v) - 1}], got [{f.min()}, {f.max()}]")
        for name, a in (("vertices", v), ("vertex_normals", n)):
            bad = ~np.isfinite(a).all(axis=1)
            if bad.any():
                raise ValueError(f"{name} must be finite; {int(bad.sum())} rows are NaN or Inf (first: row "
                                 f"{int(np.flatnonzero(bad)[0])})")
        length = np.sqrt(np.einsum("ij,ij->i", n, n))
        off = np.abs(length - 1.0) > 1e-6
        if off.any():
            raise ValueError(f"vertex_normals must be unit vectors; {int(off.sum())} have lengths from "
                             f"{length[off].min():.6g} to {length[off].max():.6g} (normalise them first, e.g. "
                             "with meshshade.kernels.normalize)")
        return cls(v, f, n)

    @cached_property
    def faces_t(self) -> np.ndarray:
        """(3, F) intp, corner k of every face: 1-D gathers beat row gathers."""
        return np.ascontiguousarray(self.faces.T)

    @cached_property
    def vertex_normals_t(self) -> np.ndarray:
        """(3, V) float64, the vertex normals' components as rows (1-D gathers)."""
        return np.ascontiguousarray(self.vertex_normals.T)

    @cached_property
    def vertices_t(self) -> np.ndarray:
        """(3, V) float64, the vertex positions' components as rows (1-D gathers; shared by
        the per-mesh tables, so a mesh of millions of vertices is transposed once)."""
        return np.ascontiguousarray(self.vertices.T)

    @cached_property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box (lo, hi), each (3,) float64."""
        vt = self.vertices_t                            # row reductions beat strided column ones
        return vt.min(axis=1), vt.max(axis=1)

    @cached_property
    def face_normals(self) -> np.ndarray:
        """(F, 3) float64 unit geometric normals (zero for degenerate faces). The signed
        volume comes from the same cross products and is kept for ``closed``."""
        normals, self.__dict__["_signed_volume"] = face_normals_and_volume(
            self.vertices, self.faces, self.vertices_t, self.faces_t)
        return normals

    def face_normals_of(self, faces: np.ndarray) -> np.ndarray:
        """(k, 3) float64 unit normals of the faces ``faces`` (k,) intp: rows of
        ``face_normals`` if that table is built, else computed for these faces alone, by
        the same arithmetic (the fallbacks of a few hard pixels need not build a table of
        every face)."""
        if "face_normals" in self.__dict__:
            return np.take(self.face_normals, faces, axis=0)
        return face_normals_soa(None, None, self.vertices_t, self.faces_t[:, faces], False)[0]

    @cached_property
    def closed(self) -> bool:
        """Closed, consistently wound and outward (see ``normals.is_closed``); reuses the
        signed volume if the face normals were built first."""
        return is_closed(self.vertices, self.faces, self.vertices_t, self.faces_t,
                         volume=self.__dict__.get("_signed_volume"))

    @property
    def edge_tables(self) -> EdgeTables:
        """Per-face tables of the corner-normal pairs, for every face (see ``EdgeTables``
        and ``edge_tables_for``)."""
        return self.edge_tables_for(None)

    def edge_tables_for(self, faces: np.ndarray | None) -> EdgeTables:
        """The edge tables with the rows of ``faces`` (k,) intp (every face when None)
        computed; rows are computed once per mesh, in batches, when first asked for.

        A frame asks only for the faces it draws: at 1M triangles and 512^2 that is about
        a sixth of them, and a fresh mesh's first frame spent most of its table time
        writing rows (and faulting in pages) for faces it never draws. Rows of faces not
        yet asked for are undefined, and ``max_angle`` covers the rows computed so far
        (so it is at least the largest angle among ``faces``).
        """
        rows = self._edge_rows
        if faces is not None:
            faces = np.asarray(faces)
            if faces.ndim != 1 or not np.issubdtype(faces.dtype, np.integer):
                raise ValueError(f"faces must be a 1-D array of face indices, got {faces.dtype} of shape {faces.shape}")
            if faces.size and (faces.min() < 0 or faces.max() >= rows.done.size):
                raise ValueError(f"face indices must lie in [0, {rows.done.size - 1}], "
                                 f"got [{faces.min()}, {faces.max()}]")
        if rows.complete:
            pass
        elif faces is None:                          # every row: by slices if none is done yet
            self._fill_edge_rows(rows, None if rows.n_done == 0 else np.flatnonzero(~rows.done))
        else:
            missing = faces[~rows.done[faces]]
            if missing.size:                         # each missing face once
                mark = np.zeros(rows.done.size, dtype=bool)
                mark[missing] = True
                self._fill_edge_rows(rows, np.flatnonzero(mark))
        return EdgeTables(rows.angle, rows.versine, rows.inv_sin, rows.max_angle)

    @cached_property
    def _edge_rows(self) -> "_EdgeRows":
        n_faces = len(self.faces)
        return _EdgeRows(*(np.empty((3, n_faces)) for _ in range(3)), done=np.zeros(n_faces, dtype=bool))

    def _fill_edge_rows(self, rows: "_EdgeRows", todo: np.ndarray | None) -> None:
        """Compute the rows of faces ``todo`` (every face when None) into ``rows``."""
        n, ft = self.vertex_normals_t, self.faces_t
        count = ft.shape[1] if todo is None else todo.size
        for lo in range(0, count, TABLE_BATCH):                      # bounded temporaries
            sl = slice(lo, min(lo + TABLE_BATCH, count)) if todo is None else todo[lo:lo + TABLE_BATCH]
            c = corners_soa(n, ft, sl)
            for k, (i, j) in enumerate(((1, 2), (0, 2), (0, 1))):    # the pair opposite corner k
                # d2 = |P - R|^2, s2 = |P + R|^2 and m = d2 + s2 (4 for unit P, R); with
                # tan(theta / 2) = d / s: theta = 2 atan2(d, s) (Kahan), 1 - cos theta =
                # 2 d2 / m and sin theta = 2 d s / m, each accurate near 0 and near pi
                d2, s2 = np.zeros(c[i][0].size), np.zeros(c[i][0].size)
                for p, r in zip(c[i], c[j]):
                    e = p - r
                    e *= e
                    d2 += e
                    np.add(p, r, out=e)
                    e *= e
                    s2 += e
                m = d2 + s2
                m = inverse_or_zero(m)                        # 0 only for zero normals: theta = 0
                d, s = np.sqrt(d2), np.sqrt(s2)
                angle = np.arctan2(d, s)
                angle *= 2.0
                rows.angle[k, sl] = angle
                if angle.size:
                    rows.max_angle = max(rows.max_angle, float(angle.max()))
                d2 *= m
                d2 *= 2.0
                rows.versine[k, sl] = d2
                d *= s
                d *= 2.0
                d *= m                                       # sin theta
                rows.inv_sin[k, sl] = inverse_or_zero(d)
        if todo is None:
            rows.done[:] = True
            rows.n_done = ft.shape[1]
        else:
            rows.done[todo] = True
            rows.n_done += todo.size

    @property
    def edge_angles(self) -> np.ndarray:
        """(3, F) float64, ``edge_tables.angle``."""
        return self.edge_tables.angle
