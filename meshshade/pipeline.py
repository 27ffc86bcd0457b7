"""The render pipeline: plan, then run only the planned stages.

Data flows one way: surface -> tessellate -> (normals) -> camera -> rasterize
-> G-buffer -> shade (one pass per mode) -> reference -> scores -> report.
Frozen dataclasses pass between the stages; nothing is global.

``plan(request)`` lists the stages that the requested modes, metrics and
outputs need, each with the reason; ``render(request)`` runs exactly those.
"""

from __future__ import annotations

import math
import os
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import numpy as np

from .camera import Camera, frame_camera
from . import shading
from .normals import winding_number
from .raster import rasterize
from .shading import MODES, ShadeContext, get_shader, resolve_modes

# the frame's own modules are imported with the pipeline, not by its first frame (the CLI
# imports the pipeline only when it renders, so ``--help`` stays fast)
shading.load_modes()

__all__ = ["RenderRequest", "Stage", "plan", "render", "compare", "RenderResult", "Comparison", "shade_mesh",
           "ShadedMesh",
           "NORMAL_KINDS", "DEFAULT_LIGHT"]

NORMAL_KINDS = ("analytic", "file", "uniform", "area", "angle", "max")
DEFAULT_LIGHT = (-1 / math.sqrt(3), 1 / math.sqrt(3), 1 / math.sqrt(3))
DEFAULT_FACETS = {"sphere": 16, "cylinder": 16, "sine": 8, "sine2": 8}
#: The icosphere's default subdivision level: 1280 triangles.
DEFAULT_ICO_LEVEL = 3


def _unit_light(light) -> tuple[float, float, float]:
    arr = np.asarray(light, dtype=np.float64).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"light must be three finite numbers X,Y,Z (the direction toward the light), got {light!r}")
    m = np.max(np.abs(arr))
    if m == 0:
        raise ValueError("light direction must not be zero; give the direction toward the light, e.g. -1,1,1")
    arr = arr / m
    arr = arr / np.linalg.norm(arr)
    return tuple(float(x) for x in arr)


