"""Shading modes: one registry of plug-ins, each a pure pass over the G-buffer.

A mode is one module and one ``register(ModeSpec(...))`` call. Its ``ModeSpec`` holds the
pass itself and declares everything the rest of the code needs to know about it: the
stages the pass consumes, whether it has a per-pixel normal (and what computing that
normal needs), how it is evaluated under a scene's effects, whether it interpolates
across a face, its theoretical convergence order, and whether it is in the default set
(``default_modes``: what renders when no modes are named; ``"all"`` renders every mode).
The pipeline plans from those declarations (``meshshade.pipeline.plan.stage_needs``), the
general lighting path follows
them (``meshshade.shading.lighting.shade_with_effects``), the CLI's choices come from the
registry, and a new mode never touches the rasterizer, the plan or the lighting model.
A capability a spec does not declare is an error, never a fallback to another mode's
behaviour.

Importing ``meshshade.shading`` (so importing this module) registers the built-in modes
(``meshshade/shading/__init__.py``); docs/modes.md shows how to write one.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import ClassVar

from ..camera import PROJECTIONS
from ..errors import InputError

__all__ = ["ModeSpec", "PixelNormals", "VertexLighting", "ShadeContext", "ModeResult", "MODES", "STAGES",
           "register", "unregister", "registered", "mode_names", "default_modes", "resolve_modes"]

#: The core stages a pass may declare it needs (``ModeSpec.needs`` and friends), as the
#: frame builds them (``meshshade.pipeline.frame.shade_mesh``):
#:
#: * ``face-normals``: the mesh's unit face normals (``Mesh.face_normals``, per mesh);
#: * ``runs``: the G-buffer's runs (``GBuffer.runs`` and its chunks);
#: * ``weights``: the per-pixel interpolation weights (``GBuffer.weights``);
#: * ``edge-angles``: the corner-normal angle tables of the faces drawn (``ShadeContext.edge_tables``);
#: * ``vertex-light`` / ``vertex-dot-light``: unclipped N . L per vertex (``ShadeContext.vertex_light``;
#:   one table, named for what reads it: vertex intensities, or the ends of slerp's edges);
#: * ``face-light``: unclipped N_f . L per face (``ShadeContext.face_light``).
STAGES = frozenset({"face-normals", "runs", "weights", "edge-angles", "vertex-light", "vertex-dot-light",
                    "face-light"})


def _stages(what: str, value) -> frozenset:
    if isinstance(value, str):
        raise ValueError(f"{what} must be a set of stage names, not the string {value!r}")
    stages = frozenset(value)
    unknown = sorted(stages - STAGES)
    if unknown:
        raise ValueError(f"{what}: unknown stage(s) {', '.join(map(repr, unknown))}; "
                         f"expected any of {', '.join(sorted(STAGES))}")
    return stages


@dataclass(frozen=True)
class PixelNormals:
    """Under effects, the mode has a per-pixel shading normal, which the illumination model
    lights at every pixel (at the interpolated position, for point lights and perspective
    view vectors).

    Attributes
    ----------
    normals : callable ``(gbuf, ctx) -> (normals, diagnostics)``
        ``gbuf`` a ``meshshade.raster.GBuffer``, ``ctx`` a ``ShadeContext``; ``normals`` is
        (n, 3) float64, unit, one per covered pixel in ``GBuffer.pixel`` order, already
        flipped toward the viewer on back faces (``GBuffer.face_sign``); ``diagnostics`` a
        dict of counts (str -> int), reported as ``"mode:key"``.
    needs : frozenset of str
        The stages (``STAGES``) that ``normals`` reads, e.g. ``{"weights"}``.
    unit : bool
        Whether ``normals`` are unit vectors. A mode that lights a vector of another length
        on purpose (``phong-unnormalized``) says False: it is lit as it is, and the normal
        reported for ``normal_error_deg`` is its direction.
    """

    normals: Callable
    needs: frozenset = frozenset()
    unit: bool = True

    def __post_init__(self):
        if not callable(self.normals):
            raise ValueError(f"PixelNormals.normals must be callable, got {type(self.normals).__name__}")
        object.__setattr__(self, "needs", _stages("PixelNormals.needs", self.needs))


@dataclass(frozen=True)
class VertexLighting:
    """Under effects, the mode lights the vertices (every light, the material, the specular
    term) and interpolates intensities across each face, as Gouraud does; a highlight
    inside a facet is then lost.

    Attributes
    ----------
    combine : callable ``(interpolate, n_lights) -> values``
        Builds the per-pixel intensities (n,) float64 from the vertex lighting.
        ``interpolate(select)`` returns (n,) float64, sum_k w_k X[corner k] per covered
        pixel, where ``X = select(parts)`` is a (V,) float64 table picked from the vertices'
        ``meshshade.shading.lighting.LightParts`` (``total``, ``diffuse_clipped``,
        ``diffuse_unclipped[j]`` for light j), lit with the normals flipped toward the
        viewer on back faces. ``n_lights`` is the number of lights. The result is the
        combine's own array, to update in place.
    needs : frozenset of str
        ``{"weights"}``: the interpolation uses the per-pixel weights (a class constant).
    """

    combine: Callable
    needs: ClassVar[frozenset] = frozenset({"weights"})

    def __post_init__(self):
        if not callable(self.combine):
            raise ValueError(f"VertexLighting.combine must be callable, got {type(self.combine).__name__}")


@dataclass(frozen=True, kw_only=True)
class ModeSpec:
    """A registered shading mode: the pass and everything the pipeline needs to know about it.

    Attributes
    ----------
    name : str
        What the user types (``--modes``, scene files, ``RenderRequest.modes``); no comma,
        not ``"all"``.
    summary : str
        One line, for listings and docs.
    shade : callable ``(gbuf, ctx) -> ModeResult``
        The pass for the article's case (one directional light, diffuse, kd = 1): reads a
        ``meshshade.raster.GBuffer`` and a ``ShadeContext``, returns a ``ModeResult``; with
        ``ctx.want_normals`` it also returns the per-pixel normal, if it has one.
    needs : frozenset of str
        The stages (``STAGES``) that ``shade`` reads.
    per_pixel_normal : bool
        Whether the mode has a per-pixel normal (Gouraud modes do not), so that
        ``normal_error_deg`` is defined and ``shade`` returns it when asked.
    normal_needs : frozenset of str
        The stages that ``shade`` reads beyond ``needs`` when ``ctx.want_normals`` is set
        (Phong's explicit normals need the weights; its intensities do not).
    effects : PixelNormals, VertexLighting or None
        How the mode is evaluated under a scene's effects (more lights, point lights,
        ambient, specular, supersampling). None: the mode cannot render such a scene, and
        asking it to raises ``InputError`` (``require_effects``).
    interpolates : bool
        Whether the mode interpolates vertex data across a face, so that a perspective
        camera needs perspective-correct weights (flat does not).
    order : float or None
        Theoretical convergence order: the image error falls like h^order with the facet
        size h (flat 1, the smooth modes 2). None when not known; sweeps store it beside
        their results.
    default : bool
        Whether the mode is in the default set, what a request or a sweep renders when it
        names no modes (``default_modes``); ``"all"`` renders every mode. The fast modes are
        default; a slow one (``spherical``) is not, so that it does not stretch every time
        axis unasked. False unless given: a mode added from outside is rendered when named,
        or with ``"all"``.
    projections : tuple of str
        The camera projections (``meshshade.camera.PROJECTIONS``) the mode is defined in; a
        request in another is refused (``require_projection``). Both unless given: a mode
        whose formula assumes what only one view gives (``fast-phong``'s Taylor expansion
        assumes a normal affine in screen coordinates, true only orthographically) lists
        the one.
    """

    name: str
    summary: str
    shade: Callable
    needs: frozenset
    per_pixel_normal: bool
    normal_needs: frozenset = frozenset()
    effects: PixelNormals | VertexLighting | None = None
    interpolates: bool = True
    order: float | None = None
    default: bool = False
    projections: tuple = ("orthographic", "perspective")

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.strip() or "," in self.name or self.name == "all" \
                or self.name != self.name.strip():
            raise ValueError(f"a mode's name must be a non-empty string without commas or surrounding spaces, "
                             f"and not 'all'; got {self.name!r}")
        if not callable(self.shade):
            raise ValueError(f"mode {self.name!r}: shade must be callable, got {type(self.shade).__name__}")
        object.__setattr__(self, "needs", _stages(f"mode {self.name!r}: needs", self.needs))
        object.__setattr__(self, "normal_needs", _stages(f"mode {self.name!r}: normal_needs", self.normal_needs))
        if not isinstance(self.per_pixel_normal, bool):
            raise ValueError(f"mode {self.name!r}: per_pixel_normal must be True or False")
        if not isinstance(self.default, bool):
            raise ValueError(f"mode {self.name!r}: default must be True or False")
        if self.effects is not None and not isinstance(self.effects, (PixelNormals, VertexLighting)):
            raise ValueError(f"mode {self.name!r}: effects must be a PixelNormals, a VertexLighting or None, "
                             f"got {type(self.effects).__name__}")
        if isinstance(self.effects, PixelNormals) and not self.per_pixel_normal:
            raise ValueError(f"mode {self.name!r}: PixelNormals under effects declares a per-pixel normal, "
                             "but per_pixel_normal is False")
        if isinstance(self.effects, VertexLighting) and self.per_pixel_normal:
            raise ValueError(f"mode {self.name!r}: VertexLighting interpolates intensities and has no "
                             "per-pixel normal, but per_pixel_normal is True")
        if isinstance(self.projections, str) or not isinstance(self.projections, (tuple, list, frozenset, set)) \
                or not self.projections or any(p not in PROJECTIONS for p in self.projections):
            raise ValueError(f"mode {self.name!r}: projections must be a non-empty tuple of "
                             f"{', '.join(map(repr, PROJECTIONS))}, got {self.projections!r}")
        object.__setattr__(self, "projections", tuple(p for p in PROJECTIONS if p in self.projections))
        if self.order is not None:
            if isinstance(self.order, bool) or not isinstance(self.order, (int, float)) \
                    or not math.isfinite(self.order) or self.order <= 0:
                raise ValueError(f"mode {self.name!r}: order must be a positive number or None, got {self.order!r}")
            object.__setattr__(self, "order", float(self.order))

    def require_effects(self, effects=None) -> PixelNormals | VertexLighting:
        """How the mode is evaluated under effects.

        Parameters
        ----------
        effects : meshshade.effects.Effects, optional
            The scene's effects, named in the message when the mode cannot render them.

        Raises
        ------
        InputError (param ``"modes"``) naming the mode and the effects, when the spec
        declares no evaluation under effects.
        """
        if self.effects is None:
            what = f" ({effects.describe()})" if effects is not None else ""
            raise InputError(f"modes: shading mode {self.name!r} declares no evaluation under effects "
                             f"(ModeSpec.effects is None), so it cannot render this scene's effects{what}, "
                             "beyond the article's single directional diffuse light; drop the mode or the effects",
                             "modes")
        return self.effects

    def require_projection(self, projection: str) -> None:
        """Check that the mode is defined in the camera ``projection`` (a str).

        Raises
        ------
        InputError (param ``"modes"``) naming the mode and the projection, when the spec's
        ``projections`` does not list it.
        """
        if projection not in self.projections:
            raise InputError(f"modes: shading mode {self.name!r} is defined only in the "
                             f"{' and '.join(self.projections)} projection{'s' if len(self.projections) > 1 else ''} "
                             f"(ModeSpec.projections), so it cannot render a {projection} view; "
                             f"drop the mode or use projection={self.projections[0]!r}", "modes")


@dataclass(frozen=True)
class ShadeContext:
    """Per-frame inputs to every shading pass.

    Attributes
    ----------
    light : (3,) float64
        Unit direction *toward* the light (L in the article).
    mesh : meshshade.geometry.mesh.Mesh
        Vertices, faces, unit vertex normals and their cached per-mesh tables
        (face normals, edge angles).
    vertex_light : (V,) float64 or None
        Unclipped N . L per vertex; present when a mode needs it.
    want_normals : bool
        Also compute per-pixel normals (for normal-error scores and the
        G-buffer file); images alone never need them.
    edge_tables : meshshade.geometry.mesh.EdgeTables or None
        The mesh's edge tables with at least the rows of the faces drawn (the pipeline's
        ``edge-angles`` stage); a pass given None uses ``mesh.edge_tables``, every row.
    face_light : (F,) float64 or None
        Unclipped N_f . L per face (the ``face-light`` stage); present when a mode needs it.
    """

    light: object
    mesh: object
    vertex_light: object = None
    want_normals: bool = False
    edge_tables: object = None
    face_light: object = None

    @property
    def vertex_normals(self):
        """(V, 3) float64 unit vertex normals of the mesh."""
        return self.mesh.vertex_normals

    @property
    def face_normals(self):
        """(F, 3) float64 unit face normals of the mesh (the per-mesh table)."""
        return self.mesh.face_normals


@dataclass(frozen=True, repr=False)
class ModeResult:
    """Output of one shading pass.

    Attributes
    ----------
    name : str
    image : (H, W) float64
        Linear intensity, 0 on background.
    values : (n,) float64
        Intensity at the covered pixels (``GBuffer.pixel`` order).
    normal : (n, 3) float64 or None
        The per-pixel shading normal, for modes that have one.
    diagnostics : dict
        Counts of fallbacks taken (e.g. ``{"antiparallel_fallback": 0}``).
    normal_time_s : float
        Seconds spent on the explicit per-pixel normals (only when asked for), so
        the pass's own time can be reported apart from them.
    """

    name: str
    image: object
    values: object
    normal: object
    diagnostics: dict = field(default_factory=dict)
    normal_time_s: float = 0.0

    def __repr__(self) -> str:
        shape = getattr(self.image, "shape", None)
        size = f"{shape[1]}x{shape[0]}" if shape is not None and len(shape) == 2 else "?"
        extra = ", normals" if self.normal is not None else ""
        fallbacks = sum(int(v) for v in self.diagnostics.values() if isinstance(v, (int, float)))
        if fallbacks:
            extra += f", {fallbacks} fallbacks"
        covered = len(self.values) if self.values is not None else 0
        return f"<ModeResult {self.name} {size}, {covered} px{extra}>"


#: name -> ModeSpec, in registration order (the order of ``"all"``).
MODES: dict[str, ModeSpec] = {}


def register(spec: ModeSpec) -> ModeSpec:
    """Add a mode to the registry; returns the spec.

    Raises
    ------
    ValueError if ``spec`` is not a ``ModeSpec`` or its name is already registered.
    """
    if not isinstance(spec, ModeSpec):
        raise ValueError(f"register takes a ModeSpec, got {type(spec).__name__}")
    if spec.name in MODES:
        raise ValueError(f"shading mode {spec.name!r} is already registered")
    MODES[spec.name] = spec
    return spec


def unregister(name: str) -> ModeSpec:
    """Remove a mode from the registry; returns its spec.

    Raises
    ------
    ValueError if no mode of that name is registered.
    """
    if name not in MODES:
        raise ValueError(f"shading mode {name!r} is not registered")
    return MODES.pop(name)


@contextmanager
def registered(spec: ModeSpec):
    """``with registered(ModeSpec(...)):`` the mode is registered inside the block only."""
    register(spec)
    try:
        yield spec
    finally:
        if MODES.get(spec.name) is spec:
            del MODES[spec.name]


def mode_names() -> list[str]:
    """Registered mode names, in registration order."""
    return list(MODES)


def default_modes() -> tuple[str, ...]:
    """The default set: the registered modes marked ``default``, in registration order.

    What a request or a sweep renders when it names no modes (``"all"`` adds the others).
    """
    return tuple(name for name, spec in MODES.items() if spec.default)


def _suggestion(name: str) -> str:
    """``" (did you mean 'phong'?)"`` for a near miss of a registered mode's name, else ``""``:
    a match ignoring case first (``Phong``), then the closest name (``gourad``)."""
    folded = [m for m in MODES if m.casefold() == name.casefold()]
    near = folded or difflib.get_close_matches(name, list(MODES), n=1, cutoff=0.6)
    return f" (did you mean {near[0]!r}?)" if near else ""


def resolve_modes(modes=None) -> tuple[str, ...]:
    """Validate a list of mode names (or ``"all"``), keeping order and dropping repeats.

    Parameters
    ----------
    modes : str, iterable of str, or None
        Mode names, a comma-separated string of them, or ``"all"`` (every registered mode,
        in registration order); None is the default set (``default_modes``).

    Raises
    ------
    InputError (a ValueError, param ``"modes"``) naming the unknown mode, the registered
    name it is closest to, and the valid ones.
    """
    if modes is None:
        modes = default_modes()
    if isinstance(modes, str):
        modes = [m.strip() for m in modes.split(",") if m.strip()]
    try:
        modes = list(modes)
    except TypeError:
        raise InputError(f"modes must be mode names (a list of strings, a comma-separated string, or 'all'), "
                         f"got {modes!r}", "modes") from None
    out: list[str] = []
    for m in modes:
        names = mode_names() if m == "all" else [m]
        for n in names:
            if not isinstance(n, str):
                raise InputError(f"modes: a mode name must be a string, got {n!r}; expected 'all' or any of "
                                 f"{', '.join(MODES)}", "modes")
            if n not in MODES:
                raise InputError(f"modes: unknown shading mode {n!r}{_suggestion(n)}; expected 'all' or any of "
                                 f"{', '.join(MODES)}", "modes")
            if n not in out:
                out.append(n)
    if not out:
        raise InputError(f"modes: no shading mode given; expected 'all' or any of {', '.join(MODES)}", "modes")
    return tuple(out)
