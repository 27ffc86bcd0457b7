"""``meshshade`` command line. It parses and validates, then calls the library.

No rendering logic lives here. Logs and progress go to stderr; with
``--json`` stdout carries nothing but the metrics document.

Exit codes: 0 success; 2 bad input (``meshshade.InputError`` or a usage error), one line
``meshshade: error: FLAG: message`` and no traceback; 1 anything else, an internal error
(please report it; ``MESHSHADE_DEBUG=1`` prints the traceback).
"""

from __future__ import annotations

import importlib
import os
import sys
import traceback

import click
from click.core import ParameterSource

from meshshade import InputError, __version__

#: library parameter -> the flag or argument of the command line that sets it. The one table
#: that names a refused value's flag (an ``InputError`` carries the library's parameter, its
#: message the library's words) and tells which request parameters the command line gave. A
#: ``(command, parameter)`` key is a command that spells a parameter its own way.
FLAGS = {
    "shape": "SHAPE|PATH", "mesh": "SHAPE|PATH", "reference": "--reference", "scene": "--scene",
    "facets": "--facets", "sphere_kind": "--ico", "modes": "--modes", "normals": "--normals",
    "crease": "--crease", "size": "--size", "light": "--light", "projection": "--camera",
    "eye": "--eye", "target": "--target", "up": "--up", "height": "--height", "fov_deg": "--fov",
    "scores": "--scores", "ppd": "--ppd", "buffers": "--buffers", "max_memory": "--max-memory", "out_dir": "--out",
    "params": "--param", "overwrite": "--overwrite", "surface": "--surface", "surface_level": "--surface-level",
    "shape_factor": "--shape-factor", "max_threads": "--threads",
    # sweep
    "decimate": "--decimate", "sizes": "--size", "lights": "--light", "n_lights": "--lights",
    "repeats": "--repeats", "jobs": "--jobs", "targets": "--targets", "surfaces": "--surface",
    ("sweep", "scores"): "--no-flip", "executor": "--scheduler", "timing_pass": "--timing-pass",
    # view
    "screenshot": "--screenshot", "show_normals": "--show-normals",
    ("report", "out_dir"): "DIR",
}
#: library parameter -> the other flags that set it beside its own (``FLAGS``): the score set is
#: given by --scores, --no-scores, --flip and --flip-hdr together
SET_ALSO_BY = {"scores": ("--no-scores", "--flip", "--flip-hdr")}
#: what a sweep scene file defines: flags that would change it are refused beside --scene
_SWEEP_SCENE_DEFINES = ("shape", "facets", "decimate", "modes", "normals", "sizes", "lights", "n_lights", "params")
#: ``click.Context.meta`` key of a command's own ``(param, command) -> where`` (a scene's key paths)
_WHERE = "meshshade.where"


def flag_for(param: str | None, command: str | None = None) -> str | None:
    """The command-line flag (or argument) of the library parameter ``param``, or None."""
    return FLAGS.get((command, param), FLAGS.get(param))


def _line(where: str | None, message: str) -> str:
    """The one error format: ``WHERE: message`` (WHERE a flag, an argument or a scene key)."""
    return f"{where}: {message}" if where else message


class _BadInput(click.UsageError):
    """An ``InputError`` as the command line reports it: its flag, then the library's message."""

    def __init__(self, exc: InputError, where: str | None):
        super().__init__(_line(where, str(exc)))


def _label(param: click.Parameter) -> str:
    """How the command line spells a click parameter: its first flag, or the argument's metavar."""
    if isinstance(param, click.Argument):
        return (param.metavar or param.name.upper()).strip("[]")
    return param.opts[0]


def _given(ctx: click.Context) -> set[str]:
    """The flags (and arguments) given on the command line, spelt as ``FLAGS`` spells them."""
    return {_label(p) for p in ctx.command.params if ctx.get_parameter_source(p.name) == ParameterSource.COMMANDLINE}


def _param_given(param: str, given: set[str], command: str | None = None) -> bool:
    """Whether the command line gave the library parameter ``param``: its flag, or one of the
    other flags that set it (``SET_ALSO_BY``)."""
    return flag_for(param, command) in given or bool(given.intersection(SET_ALSO_BY.get(param, ())))


def _click_message(exc: click.ClickException) -> str:
    """A click error in the one format: ``--flag: problem`` for a bad value."""
    if isinstance(exc, click.BadParameter) and not isinstance(exc, click.MissingParameter):
        hint = exc.param_hint if exc.param_hint is not None else (_label(exc.param) if exc.param else None)
        if isinstance(hint, (list, tuple)):
            hint = " / ".join(hint)
        return _line(hint, exc.message)
    return exc.format_message()


class _LazyChoice(click.Choice):
    """A ``click.Choice`` whose choices are a library constant, read when first needed (so that
    ``meshshade --help`` does not import numpy)."""

    def __init__(self, module: str, name: str):
        self._source = (module, name)
        self.case_sensitive = True

    @property
    def choices(self):
        module, name = self._source
        return tuple(getattr(importlib.import_module(module), name))