@dataclass(frozen=True)
class RenderRequest:
    """Everything one render needs; validated once, here.

    Parameters
    ----------
    shape : {"sphere", "cylinder", "sine", "sine2"}
        The procedural shape (ignored when ``mesh`` is given).
    params : dict
        Surface parameters (e.g. ``{"radius": 1.0}``); defaults per shape.
    facets : int or None
        Tessellation density (shape's default when None).
    sphere_kind : {"uv", "ico"}
    modes : tuple of str, or "all"
    normals : {"analytic", "file", "uniform", "area", "angle", "max"} or None
        None means "analytic" for a shape, and for a mesh "file" when it has
        normals, else "angle".
    mesh : path, trimesh.Trimesh or pyvista.PolyData, optional
        A real mesh instead of a procedural shape.
    reference : path, trimesh.Trimesh or pyvista.PolyData, optional
        A finer mesh of the same object, the reference for a real mesh (Phong
        shading of its own normals). Without it, a Loop-subdivided copy of the
        input is used.
    crease : float, optional
        Split vertices where adjacent faces meet at more than this many degrees
        (estimated normals only); without it every edge is smoothed.
    size : (W, H)
    light : (3,) direction toward the light; normalised here.
    projection : {"orthographic", "perspective"}
    eye, target, up : optional 3-vectors overriding the default framing.
    height : float, optional, orthographic view height (world units).
    fov_deg : float, optional, perspective vertical field of view.
    scores : bool
        Compute the reference and the scores.
    buffers : bool
        Also write the G-buffer.
    max_memory : int, optional
        Refuse renders estimated to need more bytes than this (default:
        ``MemAvailable``). Checked before anything is allocated.
    effects : meshshade.scene.Effects, optional
        Lights, material and supersampling (from a scene file). Without it the
        scene is one directional light toward ``light``, diffuse only.
    """

    shape: str = "sphere"
    params: dict = field(default_factory=dict)
    facets: int | None = None
    sphere_kind: str = "uv"
    modes: tuple = ("flat", "gouraud", "gouraud-signed", "phong", "slerp")
    normals: str | None = None
    mesh: object = None
    reference: object = None
    crease: float | None = None
    size: tuple = (512, 512)
    light: tuple = DEFAULT_LIGHT
    projection: str = "orthographic"
    eye: tuple | None = None
    target: tuple | None = None
    up: tuple | None = None
    height: float | None = None
    fov_deg: float | None = None
    scores: bool = True
    buffers: bool = False
    max_memory: int | None = None
    effects: object = None

    def __post_init__(self):
        from assets_gen import SHAPES

        if self.mesh is None and self.shape not in SHAPES:
            raise ValueError(f"unknown shape {self.shape!r}; expected one of {', '.join(SHAPES)}")
        object.__setattr__(self, "modes", resolve_modes(self.modes))
        if self.normals is not None and self.normals not in NORMAL_KINDS:
            raise ValueError(f"unknown normals {self.normals!r}; expected one of {', '.join(NORMAL_KINDS)}")
        if self.mesh is None:
            if self.normals is None:
                object.__setattr__(self, "normals", "analytic")
            if self.normals == "file":
                raise ValueError(f"--normals file needs a mesh file; the procedural {self.shape} has exact "
                                 "normals: use --normals analytic or an estimate (uniform, area, angle, max)")
            if self.reference is not None:
                raise ValueError("--reference is for real meshes; a procedural shape is scored against its "
                                 "analytic surface")
        elif self.normals == "analytic":
            raise ValueError("--normals analytic needs an analytic surface, which a mesh file does not have; "
                             "use file, uniform, area, angle or max")
        if self.crease is not None:
            if not (math.isfinite(self.crease) and 0 <= self.crease <= 180):
                raise ValueError(f"--crease must be an angle in [0, 180] degrees, got {self.crease!r}")
            if self.normals in ("analytic", "file"):
                raise ValueError(f"--crease splits estimated normals; it cannot apply to --normals {self.normals}")
            if self.mesh is None:
                raise ValueError("--crease applies to mesh files; procedural shapes carry their own exact normals")
        object.__setattr__(self, "light", _unit_light(self.light))
        from .scene import DIRECTIONAL_DIFFUSE

        if self.effects is None:
            object.__setattr__(self, "effects", DIRECTIONAL_DIFFUSE(self.light))
        else:
            first = self.effects.lights[0]
            if first.type == "directional":
                object.__setattr__(self, "light", _unit_light(first.to_light))
        if self.projection not in ("orthographic", "perspective"):
            raise ValueError(f"camera must be 'orthographic' or 'perspective', got {self.projection!r}")
        w, h = self.size
        if isinstance(w, bool) or int(w) != w or int(h) != h or w < 1 or h < 1:
            raise ValueError(f"size must be two positive integers W, H, got {self.size!r}")
        object.__setattr__(self, "size", (int(w), int(h)))
        if self.facets is not None:
            facets = self.facets
        elif self.shape == "sphere" and self.sphere_kind == "ico":
            facets = DEFAULT_ICO_LEVEL                   # --facets is the subdivision level there
        else:
            facets = DEFAULT_FACETS[self.shape]
        if isinstance(facets, bool) or not isinstance(facets, (int, np.integer)) or facets < 0:
            raise ValueError(f"facets must be a non-negative integer, got {facets!r}")
        object.__setattr__(self, "facets", int(facets))
        if self.sphere_kind not in ("uv", "ico"):
            raise ValueError(f"sphere kind must be 'uv' or 'ico', got {self.sphere_kind!r}")
        if self.height is not None and not (math.isfinite(self.height) and self.height > 0):
            raise ValueError(f"height must be a positive number of world units, got {self.height!r}")
        if self.fov_deg is not None and not (0 < self.fov_deg < 180):
            raise ValueError(f"fov must be in (0, 180) degrees, got {self.fov_deg!r}")
        if self.max_memory is not None and not self.max_memory > 0:
            raise ValueError(f"max_memory must be a positive number of bytes, got {self.max_memory!r}")

    def surface(self):
        """The analytic surface (assets_gen), built from shape and params."""
        from assets_gen import make_surface

        return make_surface(self.shape, **self.params)


