"""The plan: which stages a render runs, each with the reason.

``stage_needs`` is the one function behind both the plan (``plan``) and what the frame
builds (``frame.shade_mesh``), so the two cannot drift apart. Only what is asked for
runs: only the requested modes are shaded; the perspective weights only for a
perspective camera; vertex lighting only for the modes that light vertices; the
reference and the scores only when scores are on; FLIP, a stage of its own (it costs more
than the other scores together), only when a FLIP score is asked for.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from ..metrics.flip import flip_radius
from ..request import FLIP_SCORES, RenderRequest
from ..shading.registry import MODES, PixelNormals, VertexLighting

__all__ = ["Stage", "EFFECT_STAGES", "stage_needs", "plan", "describe"]


@dataclass(frozen=True)
class Stage:
    """One planned stage and the reason it runs."""

    name: str
    reason: str


#: The closed list of effect stages (docs/scenes.md).
EFFECT_STAGES = ("interpolate:position", "light-vectors", "light-vectors:vertex", "view-vectors", "diffuse",
                 "ambient", "specular", "supersample")


def _effect_stages(request) -> list:
    fx = request.effects
    evaluation = {m: MODES[m].require_effects() for m in request.modes}
    vertex = [m for m in request.modes if isinstance(evaluation[m], VertexLighting)]
    pixel = [m for m in request.modes if isinstance(evaluation[m], PixelNormals)]
    spec = fx.material.specular is not None
    out = []
    if fx.samples_per_pixel > 1:
        n = int(math.isqrt(fx.samples_per_pixel))
        out.append(Stage("supersample", f"{n}x{n} ordered grid per pixel, box-filtered (the reference too)"))
    if pixel and (fx.has_point or (spec and request.projection == "perspective")):
        out.append(Stage("interpolate:position", "per-pixel positions for " + ", ".join(pixel) +
                         (": point lights" if fx.has_point else ": perspective view vectors")))
    if fx.has_point:
        if pixel:
            out.append(Stage("light-vectors", "a point light's direction varies per pixel (" + ", ".join(pixel) + ")"))
        if vertex:
            out.append(Stage("light-vectors:vertex", ", ".join(vertex) +
                             " light the vertices, each with its own light vector"))
    if spec:
        out.append(Stage("view-vectors", "the specular term needs V (" +
                         ("per pixel: perspective" if request.projection == "perspective" else "constant: orthographic")
                         + ")"))
    out.append(Stage("diffuse", f"{len(fx.lights)} light(s), kd = {fx.material.kd:g}"))
    if fx.material.ambient > 0:
        out.append(Stage("ambient", f"ambient = {fx.material.ambient:g}"))
    if spec:
        sp = fx.material.specular
        out.append(Stage("specular", f"{'Phong illumination' if sp.model == 'phong' else 'Blinn-Phong'}, "
                                     f"ks = {sp.ks:g}, exponent = {sp.exponent:g}"))
    return out


def describe(obj) -> str:
    return str(obj) if isinstance(obj, (str, os.PathLike)) else type(obj).__name__


def stage_needs(modes, effects=None, *, want_normals: bool = False, projection: str = "orthographic",
                buffers: bool = False) -> dict[str, list[str]]:
    """The core stages a frame needs, each with what needs it: the one source of both the
    plan (``plan``) and what ``shade_mesh`` builds, so the two cannot drift apart.

    Parameters
    ----------
    modes : sequence of registered mode names
    effects : meshshade.scene.Effects or None (None, or simple: the fast scalar passes)
    want_normals : the explicit per-pixel normals are wanted (scores or the G-buffer file)
    projection : "orthographic" or "perspective"
    buffers : the G-buffer file is written (its depth interpolates with the weights)

    Returns
    -------
    dict stage name -> list of str (the modes or uses that need it)
    """
    needs: dict[str, list[str]] = {}

    def add(stage, why):
        needs.setdefault(stage, [])
        if why not in needs[stage]:
            needs[stage].append(why)

    simple = effects is None or effects.simple
    specs = [MODES[m] for m in modes]
    for spec in specs:                    # as ``RenderRequest`` refuses it (ModeSpec.projections)
        spec.require_projection(projection)
    if simple:
        for spec in specs:
            for n in sorted(spec.needs):
                add(n, spec.name)
        if want_normals:
            for spec in specs:
                for n in sorted(spec.normal_needs - spec.needs):
                    add(n, f"{spec.name}'s per-pixel normals")
    else:
        # the general lighting path (``lighting.shade_with_effects``): what each mode's
        # evaluation under effects reads (per-pixel weights and corners, face normals), its own
        # vertex lighting; no runs, no scalar N.L tables, no edge tables
        specular = effects.material.specular is not None
        need_pos = effects.has_point or (specular and projection == "perspective")
        for spec in specs:
            evaluation = spec.require_effects()
            for n in sorted(evaluation.needs):
                add(n, f"{spec.name} under the scene's lighting")
            if isinstance(evaluation, PixelNormals) and need_pos:       # lit per pixel, at the pixel
                add("weights", "the interpolated positions")
    if buffers:
        add("weights", "the G-buffer file's depth")
    if projection == "perspective":
        # perspective-correct interpolation: for the modes that interpolate across faces
        users = [m for m in modes if MODES[m].interpolates] + (["the per-pixel weights"] if "weights" in needs else [])
        for u in users:
            add("weights:perspective", u)
    return needs


def plan(request: RenderRequest) -> tuple[Stage, ...]:
    """The stages ``render(request)`` will run, in order, each with its reason.

    Only what is asked for: only the requested modes are shaded; the
    perspective weights only for a perspective camera; vertex lighting only
    for the modes whose specs read it; the reference and scores only unless ``scores=False``;
    the stage ``flip`` only with a FLIP score (``"flip"``, ``"flip-hdr"``).
    """
    needs = stage_needs(request.modes, request.effects, want_normals=bool(request.scores) or request.buffers,
                        projection=request.projection, buffers=request.buffers)
    if request.mesh is None:
        stages = [Stage("tessellate", f"{request.shape} at {request.facets} facets")]
    else:
        stages = [Stage("load", f"mesh {describe(request.mesh)}")]
    if request.normals not in (None, "analytic", "file"):
        why = f"--normals {request.normals} estimates vertex normals"
        if request.crease is not None:
            why += f", split at creases over {request.crease:g} degrees"
        stages.append(Stage(f"normals:{request.normals}", why))
    elif request.normals is None:
        stages.append(Stage("normals:file-or-angle", "the file's normals if it has them, else angle-weighted"))
    if request.surface != "mesh":
        what = (f"Phong tessellation (shape factor {request.shape_factor:g})" if request.surface == "phong-tessellation"
                else "PN triangles (cubic geometry, quadratic normals)")
        n = 2 ** request.surface_level
        stages.append(Stage("refine", f"--surface {request.surface}: each triangle drawn as {what}, "
                            f"level {request.surface_level} ({n * n} sub-triangles, carrying the patch's normals)"))
    if "face-normals" in needs:
        stages.append(Stage("face-normals", "needed by " + ", ".join(needs["face-normals"]) +
                            " (before rasterizing: closedness, for culling, reuses their cross products)"))
    stages.append(Stage("rasterize", "every mode shades the G-buffer"))
    if "weights:perspective" in needs:
        stages.append(Stage("weights:perspective", "perspective camera: perspective-correct interpolation, for "
                            + ", ".join(needs["weights:perspective"])))
    why = {"vertex-light": "vertex intensities, for ",
           "vertex-dot-light": "N.L at the vertices (the ends of edge slerps), for ",
           "runs": "G-buffer runs (one face, one row), set up once and expanded along the row, for ",
           "edge-angles": "corner-normal angles of the faces drawn (each face's once per mesh), for ",
           "weights": "per-pixel barycentric weights, for ",
           "face-light": "face intensities (N.L per face), for "}
    for n in ("runs", "weights", "edge-angles", "vertex-light", "vertex-dot-light", "face-light"):
        if n in needs:
            stages.append(Stage(n, why.get(n, "needed by ") + ", ".join(needs[n])))
    fx = request.effects
    if not fx.simple:
        stages += _effect_stages(request)
    for m in request.modes:
        stages.append(Stage(f"shade:{m}", "requested mode"))
    per_pixel = [m for m in request.modes if MODES[m].per_pixel_normal]
    if per_pixel and (request.scores or request.buffers or not fx.simple):
        why = ("normal_error_deg" if request.scores else "the G-buffer file") if fx.simple or request.scores \
            else "the scene's effects"
        stages.append(Stage("interpolate:normal", f"{why} needs per-pixel normals of " + ", ".join(per_pixel)))
    if request.scores and request.mesh is not None:
        what = (f"the finer mesh {describe(request.reference)}" if request.reference is not None
                else "the piecewise-smooth Loop limit surface of the input")
        stages.append(Stage("reference", f"scores compare against {what}, Phong-shaded"))
    elif request.scores:
        stages.append(Stage("reference", "scores compare against the analytic surface"))
    if request.scores:
        base = [s for s in request.scores if s not in FLIP_SCORES]
        stages.append(Stage("scores", f"{', '.join(base)} of every mode (--no-scores turns them off)"))
    flip = [s for s in request.scores if s in FLIP_SCORES]
    if flip:
        inputs = {"LDR": "LDR: the 8-bit sRGB images as written", "HDR": "HDR: the linear images"}
        what = ", ".join(f"{s} ({inputs[FLIP_SCORES[s]]})" for s in flip)
        stages.append(Stage("flip", f"NVIDIA FLIP of every mode asked for: {what}, at {request.ppd:.4g} ppd, the "
                            f"surface mask eroded by {flip_radius(request.ppd)} px; its own stage, about 0.3 s per "
                            "512x512 image in LDR, several times that in HDR (one LDR-FLIP per exposure)"))
    return tuple(stages)
