"""The article's Gouraud (Glassner, "Situation Normal"): unclipped N . L interpolated,
clipped per pixel, I = max(0, sum_k w_k N_k . L).

Only this form can split a facet's linear piece at the shadow boundary (the article's
sine profile "is five facets, not four"). Duff (1979): I_Phong = max(0, I_G / s) exactly,
with s the lerped normal's length.
"""

from __future__ import annotations

import numpy as np

from .common import finish
from .gouraud import interpolate_vertex_light
from .registry import ModeResult, ModeSpec, VertexLighting, register

__all__ = ["gouraud_signed", "interpolate_diffuse_per_light", "shade_gouraud_signed"]


def gouraud_signed(corner_light: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The article's Gouraud per pixel: max(0, sum_k w_k I_k).

    Parameters
    ----------
    corner_light : (3, n) float64, unclipped N . L at the three corners.
    weights : (3, n) float64, interpolation weights (>= 0, summing to 1).

    Returns
    -------
    (n,) float64
    """
    return np.maximum(np.einsum("kn,kn->n", weights, corner_light), 0.0)


def shade_gouraud_signed(gbuf, ctx) -> ModeResult:
    """The article's Gouraud: I = max(0, sum_k w_k N_k . L), clipped after interpolating.

    Only this form can split a facet's linear piece at the shadow boundary
    (the article's sine profile "is five facets, not four"). Duff (1979):
    I_Phong = max(0, I_G / s) exactly, with s the lerped normal's length.
    """
    return finish("gouraud-signed", gbuf, interpolate_vertex_light(gbuf, ctx, clip=False))


def interpolate_diffuse_per_light(interpolate, n_lights: int) -> np.ndarray:
    """Under effects, the article's form light by light: the vertices' total intensity
    interpolated, with its clipped diffuse part replaced by each light's diffuse part
    interpolated unclipped and clipped after (Glassner's I = kd max(0, N . L) is per
    light, so a light behind the surface must not subtract from the others).
    ``VertexLighting.combine``: returns (n,) float64."""
    total = interpolate(lambda parts: parts.total)
    total -= interpolate(lambda parts: parts.diffuse_clipped)
    for k in range(n_lights):
        total += np.maximum(interpolate(lambda parts, k=k: parts.diffuse_unclipped[k]), 0.0)
    return total


register(ModeSpec(
    name="gouraud-signed", summary="the article's Gouraud: unclipped N.L interpolated, clipped per pixel",
    shade=shade_gouraud_signed, needs={"vertex-light", "runs"}, per_pixel_normal=False,
    effects=VertexLighting(interpolate_diffuse_per_light), order=2.0, default=True))