@dataclass(frozen=True)
class Stage:
    """One planned stage and the reason it runs."""

    name: str
    reason: str


#: The closed list of effect stages (README, "Scenes").
EFFECT_STAGES = ("interpolate:position", "light-vectors", "light-vectors:vertex", "view-vectors", "diffuse",
                 "ambient", "specular", "supersample")


def _effect_stages(request) -> list:
    fx = request.effects
    gouraud = [m for m in request.modes if m.startswith("gouraud")]
    pixel = [m for m in request.modes if not m.startswith("gouraud")]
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
        if gouraud:
            out.append(Stage("light-vectors:vertex", "Gouraud lights the vertices, each with its own light vector"))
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


def _describe(obj) -> str:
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
    if simple:
        for m in modes:
            for n in sorted(MODES[m].needs):
                add(n, m)
        if want_normals and "phong" in modes:
            add("weights", "phong's per-pixel normals")
    else:
        # the general lighting path (``lighting.shade_with_effects``): per-pixel weights and
        # corners, its own vertex lighting; no runs, no scalar N.L tables, no edge tables
        spec = effects.material.specular is not None
        need_pos = effects.has_point or (spec and projection == "perspective")
        for m in modes:
            if m == "flat":
                add("face-normals", "flat under the scene's lighting")
            elif m.startswith("gouraud") or m in ("phong", "spherical"):
                add("weights", f"{m} under the scene's lighting")
            if m == "spherical":
                add("face-normals", "spherical")
            if not m.startswith("gouraud") and need_pos:       # lit per pixel, at the pixel
                add("weights", "the interpolated positions")
    if buffers:
        add("weights", "the G-buffer file's depth")
    if projection == "perspective":
        # perspective-correct interpolation: everything but flat interpolates across faces
        users = [m for m in modes if m != "flat"] + (["the per-pixel weights"] if "weights" in needs else [])
        for u in users:
            add("weights:perspective", u)
    return needs


def plan(request: RenderRequest) -> tuple[Stage, ...]:
    """The stages ``render(request)`` will run, in order, each with its reason.

    Only what is asked for: only the requested modes are shaded; the
    perspective weights only for a perspective camera; vertex lighting only
    for Gouraud modes; the reference and scores only unless ``scores=False``.
    """
    needs = stage_needs(request.modes, request.effects, want_normals=request.scores or request.buffers,
                        projection=request.projection, buffers=request.buffers)
    if request.mesh is None:
        stages = [Stage("tessellate", f"{request.shape} at {request.facets} facets")]
    else:
        stages = [Stage("load", f"mesh {_describe(request.mesh)}")]
    if request.normals not in (None, "analytic", "file"):
        why = f"--normals {request.normals} estimates vertex normals"
        if request.crease is not None:
            why += f", split at creases over {request.crease:g} degrees"
        stages.append(Stage(f"normals:{request.normals}", why))
    elif request.normals is None:
        stages.append(Stage("normals:file-or-angle", "the file's normals if it has them, else angle-weighted"))
    if "face-normals" in needs:
        stages.append(Stage("face-normals", "needed by " + ", ".join(needs["face-normals"]) +
                            " (before rasterizing: closedness, for culling, reuses their cross products)"))
    stages.append(Stage("rasterize", "every mode shades the G-buffer"))
    if "weights:perspective" in needs:
        stages.append(Stage("weights:perspective", "perspective camera: perspective-correct interpolation, for "
                            + ", ".join(needs["weights:perspective"])))
    why = {"vertex-light": "Gouraud's vertex intensities, for ",
           "vertex-dot-light": "N.L at the vertices: the slerp's edge ends, for ",
           "runs": "G-buffer runs (one face, one row), set up once and expanded along the row, for ",
           "edge-angles": "corner-normal angles of the faces drawn (each face's once per mesh), for ",
           "weights": "per-pixel barycentric weights, for "}
    for n in ("runs", "weights", "edge-angles", "vertex-light", "vertex-dot-light"):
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
        what = (f"the finer mesh {_describe(request.reference)}" if request.reference is not None
                else "a Loop-subdivided copy of the input")
        stages.append(Stage("reference", f"scores compare against {what}, Phong-shaded"))
    elif request.scores:
        stages.append(Stage("reference", "scores compare against the analytic surface"))
    if request.scores:
        stages.append(Stage("scores", "scores are on (--no-scores turns them off)"))
    return tuple(stages)


