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

    Values are constant per face, so one intensity per face, gathered per pixel.
    """
    fn, face = ctx.mesh.face_normals, gbuf.face
    # one gather per pixel from a per-face table, the mode's floor: the per-run values
    # repeated along the runs chunk by chunk made the whole pass 1.5 to 1.6 times as long at
    # 40k and 1M triangles (as fast only where runs are long, 360 triangles at 2048^2, and
    # ``np.repeat`` is a fill). ``A @ L`` gives a row the same bits whichever rows are in the
    # batch, and the sign and the clip are elementwise, so both branches give the same bits
    if len(fn) <= face.size:
        table = fn @ ctx.light                                 # (F,)
        if not gbuf.all_front:
            table *= gbuf.face_sign
        values = clip_at_zero(table, out=table).take(face)
    else:                                                  # more faces than pixels
        # np.take gathers rows 2.5 to 6x as fast as fancy indexing (docs/performance.md: row gathers)
        values = np.take(fn, face, axis=0) @ ctx.light         # (n,)
        if not gbuf.all_front:
            values *= gbuf.face_sign[face]
        clip_at_zero(values, out=values)
    normal = flat_normals(gbuf, ctx) if ctx.want_normals else None
    return finish("flat", gbuf, values, normal)


def _normals_under_effects(gbuf, ctx):
    # the face normal, lit per pixel (constant per face only under directional diffuse light)
    return flat_normals(gbuf, ctx), {}


register(ModeSpec(
    name="flat", summary="the face normal, constant per face", shade=shade_flat,
    needs={"face-normals"}, per_pixel_normal=True,
    effects=PixelNormals(_normals_under_effects, needs={"face-normals"}),
    interpolates=False, order=1.0, default=True))
