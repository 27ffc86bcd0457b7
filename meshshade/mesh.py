"""A triangle mesh prepared for shading, with its per-mesh tables computed once.

Derived arrays are computed on first use and cached (after trimesh's cached
``vertex_normals``), so a sweep or benchmark that renders the same mesh many
times pays for them once (PERFORMANCE.md: per-mesh tables are cached per
mesh, not per frame).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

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
        The largest theta (0 for a mesh without faces): a pass can skip per-pixel tests
        for nearly antiparallel pairs that the mesh does not have.
    """

    angle: np.ndarray
    versine: np.ndarray
    inv_sin: np.ndarray
    max_angle: float


@dataclass(frozen=True, eq=False)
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

    @classmethod
    def from_arrays(cls, vertices, faces, vertex_normals) -> "Mesh":
        """Build from array-likes, validating shapes (the public boundary)."""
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
        from .normals import face_normals_and_volume

        normals, self.__dict__["_signed_volume"] = face_normals_and_volume(
            self.vertices, self.faces, self.vertices_t, self.faces_t)
        return normals

    @cached_property
    def closed(self) -> bool:
        """Closed, consistently wound and outward (see ``normals.is_closed``); reuses the
        signed volume if the face normals were built first."""
        from .normals import is_closed

        return is_closed(self.vertices, self.faces, self.vertices_t, self.faces_t,
                         volume=self.__dict__.get("_signed_volume"))

    @cached_property
    def edge_tables(self) -> EdgeTables:
        """Per-face tables of the corner-normal pairs, in one batched pass (see
        ``EdgeTables``)."""
        from .kernels import corners_soa, inverse_or_zero
        from .normals import TABLE_BATCH

        n, ft = self.vertex_normals_t, self.faces_t
        angle, versine, inv_sin = (np.empty((3, ft.shape[1])) for _ in range(3))
        for lo in range(0, ft.shape[1], TABLE_BATCH):                # bounded temporaries
            sl = slice(lo, lo + TABLE_BATCH)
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
                angle[k, sl] = np.arctan2(d, s)
                angle[k, sl] *= 2.0
                d2 *= m
                d2 *= 2.0
                versine[k, sl] = d2
                d *= s
                d *= 2.0
                d *= m                                       # sin theta
                inv_sin[k, sl] = inverse_or_zero(d)
        return EdgeTables(angle, versine, inv_sin, float(angle.max(initial=0.0)))

    @property
    def edge_angles(self) -> np.ndarray:
        """(3, F) float64, ``edge_tables.angle``."""
        return self.edge_tables.angle