@dataclass(frozen=True)
class RenderResult:
    """What ``render`` returns.

    Attributes
    ----------
    request : RenderRequest
    plan : tuple of Stage, the stages that ran.
    mesh : trimesh.Trimesh, the tessellation.
    camera : Camera
    gbuffer : GBuffer
    modes : dict name -> ModeResult (images are (H, W) float64).
    reference : Reference or None
    scores : dict name -> Scores, or None without scores.
    surface_mask : (H, W) bool or None, covered by both mesh and true surface.
    normals_error_deg : dict or None, estimated vs analytic vertex normals.
    reference_info : dict, what the reference was (analytic, finer mesh, Loop subdivision).
    shaded_mesh : meshshade.mesh.Mesh, the geometry and vertex normals actually shaded.
    coverage : (H, W) float64, the covered fraction of each pixel (0 or 1 without supersampling).
        With supersampling the G-buffer is at the supersampled resolution and the images
        and scores at the output resolution.
    time_s : dict stage -> seconds (``shade`` times are per mode in ``mode_time_s``).
    mode_time_s : dict mode -> seconds.
    diagnostics : dict
    """

    request: RenderRequest
    plan: tuple
    mesh: object
    camera: Camera
    gbuffer: object
    modes: dict
    reference: object
    scores: dict | None
    surface_mask: object
    normals_error_deg: dict | None
    time_s: dict
    mode_time_s: dict
    diagnostics: dict
    reference_info: dict = field(default_factory=dict)
    shaded_mesh: object = None
    coverage: object = None


@dataclass(frozen=True)
class Comparison:
    """What ``compare`` returns: scores and timings, no images."""

    plan: tuple
    scores: dict
    time_s: dict
    mode_time_s: dict
    diagnostics: dict