class _Option(click.Option):
    """A ``click.Option`` whose shown default is read from the library when its help is shown.

    ``shown`` is a callable returning the text of ``[default: ...]``: the library's own
    default (a constant or a dataclass field, read lazily so that ``meshshade --help`` imports
    no numpy), or what happens without the option when the library decides it per input.
    """

    def __init__(self, *args, shown=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.shown = shown

    def get_help_record(self, ctx):
        if self.shown is None:
            return super().get_help_record(ctx)
        saved, self.show_default = self.show_default, False
        try:
            opts, text = super().get_help_record(ctx)
        finally:
            self.show_default = saved
        return opts, f"{text}  [default: {self.shown()}]".strip()


class _ModesOption(_Option):
    """``--modes``, whose help lists the registered modes, read only when that help is shown
    (the registry imports every mode, and numpy with them; ``meshshade --help`` needs neither)."""

    def get_help_record(self, ctx):
        modes, default = _lib("meshshade.shading.registry", "MODES"), _default_modes()
        extra = [m for m in modes if m not in default]
        self.help = (f"Shading modes, comma-separated or repeated: any of {', '.join(modes)}; or 'all'"
                     + (f", which adds {', '.join(extra)} to the default set." if extra else "."))
        return super().get_help_record(ctx)


def _lib(module: str, name: str):
    """A library constant, imported when first needed."""
    return getattr(importlib.import_module(module), name)


def _default_modes() -> tuple:
    """The modes rendered when none are named: the library's one default set."""
    return tuple(_lib("meshshade.request", "DEFAULT_MODES"))


def _field_default(module: str, cls: str, name: str):
    """The default of a library dataclass's field (``Camera.height``, ``RenderRequest.projection``)."""
    from dataclasses import fields

    return next(f.default for f in fields(_lib(module, cls)) if f.name == name)


def _show_size() -> str:
    w, h = _lib("meshshade.request", "DEFAULT_SIZE")
    return f"{w}" if w == h else f"{w}x{h}"


def _show_light() -> str:
    v = _lib("meshshade.effects", "DEFAULT_LIGHT")
    m = max(abs(c) for c in v)
    return ",".join(f"{c / m:g}" for c in v) + " (normalised)"


def _show_facets(ico: bool = True) -> str:
    per_shape = ", ".join(f"{k} {v}" for k, v in _lib("meshshade.request", "DEFAULT_FACETS").items())
    return f"{per_shape}; with --ico, level {_lib('meshshade.request', 'DEFAULT_ICO_LEVEL')}" if ico else per_shape


def _show_camera(name: str, unit: str):
    return lambda: f"{getattr(importlib.import_module('meshshade.camera'), name):g} {unit}"


def _refine_default(name: str):
    return lambda: str(getattr(importlib.import_module("meshshade.geometry.refine"), name))


class _ScoresOption(_Option):
    """``--scores``, whose help lists the scores, read only when that help is shown."""

    def get_help_record(self, ctx):
        names = _lib("meshshade.request", "SCORE_NAMES")
        self.help = (f"Scores, comma-separated or repeated: psnr (always, the base: PSNR, max and normal errors), "
                     f"then any of {', '.join(n for n in names if n != 'psnr')}.")
        return super().get_help_record(ctx)


def _show_ppd() -> str:
    return f"{_lib('meshshade.request', 'DEFAULT_PPD'):.2f}, flip-evaluator's own (0.7 m from a 0.7 m wide 4K display)"


def _score_set(names, flip: bool, flip_hdr: bool, no_scores: bool):
    """The render's score set from --scores, --flip, --flip-hdr and --no-scores: None when none
    of them is given (the library's default), the names otherwise (the request checks them)."""
    if no_scores:
        if names or flip or flip_hdr:
            given = [f for f, on in (("--scores", names), ("--flip", flip), ("--flip-hdr", flip_hdr)) if on]
            raise click.BadParameter(f"turns every score off, and {', '.join(given)} asks for scores: give one or "
                                     "the other", param_hint="--no-scores")
        return False
    if not (names or flip or flip_hdr):
        return None
    base = tuple(names) if names else tuple(_lib("meshshade.request", "DEFAULT_SCORES"))
    return base + (("flip",) if flip else ()) + (("flip-hdr",) if flip_hdr else ())


def _refinement_options(command):
    """--surface-level and --shape-factor, as render and sweep both take them (the defaults
    shown are the refinement's own, read when the help is shown)."""
    command = click.option("--shape-factor", "shape_factor", type=float, default=None, metavar="F", cls=_Option,
                           shown=_refine_default("DEFAULT_SHAPE_FACTOR"),
                           help="Phong tessellation's shape factor (0: flat triangles).")(command)
    return click.option("--surface-level", "surface_level", type=int, default=None, metavar="L", cls=_Option,
                        shown=_refine_default("DEFAULT_SURFACE_LEVEL"),
                        help="A curved surface's level: each triangle edge split into 2^L segments.")(command)


def _floats(name: str, text: str, n: int) -> tuple[float, ...]:
    parts = [p for p in text.replace(" ", "").split(",")]
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        raise click.BadParameter(f"expected {n} comma-separated numbers like 1,2,3, got {text!r}",
                                 param_hint=name) from None
    if len(vals) != n:
        raise click.BadParameter(f"expected {n} comma-separated numbers, got {len(vals)} in {text!r}",
                                 param_hint=name)
    return vals


def _size(text: str, name: str = "--size") -> tuple[int, int]:
    """``W`` or ``WxH`` as (W, H); the rule (two positive integers) is the request's."""
    from meshshade.request import check_size

    parts = text.lower().strip().split("x")
    try:
        vals = [int(p) for p in parts]
    except ValueError:
        raise click.BadParameter(f"expected W or WxH in pixels (e.g. 512 or 640x480), got {text!r}",
                                 param_hint=name) from None
    return check_size(vals * 2 if len(vals) == 1 else vals)


class _Vec3(click.ParamType):
    name = "X,Y,Z"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        return _floats(_label(param) if param else "X,Y,Z", value, 3)


class _List(click.ParamType):
    """A comma-separated list; with ``multiple=True`` and ``callback=_joined`` the option may
    also be repeated (``--size 128,256`` is ``--size 128 --size 256``)."""

    def __init__(self, item, what: str, example: str, metavar: str = "LIST"):
        self.item, self.what, self.example, self.name = item, what, example, metavar

    def get_metavar(self, *args, **kwargs):
        return self.name

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        parts = [p.strip() for p in str(value).split(",") if p.strip()]
        if not parts:
            self.fail(f"expected at least one of the {self.what}, like {self.example}, got {value!r}", param, ctx)
        try:
            return tuple(self.item(p) for p in parts)
        except click.BadParameter as exc:
            self.fail(exc.message, param, ctx)
        except InputError as exc:                       # the library's rule for one item
            self.fail(str(exc), param, ctx)
        except ValueError:
            self.fail(f"expected comma-separated {self.what} like {self.example}, got {value!r}", param, ctx)


def _joined(ctx, param, value):
    """The callback of a repeatable ``_List`` option: its lists joined, or None when not given."""
    return tuple(v for group in value for v in group) or None


def _shape_param(text: str):
    """``NAME=VALUE`` as (name, float or bool); the names and the values' rules are the shape's."""
    name, sep, value = (t.strip() for t in text.partition("="))
    if not sep or not name or not value:
        raise ValueError(f"expected NAME=VALUE, e.g. radius=2, got {text!r}")
    if value.lower() in ("true", "false"):
        return name, value.lower() == "true"
    try:
        return name, float(value)
    except ValueError:
        raise ValueError(f"{name}: expected a number or true/false, got {value!r}") from None


class _Params(click.ParamType):
    """``NAME=VALUE`` items, comma-separated (the option is also repeatable)."""

    name = "NAME=VALUE"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        try:
            return tuple(_shape_param(p) for p in str(value).split(",") if p.strip()) or (_shape_param(value),)
        except ValueError as exc:
            self.fail(str(exc), param, ctx)


def _params(ctx, param, value):
    """The callback of ``--param``: ``{name: value}``, or None when not given; a name given
    twice is refused rather than one value silently winning."""
    out: dict = {}
    for name, v in (item for group in value for item in group):
        if name in out:
            raise click.BadParameter(f"{name} is given twice ({out[name]!r} and {v!r})", ctx=ctx, param=param)
        out[name] = v
    return out or None


VEC3 = _Vec3()
INTS = _List(int, "integers", "4,8,16")
FLOATS = _List(float, "numbers", "30,40,50")
SIZES = _List(_size, "image sizes W or WxH", "128,640x480", metavar="W[xH],...")
NAMES = _List(str, "names", "flat,phong")
PARAMS = _Params()
NORMAL_KINDS = _LazyChoice("meshshade.request", "NORMAL_KINDS")
SURFACES = _LazyChoice("meshshade.geometry.refine", "SURFACES")
PROJECTIONS = _LazyChoice("meshshade.request", "PROJECTIONS")

#: what --normals means when it is not given
_NORMALS_DEFAULT = "analytic for a shape; for a mesh file, file when it has normals, else angle"
#: --param's help, for render and sweep
_PARAM_HELP = ("A shape's parameter, NAME=VALUE (radius, height, capped, amplitude, wavelength, periods, width); "
               "repeat, or separate with commas. The shape's dataclass checks the names and values.")


def _log(msg: str) -> None:
    click.echo(msg, err=True)


#: click >= 8.2 raises this for a group called with no command (older ones print the help)
_NO_ARGS_IS_HELP = getattr(click.exceptions, "NoArgsIsHelpError", ())


class _OneLineErrors(click.Group):
    """A group whose errors are one line on stderr: exit 2 for bad input, 1 for internal errors."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except InputError as exc:                       # bad input: name the flag that gave it
            where = ctx.meta.get(_WHERE, flag_for)(exc.param, ctx.invoked_subcommand)
            raise _BadInput(exc, where) from exc

    def main(self, *args, **kwargs):
        kwargs["standalone_mode"] = False
        debug = os.environ.get("MESHSHADE_DEBUG", "") not in ("", "0")
        try:
            rv = super().main(*args, **kwargs)
        except _NO_ARGS_IS_HELP as exc:                 # bare ``meshshade``: the help, not an error
            click.echo(exc.format_message())
            sys.exit(0)
        except click.ClickException as exc:            # bad input (InputError, UsageError, BadParameter, ...)
            if debug:
                traceback.print_exception(exc)
            click.echo(f"meshshade: error: {_click_message(exc)}", err=True)
            sys.exit(exc.exit_code)
        except click.Abort:
            click.echo("meshshade: aborted", err=True)
            sys.exit(1)
        except Exception as exc:                      # a bug: one line, and ask for a report
            if debug:
                traceback.print_exception(exc)
            msg = " ".join(str(exc).split()).rstrip(".")
            click.echo(f"meshshade: internal error: {type(exc).__name__}: {msg}. Please report it; "
                       "MESHSHADE_DEBUG=1 shows the traceback", err=True)
            sys.exit(1)
        sys.exit(rv if isinstance(rv, int) else 0)


@click.group(cls=_OneLineErrors, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="meshshade")
def main():
    """How wrong is each smooth-shading method, and what does accuracy cost in time?

    Renders tessellated analytic shapes (or mesh files) with flat, Gouraud (vertex-clipped and
    the article's clipped-after form), Phong, slerp and spherical-average shading, and scores
    each against an exact render of the true surface (or a finer reference mesh).
    """


def _source(text: str):
    """A procedural shape name, or an existing mesh file: (shape, None) or (None, path)."""
    from pathlib import Path

    from meshshade.request import SHAPES

    if text in SHAPES:
        return text, None
    p = Path(text)
    if p.suffix or p.exists():
        if not p.exists():
            raise click.BadParameter(f"{text!r}: no such file; expected one of {', '.join(SHAPES)} or a mesh file",
                                     param_hint=FLAGS["mesh"])
        return None, str(p)
    raise click.BadParameter(f"{text!r} is not one of {', '.join(SHAPES)} nor a mesh file", param_hint=FLAGS["mesh"])


def _geometry(text: str) -> dict:
    """The request's ``shape`` or ``mesh`` from the SHAPE|PATH argument."""
    shape, mesh = _source(text)
    return {"shape": shape} if mesh is None else {"mesh": mesh}


def _valued(**kw) -> dict:
    """The keyword arguments that have a value; the others take the library's defaults."""
    return {k: v for k, v in kw.items() if v is not None}


def _out_name(geometry: dict) -> str:
    """The default output name of a shape or mesh file: the shape's name, or the file's whole
    name (``model.ply`` and ``model.stl`` must not share a directory)."""
    from pathlib import Path

    return geometry["shape"] if "shape" in geometry else Path(geometry["mesh"]).name


@main.command(short_help="Render a shape or mesh in each mode and score it.")
@click.argument("shape", metavar="[SHAPE|PATH]", required=False)
@click.option("--scene", "scene_file", type=click.Path(dir_okay=False), default=None, metavar="FILE", cls=_Option,
              shown=lambda: "none",
              help="A TOML scene (surface or mesh, camera, lights, material, render). A flag given beside it "
                   "changes exactly what it names and keeps the rest of the file.")
@click.option("--facets", type=int, default=None, metavar="N", cls=_Option, shown=_show_facets,
              help="Tessellation density (sphere: segments around; cylinder: facets around the circumference; "
                   "sine: facets per period; with --ico, the icosphere's subdivision level).")
@click.option("--ico", is_flag=True, help="Icosphere instead of UV sphere; --facets is the subdivision level.")
@click.option("--modes", cls=_ModesOption, type=NAMES, multiple=True, callback=_joined,
              default=lambda: (",".join(_default_modes()),), shown=lambda: ",".join(_default_modes()),
              help="Shading modes, comma-separated or repeated, or 'all'.")
@click.option("--normals", type=NORMAL_KINDS, default=None, cls=_Option, shown=lambda: _NORMALS_DEFAULT,
              help="Vertex normals: analytic, file (a mesh's own), or estimated with uniform, area, angle or max "
                   "weights.")
@click.option("--crease", type=float, default=None, metavar="DEG", cls=_Option, shown=lambda: "none: no split",
              help="Split vertices where faces meet at more than DEG degrees (estimated normals of a mesh file).")
@click.option("--reference", "reference", type=click.Path(dir_okay=False), default=None, metavar="FILE",
              cls=_Option, shown=lambda: "a subdivided copy of the mesh",
              help="A finer mesh of the same object, the reference for a mesh file.")
@click.option("--param", "params", type=PARAMS, multiple=True, callback=_params, cls=_Option,
              shown=lambda: "the shape's own", help=_PARAM_HELP)
@click.option("--size", default=None, metavar="W[xH]", cls=_Option, shown=_show_size,
              help="Image size in pixels: W (square) or WxH.")
@click.option("--light", type=VEC3, default=None, cls=_Option, shown=_show_light,
              help="Direction toward the light. Beside --scene: the direction of the scene's one directional light.")
@click.option("--camera", "projection", type=PROJECTIONS, default=None, cls=_Option,
              shown=lambda: _field_default("meshshade.request", "RenderRequest", "projection"), help="Projection.")
@click.option("--eye", type=VEC3, default=None, cls=_Option, shown=lambda: "on +z, framing the shape",
              help="Camera position.")
@click.option("--target", type=VEC3, default=None, cls=_Option, shown=lambda: "the shape's centre",
              help="Point looked at.")
@click.option("--up", type=VEC3, default=None, cls=_Option,
              shown=lambda: ",".join(f"{c:g}" for c in importlib.import_module("meshshade.camera").DEFAULT_UP),
              help="Up vector.")
@click.option("--height", type=float, default=None, metavar="H", cls=_Option,
              shown=_show_camera("DEFAULT_HEIGHT_RADII", "radii"),
              help="Orthographic view height, world units (the default frames the shape's bounding sphere).")
@click.option("--fov", "fov_deg", type=float, default=None, metavar="DEG", cls=_Option,
              shown=_show_camera("DEFAULT_FOV_DEG", "degrees"), help="Perspective vertical field of view.")
@click.option("--surface", type=SURFACES, default=None,
              cls=_Option, shown=lambda: _field_default("meshshade.request", "RenderRequest", "surface"),
              help="Draw the triangles as given, or each refined into a curved patch (Phong tessellation or PN "
                   "triangles) carrying the patch's normals.")
@_refinement_options
@click.option("--scores", "score_names", cls=_ScoresOption, type=NAMES, multiple=True, callback=_joined,
              shown=lambda: ",".join(_lib("meshshade.request", "DEFAULT_SCORES")),
              help="Scores, comma-separated or repeated.")
@click.option("--flip", is_flag=True, help="Add NVIDIA FLIP (LDR, on the sRGB images as written) to the scores.")
@click.option("--flip-hdr", "flip_hdr", is_flag=True,
              help="Add HDR-FLIP (on the linear images; not comparable with LDR FLIP) to the scores.")
@click.option("--ppd", type=float, default=None, metavar="PPD", cls=_Option, shown=_show_ppd,
              help="FLIP's pixels per degree of visual angle (with --flip or --flip-hdr).")
@click.option("--no-scores", is_flag=True, help="Skip the reference render and all scores.")
@click.option("--buffers", is_flag=True, help="Also write the G-buffer (gbuffer.npz).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None, metavar="DIR", cls=_Option,
              shown=lambda: "out/<shape, mesh file name or scene name>", help="Output directory.")
@click.option("--overwrite", is_flag=True,
              help="Write into --out even when its metrics.json records another source (shape and parameters, "
                   "or mesh file).")
@click.option("--json", "as_json", is_flag=True, help="Print the metrics document to stdout.")
@click.option("--max-memory", default=None, metavar="SIZE", cls=_Option, shown=lambda: "MemAvailable",
              help="Refuse renders estimated to need more than SIZE (e.g. 2G).")
@click.option("--threads", "max_threads", type=int, default=None, metavar="N", cls=_Option,
              shown=lambda: "the number of cores",
              help="Threads for the frame: rasterizing, the G-buffer, every mode's pass and the reference run "
                   "over bands of the image; --threads 1 uses one. The images are the same for any N.")
@click.option("--explain", is_flag=True, help="Print the stages that would run, and why; render nothing.")
@click.pass_context
def render(click_ctx, shape, scene_file, facets, ico, modes, normals, crease, reference, params, size, light,
           projection, eye, target, up, height, fov_deg, surface, surface_level, shape_factor, score_names, flip,
           flip_hdr, ppd, no_scores, buffers, out_dir, overwrite, as_json, max_memory, max_threads, explain):
    """Render SHAPE (sphere, cylinder, sine, sine2) or a mesh file at PATH in the chosen modes, and
    score each against the true surface (or, for a file, a finer reference)."""
    from pathlib import Path

    from meshshade.pipeline.budget import parse_bytes
    from meshshade.request import SHAPES, RenderRequest

    if shape is None and scene_file is None:
        raise click.UsageError(f"give a SHAPE ({', '.join(SHAPES)}), a mesh PATH, or --scene FILE")
    geometry = _geometry(shape) if shape is not None else {}
    # the request's parameters as the flags give them (an unset flag takes the library's default)
    kw = _valued(reference=reference, crease=crease, facets=facets, sphere_kind="ico" if ico else None,
                 modes=modes, normals=normals, params=params, size=_size(size) if size is not None else None,
                 light=light, projection=projection, eye=eye, target=target, up=up, height=height, fov_deg=fov_deg,
                 scores=_score_set(score_names, flip, flip_hdr, no_scores), ppd=ppd, buffers=buffers,
                 surface=surface, surface_level=surface_level,
                 shape_factor=shape_factor, max_memory=parse_bytes(max_memory) if max_memory is not None else None,
                 max_threads=max_threads, **geometry)
    if scene_file is None:
        return _run_render(RenderRequest(**kw), out_dir or f"out/{_out_name(geometry)}", as_json, explain, overwrite)
    from meshshade.scenes import key_path, load_scene

    given = _given(click_ctx)
    # only the flags given on the command line: each changes exactly what it names (load_scene)
    overrides = {k: v for k, v in kw.items() if _param_given(k, given, "render")}
    req = load_scene(scene_file, overrides)             # a refused override names its own parameter

    def where(param, command):
        # a value the scene file gave is named by the file and its key; a flag's by the flag
        key = None if param in overrides else key_path(param, mesh=req.mesh is not None)
        return f"{flag_for('scene')}: {scene_file}: {key}" if key else flag_for(param, command)

    click_ctx.meta[_WHERE] = where
    return _run_render(req, out_dir or f"out/{Path(scene_file).stem}", as_json, explain, overwrite)


def _run_render(req, out_dir, as_json, explain, overwrite):
    import json

    from meshshade.pipeline.plan import plan

    if explain:
        for st in plan(req):
            click.echo(f"{st.name:<22} {st.reason}")
        maps = ", FLIP maps" if req.flip_ranges else ""
        click.echo(f"{'write':<22} images, error images{maps} and metrics.json into {out_dir}")
        return
    from meshshade.pipeline.render import render as run
    from meshshade.reports.render_files import check_out_dir, write_outputs

    check_out_dir(out_dir, req, overwrite)              # fail before rendering, not after
    result = run(req)
    doc = write_outputs(result, out_dir, overwrite=overwrite)
    _log(result.summary(out_dir, doc["files"], doc["time_s"].get("write")))     # the library's table
    if as_json:
        click.echo(json.dumps(doc, indent=2, allow_nan=False))


@main.command(short_help="Sweep facets, normals, lights and sizes; store and report.")
@click.argument("shape", metavar="[SHAPE|PATH]", required=False)
@click.option("--scene", "scene_file", type=click.Path(dir_okay=False), default=None, metavar="FILE", cls=_Option,
              shown=lambda: "none",
              help="A TOML sweep scene: surface.facets, surface.normals, render.modes and a light's to_light "
                   "may be lists, and the sweep runs their product.")
@click.option("--facets", type=INTS, multiple=True, callback=_joined, default=("4,8,16,32,64,128",),
              show_default=True, help="Facet counts of a procedural shape, comma-separated or repeated.")
@click.option("--decimate", type=FLOATS, multiple=True, callback=_joined, cls=_Option,
              shown=lambda: "none; a mesh file needs it",
              help="For a mesh file: fractions of triangles kept, e.g. 0.5,0.25,0.125; each level is scored "
                   "against the full-resolution mesh.")
@click.option("--modes", cls=_ModesOption, type=NAMES, multiple=True, callback=_joined,
              default=lambda: (",".join(_default_modes()),), shown=lambda: ",".join(_default_modes()),
              help="Shading modes, comma-separated or repeated, or 'all'.")
@click.option("--normals", type=NAMES, multiple=True, callback=_joined, metavar="LIST", cls=_Option,
              shown=lambda: _NORMALS_DEFAULT,
              help="Vertex-normal kinds, as for render --normals, comma-separated or repeated.")
@click.option("--param", "params", type=PARAMS, multiple=True, callback=_params, cls=_Option,
              shown=lambda: "the shape's own", help=_PARAM_HELP)
@click.option("--size", "sizes", type=SIZES, multiple=True, callback=_joined, cls=_Option, shown=_show_size,
              help="Image sizes in pixels, W (square) or WxH, comma-separated or repeated.")
@click.option("--light", "lights", type=VEC3, multiple=True, cls=_Option, shown=_show_light,
              help="Direction toward a light; repeat for several.")
@click.option("--lights", "n_lights", type=int, default=None, metavar="K", cls=_Option, shown=lambda: "none",
              help="K light directions spread evenly over the hemisphere facing the camera.")
@click.option("--surface", "surfaces", type=NAMES, multiple=True, callback=_joined, metavar="LIST", cls=_Option,
              shown=lambda: "mesh",
              help="Surfaces drawn, as for render --surface (mesh, phong-tessellation, pn-triangles), "
                   "comma-separated or repeated.")
@_refinement_options
@click.option("--no-flip", "no_flip", is_flag=True,
              help="Leave NVIDIA FLIP out of the scores (on by default in a sweep, which exists to compare).")
@click.option("--flip-hdr", "flip_hdr", is_flag=True,
              help="Add HDR-FLIP (on the linear images; columns flip_hdr, flip_hdr_surface) to the scores.")
@click.option("--ppd", type=float, default=None, metavar="PPD", cls=_Option, shown=_show_ppd,
              help="FLIP's pixels per degree of visual angle.")
@click.option("--repeats", type=int, default=5, show_default=True, metavar="N", help="Timed frames per job (median).")
@click.option("--jobs", "n_jobs", type=int, default=None, metavar="N", cls=_Option,
              shown=lambda: "the number of cores", help="Worker processes; --jobs 1 gives timing-grade figures.")
@click.option("--scheduler", default=None, metavar="ADDRESS", cls=_Option,
              shown=lambda: "$DASK_SCHEDULER_ADDRESS, else local processes",
              help="Run the jobs on the Dask cluster of this scheduler (tcp://HOST:8786), or on a LocalCluster "
                   "of --jobs single-threaded workers with 'local-dask'. Needs pip install 'meshshade[dask]'.")
@click.option("--timing-pass", "timing_pass", is_flag=True,
              help="After the scores are in, time every job again, one at a time on one worker, and store those "
                   "times (timing 'timing-pass').")
@click.option("--targets", type=FLOATS, multiple=True, callback=_joined, default=("30,40,50",), show_default=True,
              help="Surface-PSNR targets (dB) for the report's 'cheapest way to reach' answers.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None, metavar="DIR", cls=_Option,
              shown=lambda: "out/sweep-<shape, mesh file name or scene name>", help="Output directory.")
@click.pass_context
def sweep(click_ctx, shape, scene_file, facets, decimate, modes, normals, params, sizes, lights, n_lights, surfaces,
          surface_level, shape_factor, no_flip, flip_hdr, ppd, repeats, n_jobs, scheduler, timing_pass, targets,
          out_dir):
    """Sweep SHAPE over facet counts (or a mesh file at PATH over --decimate levels), normals, lights
    and sizes; results go to OUT/results.sqlite, the report to OUT/report.html. Exit 1 when jobs
    failed (they are listed; running the command again retries only those)."""
    from dataclasses import replace
    from pathlib import Path

    from meshshade.io.files import cpu_budget, ensure_writable_dir
    from meshshade.reports.sweep_report import write_report
    from meshshade.studies.sweeps import JobsFailed, SweepSpec, hemisphere_lights
    from meshshade.studies.sweeps import sweep as run_sweep
    from meshshade.studies.sweeps.engines import SCHEDULER_ENV, open_engine, scheduler_of

    if n_jobs is not None and n_jobs < 1:
        raise click.BadParameter(f"must be at least 1, got {n_jobs}", param_hint=FLAGS["jobs"])
    if n_lights is not None and n_lights < 1:
        raise click.BadParameter(f"needs a positive count, got {n_lights}", param_hint=FLAGS["n_lights"])
    given = _given(click_ctx)
    scores = None
    if no_flip or flip_hdr:             # the sweep's default set, less or plus FLIP
        default = _field_default("meshshade.studies.sweeps", "SweepSpec", "scores")
        scores = tuple(s for s in default if not (no_flip and s == "flip")) + (("flip-hdr",) if flip_hdr else ())
    if scene_file is not None:
        # the scene file defines the sweep; a flag that would change it is refused rather
        # than silently dropped (--repeats, --surface, --surface-level, --shape-factor, the FLIP flags,
        # --jobs, --targets and --out apply on top)
        refused = list(dict.fromkeys(FLAGS[p] for p in _SWEEP_SCENE_DEFINES if FLAGS[p] in given))
        if refused:
            raise click.UsageError(f"{', '.join(refused)} cannot be combined with --scene: the sweep scene file "
                                   "defines them (edit its lists instead)")
        from meshshade.scenes import load_sweep_scene

        spec = replace(load_sweep_scene(scene_file), repeats=repeats, **_valued(
            surfaces=surfaces, surface_level=surface_level, shape_factor=shape_factor, scores=scores, ppd=ppd))
        stem = Path(scene_file).stem
    else:
        if shape is None:
            raise click.UsageError("give a SHAPE, a mesh PATH, or --scene FILE")
        geometry = _geometry(shape)
        if "mesh" in geometry and FLAGS["facets"] in given:
            raise click.BadParameter("applies to a procedural shape; a mesh file sweeps --decimate",
                                     param_hint=FLAGS["facets"])
        if "mesh" not in geometry and decimate is not None:
            raise click.BadParameter("applies to a mesh file; a procedural shape sweeps --facets",
                                     param_hint=FLAGS["decimate"])
        if normals is None and "mesh" in geometry:
            # a mesh's default is its own normals; a file without any gets angle-weighted
            # estimates, and is recorded so (not as "file")
            from meshshade.io.meshes import load_mesh

            normals = ("file",) if load_mesh(geometry["mesh"]).normals is not None else ("angle",)
        light_list = tuple(lights) + (hemisphere_lights(n_lights) if n_lights else ())
        spec = SweepSpec(shape=geometry.get("shape", "mesh"), mesh=geometry.get("mesh"), **_valued(
            facets=facets, modes=modes, decimate=decimate, normals=normals, params=params,
            lights=light_list or None, sizes=sizes, repeats=repeats, surfaces=surfaces, surface_level=surface_level,
            shape_factor=shape_factor, scores=scores, ppd=ppd))
        stem = _out_name(geometry)
    out_dir = out_dir or f"out/sweep-{stem}"
    ensure_writable_dir(out_dir)
    # the engine: --scheduler, else $DASK_SCHEDULER_ADDRESS, else local processes (no Dask import)
    address = scheduler_of(scheduler)
    engine = None
    if address is not None:
        if scheduler is None:                           # refusals name where the address came from
            click_ctx.meta[_WHERE] = lambda p, c: SCHEDULER_ENV if p == "executor" else flag_for(p, c)
        engine = open_engine(address, n_jobs)           # before any job runs: Dask installed, scheduler reachable
    failures = ()
    try:
        rows = run_sweep(spec, out_dir, jobs=n_jobs, **_valued(executor=engine, timing_pass=timing_pass or None))
    except JobsFailed as exc:
        rows, failures = exc.rows, exc.failures
    finally:
        if engine is not None:
            engine.close()
    if rows or not failures:                            # a sweep whose every job failed has nothing to report
        _log(f"report: {write_report(out_dir, targets=targets, workers=cpu_budget())}")
    workers = max((r.workers for r in rows), default=1)
    _log(f"{len(rows)} result rows in {out_dir}/results.sqlite and results.csv; jobs run on "
         f"{engine.name if engine is not None else 'local processes'}"
         + ("" if workers == 1 else f"; timings taken with up to {workers} jobs at once on a host (--timing-pass "
                                    "re-times them one at a time, as --jobs 1 times them locally)"))
    if failures:
        _log(f"meshshade: {len(failures)} failed task(s); running the same command again retries only these:")
        for f in failures:
            _log(f"  {f.task} {f.key} ({f.job}){f' on {f.worker}' if f.worker else ''}: {f.message}")
        click_ctx.exit(1)


@main.command(short_help="Compare flat and Phong with VTK's render: a verdict.")
@click.argument("shape", metavar="SHAPE|PATH")
@click.option("--facets", type=int, default=None, metavar="N", cls=_Option, shown=lambda: _show_facets(ico=False),
              help="Tessellation density for a procedural shape.")
@click.option("--normals", type=NORMAL_KINDS, default=None, cls=_Option, shown=lambda: _NORMALS_DEFAULT,
              help="Vertex normals (as for render).")
@click.option("--size", default=None, metavar="W[xH]", cls=_Option, shown=_show_size,
              help="Image size in pixels: W (square) or WxH.")
@click.option("--light", type=VEC3, default=None, cls=_Option, shown=_show_light, help="Direction toward the light.")
@click.option("--camera", "projection", type=PROJECTIONS, default=None, cls=_Option,
              shown=lambda: _field_default("meshshade.request", "RenderRequest", "projection"), help="Projection.")
@click.option("--json", "as_json", is_flag=True, help="Print the comparison as JSON to stdout.")
def crosscheck(shape, facets, normals, size, light, projection, as_json):
    """Render SHAPE|PATH with VTK (pyvista off-screen) and with meshshade, flat and Phong, and
    report how far apart they are over the pixels we cover, in 1/255 units: a PASS or FAIL
    against the tolerance, and how the differences split between the silhouette band and
    the interior."""
    import json

    from meshshade.request import RenderRequest
    from meshshade.studies.crosscheck import crosscheck as run_crosscheck

    req = RenderRequest(**_geometry(shape), **_valued(facets=facets, normals=normals, light=light,
                                                      size=_size(size) if size is not None else None,
                                                      projection=projection))
    out = run_crosscheck(req)
    for mode, r in out.items():
        _log(_crosscheck_lines(mode, r))
    if as_json:
        click.echo(json.dumps(out, indent=2))


def _crosscheck_lines(mode: str, r: dict) -> str:
    """A mode's verdict, its figures, and where its differences are."""
    def region(name, st):
        if not st["pixels"]:
            return f"{name}: no pixels"
        return (f"{name} {st['pixels']} px, mean {st['mean_abs_255']:.3f}, max {st['max_abs_255']:.1f}, "
                f"{st['over_tolerance']} px at >= {r['tolerance_255']:g}/255")

    note = "  (VTK's 'Gouraud' is Phong, so it is not compared)" if mode == "phong" else ""
    regions = r["regions"]
    return (f"{mode:<6} {r['verdict']}: mean |ours - VTK| {r['mean_abs_255']:.3f}/255 against a tolerance of "
            f"{r['tolerance_255']:g}/255; 99th percentile {r['p99_abs_255']:.3f}/255, max {r['max_abs_255']:.1f}/255 "
            f"over {r['pixels']} covered pixels{note}\n"
            f"       where: {region('silhouette', regions['silhouette'])} (within {r['silhouette_px']} px of either "
            f"renderer's edge); {region('interior', regions['interior'])}; "
            f"{r['coverage_mismatch']} px covered by one renderer only")


@main.command(short_help="Show a mesh, its edges and normals with pyvista.")
@click.argument("shape", metavar="SHAPE|PATH")
@click.option("--facets", type=int, default=None, metavar="N", cls=_Option, shown=lambda: _show_facets(ico=False),
              help="Tessellation density for a procedural shape.")
@click.option("--show-normals", "show_normals", is_flag=True, help="Draw the vertex normals as glyphs.")
@click.option("--screenshot", type=click.Path(dir_okay=False), default=None, metavar="FILE", cls=_Option,
              shown=lambda: "none: open a window", help="Render off-screen into this PNG instead of opening a window.")
def view(shape, facets, show_normals, screenshot):
    """Open a pyvista window with the mesh, its edges and (with --show-normals) its normals."""
    from pathlib import Path

    from meshshade.io.files import ensure_writable_dir
    from meshshade.studies.viewer import view as run_view

    geometry = _geometry(shape)
    if screenshot is None and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise click.UsageError("no display to open a window on (DISPLAY and WAYLAND_DISPLAY are unset); "
                               "use --screenshot FILE.png to render off-screen")
    if screenshot is not None:
        ensure_writable_dir(Path(screenshot).parent, param="screenshot")
    run_view(geometry.get("mesh") or geometry["shape"], facets=facets, show_normals=show_normals,
             screenshot=screenshot)
    if screenshot:
        _log(f"wrote {screenshot}")


def _show_profile_facets() -> str:
    table = _lib("meshshade.studies.profile.analysis", "DEFAULT_FACETS")
    return "the article's: " + "; ".join(f"{k} {','.join(map(str, v))}" for k, v in table.items())


@main.command(short_help="Reproduce the article's 2D analysis (Figures 1-10).")
@click.argument("shape", required=False, type=_LazyChoice("meshshade.studies.profile.analysis", "DEFAULT_FACETS"))
@click.option("--facets", type=INTS, multiple=True, callback=_joined, cls=_Option, shown=_show_profile_facets,
              help="Facet counts, comma-separated or repeated; the cylinder's are counted around the full "
                   "circumference, so 8,16,100 is 4, 8 and 50 on the visible half.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="out/profile", show_default=True,
              metavar="DIR", help="Output directory.")
def profile(shape, facets, out_dir):
    """Reproduce the article's 2D analysis (Figures 1-10) from real renders: profiles, implied
    surfaces (two shape-from-shading marches), the normal's length and equal-angle interpolation."""
    from meshshade.io.files import ensure_writable_dir
    from meshshade.studies.profile.figures import write_profiles

    ensure_writable_dir(out_dir)                        # fail before rendering, not after
    out = write_profiles(out_dir, **_valued(facets=facets, shapes=(shape,) if shape else None))
    _log(f"wrote {len(out['files'])} files to {out_dir}/ (open profile.html)")


@main.command(short_help="Rewrite a sweep's HTML report from its store.")
@click.argument("out_dir", metavar="DIR", type=click.Path(file_okay=False))
@click.option("--targets", type=FLOATS, multiple=True, callback=_joined, default=("30,40,50",), show_default=True,
              help="Surface-PSNR targets (dB), comma-separated or repeated.")
def report(out_dir, targets):
    """Write DIR/report.html (self-contained) and DIR/figures/ from DIR/results.sqlite."""
    from meshshade.io.files import cpu_budget
    from meshshade.reports.sweep_report import write_report

    page = write_report(out_dir, targets=targets, workers=cpu_budget())
    _log(f"report: {page}")


def entry() -> None:
    """Console-script entry point: exit 0 on success, 2 on bad input, 1 on internal errors."""
    main(prog_name="meshshade")
