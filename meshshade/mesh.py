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

__all__ = ["Mesh"]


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
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box (lo, hi), each (3,) float64."""
        vt = np.ascontiguousarray(self.vertices.T)      # row reductions beat strided column ones
        return vt.min(axis=1), vt.max(axis=1)

    @cached_property
    def face_normals(self) -> np.ndarray:
        """(F, 3) float64 unit geometric normals (zero for degenerate faces)."""
        from .normals import face_normals

        return face_normals(self.vertices, self.faces)

    @cached_property
    def closed(self) -> bool:
        """Closed, consistently wound and outward (see ``normals.is_closed``)."""
        from .normals import is_closed

        return is_closed(self.vertices, self.faces)

    @cached_property
    def edge_angles(self) -> np.ndarray:
        """(3, F) float64: angle between the corner normals opposite corner k, by
        Kahan's ``2 atan2(|P - R|, |P + R|)`` (accurate near 0 and pi; no acos)."""
        from .kernels import angle_between_soa, corners_soa
        from .normals import TABLE_BATCH

        n, ft = self.vertex_normals_t, self.faces_t
        out = np.empty((3, ft.shape[1]))
        for lo in range(0, ft.shape[1], TABLE_BATCH):                # bounded temporaries
            sl = slice(lo, lo + TABLE_BATCH)
            c = corners_soa(n, ft, sl)
            out[0, sl] = angle_between_soa(c[1], c[2])
            out[1, sl] = angle_between_soa(c[0], c[2])
            out[2, sl] = angle_between_soa(c[0], c[1])
        return out

    @cached_property
    def edge_trig(self) -> tuple[np.ndarray, np.ndarray]:
        """(cos theta, 1 / sin theta) of ``edge_angles``, each (3, F); 1/sin is 0
        where theta = 0 (equal normals, where slerp is exact with c0 = 1, c1 = 0)."""
        from .kernels import sin_cos
        from .normals import TABLE_BATCH

        a = self.edge_angles.ravel()
        cos, inv_sin = np.empty(a.size), np.zeros(a.size)
        for lo in range(0, a.size, TABLE_BATCH):                     # bounded temporaries
            sl = slice(lo, lo + TABLE_BATCH)
            s, cos[sl] = sin_cos(a[sl])
            np.divide(1.0, s, out=inv_sin[sl], where=s > 0)
        return cos.reshape(3, -1), inv_sin.reshape(3, -1)