class _Clock:
    def __init__(self):
        self.times: dict[str, float] = {}

    @contextmanager
    def __call__(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - t0


@dataclass(frozen=True)
class ShadedMesh:
    """What ``shade_mesh`` returns: the G-buffer, one ``ModeResult`` per mode, times, diagnostics."""

    gbuffer: object
    modes: dict
    mode_time_s: dict
    diagnostics: dict


def shade_mesh(mesh, camera: Camera, light, modes, may_cull: bool = True, want_normals: bool = False,
               clock=None, effects=None) -> ShadedMesh:
    """Rasterize a triangle mesh once and shade it in every requested mode.

    The part of the pipeline shared by analytic shapes and any other mesh.

    Parameters
    ----------
    mesh : meshshade.mesh.Mesh
        Vertices, faces and unit vertex normals; its per-mesh tables are
        cached on it, so rendering it again reuses them.
    camera : Camera
    light : (3,) direction toward the light (normalised here).
    modes : tuple of registered mode names, or "all".
    may_cull : bool
        Allow back-face culling; it then happens only if the mesh is closed,
        consistently wound and outward, and the eye is outside it.
    want_normals : bool
        Also compute each mode's per-pixel normal.
    clock : optional timer used by ``render`` to time the stages.
    effects : meshshade.scene.Effects, optional
        Lights and material beyond the article's single directional diffuse light
        (then ``light`` is ignored and the general lighting path runs).

    Raises
    ------
    ValueError if geometry lies behind a perspective camera's near plane.
    """
    clock = clock or _Clock()
    modes = resolve_modes(modes)
    light = np.asarray(_unit_light(light))
    needs = stage_needs(modes, effects, want_normals=want_normals, projection=camera.projection)
    proj = camera.project(mesh.vertices)
    if camera.projection == "perspective" and np.any(proj.depth <= camera.near):
        raise ValueError(
            f"geometry lies behind the perspective camera's near plane (nearest vertex at depth "
            f"{proj.depth.min():.4g}, near plane at {camera.near:.4g}); move --eye further from the shape")
    # per-mesh tables: computed on first use and cached on the mesh; the face normals
    # first, so that closedness (for culling) reuses their cross products for the volume
    if "face-normals" in needs:
        with clock("face-normals"):
            mesh.face_normals
    with clock("rasterize"):
        closed = may_cull and mesh.closed
        eye = np.asarray(camera.eye)
        lo, hi = mesh.bounds
        # outside the bounding box the eye is outside; only inside it is the winding number needed
        eye_inside = closed and bool(np.all((eye >= lo) & (eye <= hi))) and \
            winding_number(eye, mesh.vertices, mesh.faces) > 0.5
        cull = closed and not eye_inside
        gbuf = rasterize(proj.xy, proj.depth01, proj.inv_w, proj.depth, mesh.faces, camera.size,
                         cull_back=cull, perspective=camera.projection == "perspective", faces_t=mesh.faces_t)
    diagnostics = dict(back_face_culling=bool(cull), eye_inside_closed_mesh=bool(eye_inside),
                       degenerate_faces=gbuf.stats.faces_degenerate, culled_faces=gbuf.stats.faces_culled,
                       covered_pixels=int(gbuf.pixel.size))
    # deferred G-buffer fields, built once for every pass that reads them
    if "runs" in needs:
        with clock("runs"):
            gbuf.runs.chunks
    if "weights" in needs:
        with clock("weights"):
            gbuf.weights
    tables = None
    if "edge-angles" in needs:
        with clock("edge-angles"):
            # the rows of the faces drawn: a fresh mesh's first frame computes no others
            tables = mesh.edge_tables_for(gbuf.runs.face)
    vlight = None
    for stage in ("vertex-light", "vertex-dot-light"):       # one table, timed as the stage planned
        if stage in needs:
            with clock(stage):
                vlight = mesh.vertex_normals @ light
            break
    ctx = ShadeContext(light=light, mesh=mesh, vertex_light=vlight, want_normals=want_normals,
                       edge_tables=tables)
    results, mode_times = {}, {}
    for m in modes:
        t0 = time.perf_counter()
        if effects is None or effects.simple:
            results[m] = get_shader(m)(gbuf, ctx)
        else:
            from .lighting import shade_with_effects

            results[m] = shade_with_effects(m, gbuf, ctx, effects, camera)
        # the explicit per-pixel normals (for metrics) are their own stage, not the pass's cost
        normal_s = results[m].normal_time_s
        mode_times[m] = time.perf_counter() - t0 - normal_s
        clock.times["interpolate:normal"] = clock.times.get("interpolate:normal", 0.0) + normal_s
        for k, v in results[m].diagnostics.items():
            diagnostics[f"{m}:{k}"] = v
        _require_finite(f"shade:{m}", results[m].values)
    return ShadedMesh(gbuffer=gbuf, modes=results, mode_time_s=mode_times, diagnostics=diagnostics)


def _require_finite(stage: str, values: np.ndarray) -> None:
    """Internal invariant: no stage may emit NaN or Inf. A violation is a bug, not bad input."""
    bad = ~np.isfinite(values)
    if bad.any():
        raise RuntimeError(f"stage {stage} produced {int(bad.sum())} non-finite values")


def render(request: RenderRequest) -> RenderResult:
    """Run the planned stages for ``request``.

    Returns
    -------
    RenderResult with the images, the G-buffer, the reference, the scores
    and the time each stage took.

    Raises
    ------
    ValueError for a scene that cannot be rendered as asked (e.g. geometry
    behind a perspective camera, or a broken mesh file), with a message saying
    what to change.
    """
    import trimesh  # noqa: F401  (imported before the clock: ~0.4 s cold, not a tessellation cost)

    from .kernels import normalize
    from .mesh import Mesh

    stages = plan(request)
    names = {s.name for s in stages}
    clock = _Clock()
    t_start = time.perf_counter()
    diagnostics: dict = {}
    if request.mesh is None:
        src = _procedural_source(request, clock, diagnostics)
    else:
        src = _mesh_source(request, clock, diagnostics)
    fx = request.effects
    n_ss = int(math.isqrt(fx.samples_per_pixel))
    camera = frame_camera(src.center, src.radius, request.size, request.projection, eye=request.eye,
                          target=request.target, up=request.up, height=request.height, fov_deg=request.fov_deg)
    # supersampling: the same view at n x n the resolution, box-filtered back; the
    # reference uses exactly the same sample positions
    render_camera = camera if n_ss == 1 else replace(camera, size=sample_grid(camera.size, fx.samples_per_pixel))
    shaded_mesh = Mesh(src.vertices, src.faces, normalize(src.normals)[0])
    shaded = shade_mesh(shaded_mesh, render_camera, request.light, request.modes, may_cull=src.may_cull,
                        want_normals=request.scores or request.buffers, clock=clock,
                        effects=None if fx.simple else fx)
    gbuf, results, mode_times = shaded.gbuffer, shaded.modes, shaded.mode_time_s
    diagnostics.update(shaded.diagnostics)
    if request.buffers:
        with clock("weights"):           # the G-buffer file's depth interpolates with them
            gbuf.weights
    coverage = gbuf.mask.astype(np.float64)
    if n_ss > 1:
        with clock("supersample"):
            results = {m: replace(r, image=_box(r.image, n_ss)) for m, r in results.items()}
            coverage = _box(coverage, n_ss)
    reference = scores = surface_mask = None
    if request.scores:
        from .scores import score

        with clock("reference"):
            reference = src.reference(render_camera, request.light, None if fx.simple else fx)
            _require_finite("reference", reference.image)
        with clock("scores"):
            both = gbuf.mask & reference.mask
            if n_ss > 1:
                # a pixel is on the surface when every one of its samples is covered by both
                surface_mask = _box(both.astype(np.float64), n_ss) == 1.0
                ref_small = replace(reference, image=_box(reference.image, n_ss),
                                    mask=_box(reference.mask.astype(np.float64), n_ss) > 0,
                                    normal=_box_normals(reference.normal, n_ss), depth=_box(reference.depth, n_ss))
            else:
                surface_mask, ref_small = both, reference
            scores = {}
            for m, res in results.items():
                normal_img = gbuf.scatter(res.normal) if res.normal is not None else None
                if normal_img is not None and n_ss > 1:
                    normal_img = _box_normals(normal_img, n_ss)
                scores[m] = score(res.image, ref_small.image, surface_mask, data_range=1.0,
                                  normal=normal_img, true_normal=ref_small.normal)
            reference = ref_small
    times = {k: v for k, v in clock.times.items() if k in names or k in ("tessellate", "load", "normals")}
    times["shade"] = sum(mode_times.values())
    times["total"] = time.perf_counter() - t_start
    return RenderResult(request=request, plan=stages, mesh=src.mesh, camera=camera, gbuffer=gbuf, modes=results,
                        reference=reference, scores=scores, surface_mask=surface_mask,
                        normals_error_deg=src.normals_error, time_s=times, mode_time_s=mode_times,
                        diagnostics=diagnostics, reference_info=src.reference_info, shaded_mesh=shaded_mesh,
                        coverage=coverage)


def sample_grid(size, samples_per_pixel: int) -> tuple[int, int]:
    """The pixel grid (W n, H n) rendered for an image of ``size`` (W, H) at ``samples_per_pixel``
    = n^2 samples: what supersampling renders, times, and the memory estimate counts."""
    n = int(math.isqrt(samples_per_pixel))
    return size[0] * n, size[1] * n


def _box(img: np.ndarray, n: int) -> np.ndarray:
    """Box filter of n x n blocks: (H n, W n) -> (H, W)."""
    h, w = img.shape[0] // n, img.shape[1] // n
    with np.errstate(invalid="ignore"):
        return img.reshape(h, n, w, n, *img.shape[2:]).mean(axis=(1, 3))


def _box_normals(img: np.ndarray, n: int) -> np.ndarray:
    from .kernels import normalize

    avg = _box(np.nan_to_num(img, posinf=0.0, neginf=0.0), n)
    return normalize(avg.reshape(-1, 3))[0].reshape(avg.shape)


@dataclass(frozen=True)
class _Source:
    """What the pipeline renders: geometry, normals, framing and how to make its reference."""

    mesh: object                  # trimesh.Trimesh, with metadata for the report
    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    center: np.ndarray
    radius: float
    may_cull: bool
    normals_error: dict | None
    reference: object             # callable (camera, light) -> Reference
    reference_info: dict


def _procedural_source(request, clock, diagnostics) -> _Source:
    from .budget import check_memory, mesh_size
    from .kernels import angle_between
    from .normals import estimate_vertex_normals

    surface = request.surface()
    # refuse, before allocating anything, a render that cannot fit in memory
    # (invalid facet counts get their own message from the tessellation below)
    n_v, n_f = (max(0, n) for n in mesh_size(request.shape, request.facets, request.sphere_kind,
                                             getattr(surface, "periods", 1.0)))
    kind = f"{request.sphere_kind} " if request.shape == "sphere" else ""
    check_memory(f"a {kind}{request.shape} at {request.facets} facets", n_v, n_f,
                 sample_grid(request.size, request.effects.samples_per_pixel),
                 len(request.modes), request.scores, request.max_memory)
    with clock("tessellate"):
        if request.shape == "sphere":
            mesh = surface.tessellate(request.facets, kind=request.sphere_kind)
        else:
            mesh = surface.tessellate(request.facets)
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces, dtype=np.intp)
        # the tessellation carries the analytic normals (split rims keep their own)
        analytic = np.array(mesh.vertex_normals, dtype=np.float64)
    normals_error = None
    with clock("normals"):
        if request.normals == "analytic":
            vnormals = analytic
        else:
            vnormals, n_fb = estimate_vertex_normals(vertices, faces, request.normals)
            diagnostics["normal_estimation_fallback"] = n_fb
            ang = np.degrees(angle_between(vnormals, analytic))
            normals_error = {"mean": float(ang.mean()), "max": float(ang.max())}
    center, radius = surface.bounding_sphere()

    def reference(camera, light, effects=None):
        from .reference import render_reference

        return render_reference(surface, camera, light, effects)

    return _Source(mesh, vertices, faces, vnormals, center, radius, surface.closed, normals_error, reference,
                   {"kind": "analytic"})


