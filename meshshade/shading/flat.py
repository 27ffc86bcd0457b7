"""Flat shading: the unit face normal, constant per face (the faceted baseline of
Glassner, "Situation Normal").

I = max(0, N_f . L), with N_f the face normal flipped toward the viewer on back faces.
"""

from __future__ import annotations

import numpy as np

from .common import clip_at_zero, finish
from .registry import ModeResult, ModeSpec, PixelNormals, register

__all__ = ["flat_normals", "shade_flat"]


def _pixel_sign(gbuf) -> np.ndarray | float:
    return 1.0 if gbuf.all_front else gbuf.face_sign[gbuf.face]


def flat_normals(gbuf, ctx) -> np.ndarray:
    """The unit face normal at every covered pixel, flipped toward the viewer on back faces.

    Returns
    -------
    (n, 3) float64
    """
    return np.take(ctx.mesh.face_normals, gbuf.face, axis=0) * np.reshape(_pixel_sign(gbuf), (-1, 1))


def shade_flat(gbuf, ctx) -> ModeResult:
    """Flat shading: the unit face normal, flipped toward the viewer on back faces.

    Values are constant per face: the frame's table of N_f . L per face (the ``face-light``
    stage, made once for every band of the frame), gathered per pixel, flipped and clipped per
    pixel, so that no band does work per face. A context built without the table (a caller of
    the passes outside the pipeline) gets it computed here.
    """
    face = gbuf.face
    table = ctx.face_light if ctx.face_light is not None else ctx.mesh.face_normals @ ctx.light
    values = table.take(face)
    if not gbuf.all_front:
        values *= gbuf.face_sign.take(face)
    clip_at_zero(values, out=values)
    normal = flat_normals(gbuf, ctx) if ctx.want_normals else None
    return finish("flat", gbuf, values, normal)


def _normals_under_effects(gbuf, ctx):
    # the face normal, lit per pixel (constant per face only under directional diffuse light)
    return flat_normals(gbuf, ctx), {}


register(ModeSpec(
    name="flat", summary="the face normal, constant per face", shade=shade_flat,
    needs={"face-normals", "face-light"}, per_pixel_normal=True,
    effects=PixelNormals(_normals_under_effects, needs={"face-normals"}),
    interpolates=False, order=1.0, default=True))