def _mesh_normals(loaded, kind, crease, diagnostics):
    """Vertex normals for a loaded mesh: the file's, or estimated (optionally crease-split).

    Returns (vertices, faces, normals, kind used)."""
    from .loading import crease_split
    from .normals import estimate_vertex_normals

    if kind is None:
        # a crease angle asks for estimated normals; otherwise the file's when it has them
        kind = "file" if loaded.normals is not None and crease is None else "angle"
    if kind == "file":
        if loaded.normals is None:
            raise ValueError(f"{loaded.source} has no vertex normals; use --normals uniform, area, angle or max")
        return loaded.vertices, loaded.faces, loaded.normals, kind
    if crease is not None:
        v, f, n = crease_split(loaded.vertices, loaded.faces, kind, crease)
        return v, f, n, kind
    n, n_fb = estimate_vertex_normals(loaded.vertices, loaded.faces, kind)
    diagnostics["normal_estimation_fallback"] = n_fb
    return loaded.vertices, loaded.faces, n, kind


def _mesh_source(request, clock, diagnostics) -> _Source:
    import trimesh

    from .budget import check_memory
    from .loading import from_object

    with clock("load"):
        loaded = from_object(request.mesh)
    check_memory(f"the mesh {loaded.name}", len(loaded.vertices), len(loaded.faces),
                 sample_grid(request.size, request.effects.samples_per_pixel),
                 len(request.modes), request.scores, request.max_memory)
    with clock("normals"):
        v, f, n, kind = _mesh_normals(loaded, request.normals, request.crease, diagnostics)
    diagnostics["normals_used"] = kind
    lo, hi = v.min(axis=0), v.max(axis=0)
    center = (lo + hi) / 2
    radius = float(np.max(np.linalg.norm(v - center, axis=1))) or 1.0
    mesh = trimesh.Trimesh(vertices=v, faces=f, vertex_normals=n, process=False, validate=False,
                           metadata={"shape": "mesh", "params": {"source": loaded.source, "name": loaded.name},
                                     "facets": None, "kind": "file"})
    info: dict = {}

    def reference(camera, light, effects=None):
        ref_mesh, desc = _reference_mesh(request, loaded)
        info.update(desc)
        return render_mesh_reference(ref_mesh, camera, light, effects)

    return _Source(mesh, v, f, n, center, radius, True, None, reference, info)


LOOP_ITERATIONS = 2


def _reference_mesh(request, loaded):
    """The reference geometry for a real mesh: the given finer mesh, or Loop subdivision."""
    import trimesh

    from .kernels import normalize
    from .loading import from_object
    from .mesh import Mesh
    from .normals import estimate_vertex_normals, weld, weld_representatives

    if request.reference is not None:
        ref = from_object(request.reference)
        n = ref.normals if ref.normals is not None else estimate_vertex_normals(ref.vertices, ref.faces, "angle")[0]
        return (Mesh(ref.vertices, ref.faces, normalize(n)[0]),
                {"kind": "mesh", "source": ref.source, "triangles": int(len(ref.faces)),
                 "normals": "file" if ref.normals is not None else "angle"})
    # weld by position first so split vertices (hard edges, seams) do not tear open; then keep
    # only the vertices a face uses (Loop's vertex rule divides by the valence, which is 0 for
    # a vertex no face uses)
    ids = weld(loaded.vertices)
    used, faces = np.unique(ids[loaded.faces], return_inverse=True)
    v, f = trimesh.remesh.subdivide_loop(loaded.vertices[weld_representatives(ids)[used]],
                                         faces.reshape(loaded.faces.shape), iterations=LOOP_ITERATIONS)
    n, _ = estimate_vertex_normals(v, f, "angle")
    return (Mesh(np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.intp), n),
            {"kind": "loop-subdivision", "iterations": LOOP_ITERATIONS, "triangles": int(len(f)),
             "normals": "angle"})


def render_mesh_reference(mesh, camera, light, effects=None):
    """Phong shading of a (finer) mesh's own vertex normals, with the same camera and light.

    Returns a ``Reference``: image, coverage mask, per-pixel Phong normal and depth.
    """
    from .reference import Reference

    out = shade_mesh(mesh, camera, light, ("phong",), may_cull=True, want_normals=True, effects=effects)
    g = out.gbuffer
    res = out.modes["phong"]
    return Reference(image=res.image, mask=g.mask, normal=g.scatter(res.normal), depth=g.depth.astype(np.float64))


def compare(request: RenderRequest) -> Comparison:
    """Render with scores on and return only the scores and timings."""
    if not request.scores:
        raise ValueError("compare needs scores; build the request with scores=True")
    res = render(request)
    return Comparison(plan=res.plan, scores=res.scores, time_s=res.time_s, mode_time_s=res.mode_time_s,
                      diagnostics=res.diagnostics)
