"""Flags mean what they say (issue 18, parts 2 and 3), each checked through the command line.

* every flag that can sit beside ``--scene`` changes exactly what it names: the scene recorded
  in metrics.json equals the file's except there (``--light`` keeps the scene's intensity,
  material, ambient, specular and samples), and ``--light`` beside point lights or several
  lights is refused;
* metrics.json records the render's source, a directory holding another source's results is
  refused unless ``--overwrite``, and mesh files that share a stem get their own default
  directories;
* the default modes are the library's default set (no ``spherical``), ``all`` adds it;
* every option shows its default in ``--help`` (the library's own values), metavars say the
  format, and the top-level command list is not cut off;
* every list option of ``sweep`` takes commas and repetition alike; ``--param NAME=VALUE``
  sets a shape's parameters; ``view --show-normals``; ``crosscheck`` gives a verdict and says
  where its differences are.
"""

import json
import re
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from meshshade_cli.main import main

ROOT = Path(__file__).resolve().parent.parent


def _run(*args, **kw):
    return CliRunner().invoke(main, [str(a) for a in args], **kw)


def _metrics(out_dir):
    return json.loads((Path(out_dir) / "metrics.json").read_text())


def _one_error_line(r, flag):
    """Exit 2 with one line ``meshshade: error: FLAG: ...``; returns the line."""
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith(f"meshshade: error: {flag}: "), lines[0]
    return lines[0]


# ---------------------------------------------------------------- flags beside --scene
SURFACE = """
[surface]
shape = "sphere"
radius = 1.5
{facets}
[camera]
{camera}
[[light]]
type = "directional"
to_light = [0, 1, 1]
intensity = 0.8

[material]
kd = 0.7
ambient = 0.1
specular = {{ model = "blinn", ks = 0.3, exponent = 20 }}

[render]
size = [24, 20]
modes = ["flat", "phong"]
samples_per_pixel = 4
"""
PERSPECTIVE = 'projection = "perspective"\neye = [0.5, 1.0, 7.0]\nfov_deg = 35'
SCENES = {
    "surface": SURFACE.format(facets="facets = 8", camera=PERSPECTIVE),
    "no-facets": SURFACE.format(facets="", camera=PERSPECTIVE),
    "orthographic": SURFACE.format(facets="facets = 8", camera='projection = "orthographic"\nheight = 4'),
    "perspective": SURFACE.format(facets="facets = 8", camera='projection = "perspective"\neye = [0.5, 1.0, 7.0]'),
    "mesh": SURFACE.replace('[surface]\nshape = "sphere"\nradius = 1.5\n{facets}',
                            '[mesh]\npath = "ball.ply"\nnormals = "angle"').format(camera=PERSPECTIVE),
}
CAMERA_VIEW = {"camera.near", "camera.far", "camera.projection_matrix"}

#: (id, the render parameter it tests, scene, arguments, the recorded scene keys it may change)
BESIDE_SCENE = [
    ("SHAPE", "shape", "surface", ["cylinder"],
     {"shape", "params", "tessellation", "triangles", "drawn_triangles", "vertices"} | CAMERA_VIEW),
    ("PATH", "shape", "mesh", ["{tmp}/other.ply"],
     {"params", "triangles", "drawn_triangles", "vertices"} | CAMERA_VIEW),
    ("--facets", "facets", "surface", ["--facets", "12"], {"facets", "triangles", "drawn_triangles", "vertices"}),
    ("--ico", "ico", "no-facets", ["--ico"], {"tessellation", "facets", "triangles", "drawn_triangles", "vertices"}),
    ("--modes", "modes", "surface", ["--modes", "phong"], set()),
    ("--normals", "normals", "surface", ["--normals", "area"], {"normals"}),
    ("--normals-mesh", "normals", "mesh", ["--normals", "area"], {"normals"}),
    ("--crease", "crease", "mesh", ["--crease", "30"], {"crease_deg", "vertices"}),
    ("--reference", "reference", "mesh", ["--reference", "{tmp}/fine.ply"], set()),
    ("--param", "params", "surface", ["--param", "radius=2"], {"params"} | CAMERA_VIEW),
    ("--size", "size", "surface", ["--size", "32x16"], {"size", "camera.size", "camera.projection_matrix"}),
    ("--light", "light", "surface", ["--light", "1,0,0"], {"light", "effects.lights.0.to_light"}),
    ("--camera", "projection", "perspective", ["--camera", "orthographic"],
     {"camera.projection", "camera.height", "camera.fov_deg"} | CAMERA_VIEW),
    ("--eye", "eye", "surface", ["--eye", "0,2,7"], {"camera.eye", "camera.view_matrix"} | CAMERA_VIEW),
    ("--target", "target", "surface", ["--target", "0,0.2,0"], {"camera.target", "camera.view_matrix"} | CAMERA_VIEW),
    ("--up", "up", "surface", ["--up", "1,1,0"], {"camera.up", "camera.view_matrix"}),
    ("--height", "height", "orthographic", ["--height", "5"], {"camera.height", "camera.projection_matrix"}),
    ("--fov", "fov_deg", "surface", ["--fov", "50"], {"camera.fov_deg", "camera.projection_matrix"}),
    ("--surface", "surface", "surface", ["--surface", "pn-triangles"],
     {"surface", "surface_level", "drawn_triangles"}),
    ("--surface-level", "surface_level", "surface", ["--surface", "pn-triangles", "--surface-level", "1"],
     {"surface", "surface_level", "drawn_triangles"}),
    ("--shape-factor", "shape_factor", "surface", ["--surface", "phong-tessellation", "--shape-factor", "0.5"],
     {"surface", "surface_level", "shape_factor", "drawn_triangles"}),
    ("--no-scores", "no_scores", "surface", ["--no-scores"], set()),
    ("--scores", "score_names", "surface", ["--scores", "psnr"], set()),
    ("--flip", "flip", "surface", ["--flip"], set()),
    ("--flip-hdr", "flip_hdr", "surface", ["--flip-hdr"], set()),
    ("--ppd", "ppd", "surface", ["--flip", "--ppd", "30"], set()),
    ("--buffers", "buffers", "surface", ["--buffers"], set()),
    ("--json", "as_json", "surface", ["--json"], set()),
    ("--max-memory", "max_memory", "surface", ["--max-memory", "4G"], set()),
    ("--threads", "max_threads", "surface", ["--threads", "1"], set()),
    ("--overwrite", "overwrite", "surface", ["--overwrite"], set()),
]


def _leaves(obj, prefix=""):
    """A metrics document's values by dotted key path (lists of numbers are one value)."""
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            out.update(_leaves(v, f"{prefix}{k}."))
        return out
    if isinstance(obj, list) and any(isinstance(v, dict) for v in obj):
        out = {}
        for i, v in enumerate(obj):
            out.update(_leaves(v, f"{prefix}{i}."))
        return out
    return {prefix[:-1]: obj}


def _changed(a: dict, b: dict) -> set:
    la, lb = _leaves(a), _leaves(b)
    return {k for k in la.keys() | lb.keys() if la.get(k, "absent") != lb.get(k, "absent")}


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    import trimesh

    d = tmp_path_factory.mktemp("scenes")
    for name, mesh in (("ball", trimesh.creation.icosphere(1)), ("other", trimesh.creation.icosphere(2)),
                       ("fine", trimesh.creation.icosphere(3))):
        (d / f"{name}.ply").write_bytes(trimesh.exchange.ply.export_ply(mesh, vertex_normal=False))
    for name, text in SCENES.items():
        (d / f"{name}.toml").write_text(text)
    return d


@pytest.fixture(scope="module")
def file_renders(scene_dir):
    """Each scene rendered as its file says, with no flag but --out."""
    docs = {}
    for name in SCENES:
        out = scene_dir / f"base-{name}"
        r = _run("render", "--scene", scene_dir / f"{name}.toml", "--out", out)
        assert r.exit_code == 0, r.output
        docs[name] = _metrics(out)
    return docs


@pytest.mark.parametrize("case", BESIDE_SCENE, ids=[c[0] for c in BESIDE_SCENE])
def test_a_flag_beside_a_scene_changes_exactly_what_it_names(case, scene_dir, file_renders, tmp_path):
    name, _, scene, args, may_change = case
    args = [a.replace("{tmp}", str(scene_dir)) for a in args]
    out = tmp_path / "o"
    r = _run("render", "--scene", scene_dir / f"{scene}.toml", *args, "--out", out)
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout) if name == "--json" else _metrics(out)
    base = file_renders[scene]
    changed = _changed(base["scene"], doc["scene"])
    beyond = {k for k in changed if not any(k == a or k.startswith(f"{a}.") for a in may_change)}
    assert not beyond, f"{name} also changed {sorted(beyond)}"
    sc, fx = doc["scene"], doc["scene"]["effects"]
    # ... and it did change what it names
    checks = {
        "SHAPE": lambda: sc["shape"] == "cylinder" and sc["params"]["radius"] == 1.5,
        "PATH": lambda: sc["params"]["source"].endswith("other.ply"),
        "--facets": lambda: sc["facets"] == 12,
        "--ico": lambda: sc["tessellation"] == "ico",
        "--modes": lambda: list(doc["modes"]) == ["phong"],
        "--normals": lambda: sc["normals"] == "area",
        "--normals-mesh": lambda: sc["normals"] == "area",
        "--crease": lambda: sc["crease_deg"] == 30,
        "--reference": lambda: doc["reference"] != base["reference"],
        "--param": lambda: sc["params"]["radius"] == 2.0,
        "--size": lambda: sc["size"] == [32, 16],
        "--light": lambda: fx["lights"][0]["to_light"] == [1.0, 0.0, 0.0] and fx["lights"][0]["intensity"] == 0.8
                           and fx["material"]["specular"]["model"] == "blinn" and fx["samples_per_pixel"] == 4,
        "--camera": lambda: sc["camera"]["projection"] == "orthographic",
        "--eye": lambda: sc["camera"]["eye"] == [0.0, 2.0, 7.0],
        "--target": lambda: sc["camera"]["target"] == [0.0, 0.2, 0.0],
        "--up": lambda: "camera.view_matrix" in changed,
        "--height": lambda: sc["camera"]["height"] == 5.0,
        "--fov": lambda: sc["camera"]["fov_deg"] == 50.0,
        "--surface": lambda: sc["surface"] == "pn-triangles" and sc["drawn_triangles"] == 64 * sc["triangles"],
        "--surface-level": lambda: sc["surface_level"] == 1 and sc["drawn_triangles"] == 4 * sc["triangles"],
        "--shape-factor": lambda: sc["shape_factor"] == 0.5 and sc["drawn_triangles"] == 64 * sc["triangles"],
        "--no-scores": lambda: doc["reference"] is None and base["reference"] is not None,
        "--scores": lambda: doc["scores"] == ["psnr"] and doc["modes"]["flat"]["ssim"] is None
                            and base["modes"]["flat"]["ssim"] is not None,
        "--flip": lambda: doc["scores"] == ["psnr", "ssim", "flip"] and "flip" in doc["modes"]["flat"]
                          and "flip_flat.png" in doc["files"] and "flip" not in base["modes"]["flat"],
        "--flip-hdr": lambda: doc["flip"]["dynamic_range"] == {"flip_hdr": "HDR"}
                              and "flip_hdr" in doc["modes"]["phong"],
        "--ppd": lambda: doc["flip"]["ppd"] == 30.0 and doc["flip"]["surface_erosion_px"] == 5,
        "--buffers": lambda: "gbuffer.npz" in doc["files"],
        "--json": lambda: doc == _metrics(out),
        "--max-memory": lambda: True,
        "--threads": lambda: True,          # images are identical for any thread count (test_threads.py)
        "--overwrite": lambda: True,
    }
    assert checks[name](), (name, sc)


def test_a_projection_flag_that_would_orphan_a_scene_setting_is_refused(scene_dir, tmp_path):
    """--camera orthographic beside a scene that sets fov_deg would ignore the file's fov: refused,
    naming the file's key (a flag overrides what it names, and nothing is dropped unsaid)."""
    r = _run("render", "--scene", scene_dir / "surface.toml", "--camera", "orthographic", "--out", tmp_path / "o")
    assert r.exit_code == 2
    assert "camera.fov_deg" in r.stderr and "orthographic" in r.stderr


def test_every_render_flag_is_tested_beside_a_scene():
    from meshshade_cli.main import render

    tested = {c[1] for c in BESIDE_SCENE}
    every = {p.name for p in render.params} - {"scene_file", "out_dir", "explain"}   # --out: every case
    assert every == tested, sorted(every ^ tested)


def test_light_beside_a_scene_keeps_its_specular_stage():
    # the example's plan has a specular stage; --light changes the direction, not the material
    scene = ROOT / "examples" / "gouraud_misses_highlight.toml"
    r = _run("render", "--scene", scene, "--light", "1,0,1", "--explain")
    assert r.exit_code == 0, r.output
    assert re.search(r"^specular\b", r.stdout, re.M), r.stdout


@pytest.mark.parametrize("lights", [
    "[[light]]\ntype = 'point'\nposition = [0, 0, 4]\n",
    "[[light]]\nto_light = [0, 0, 1]\n[[light]]\nto_light = [1, 0, 1]\n",
], ids=["point", "two-directional"])
def test_light_beside_point_or_several_lights_is_refused(lights, tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text("[surface]\nshape = 'sphere'\nfacets = 8\n[render]\nsize = [16, 16]\n" + lights)
    r = _run("render", "--scene", scene, "--light", "1,0,0", "--out", tmp_path / "o")
    line = _one_error_line(r, "--light")
    assert "edit its [[light]] tables" in line and str(scene) in line
    assert not (tmp_path / "o" / "metrics.json").exists()


def test_the_example_with_two_point_lights_refuses_light():
    r = _run("render", "--scene", ROOT / "examples" / "two_point_lights.toml", "--light", "1,0,0", "--explain")
    assert "2 point lights" in _one_error_line(r, "--light")


def test_a_shape_beside_a_mesh_scene_is_refused(scene_dir, tmp_path):
    # the request would take the scene's mesh and drop the shape without a word
    r = _run("render", "--scene", scene_dir / "mesh.toml", "sphere", "--out", tmp_path / "o")
    assert "[mesh] table" in _one_error_line(r, "SHAPE|PATH")


def test_a_mesh_beside_a_scene_with_a_reference_needs_its_own_reference(scene_dir, tmp_path):
    scene = scene_dir / "with-ref.toml"
    scene.write_text(SCENES["mesh"].replace('normals = "angle"', 'normals = "angle"\nreference = "fine.ply"'))
    r = _run("render", "--scene", scene, scene_dir / "other.ply", "--out", tmp_path / "o")
    assert "mesh.reference" in _one_error_line(r, "SHAPE|PATH")
    r = _run("render", "--scene", scene, scene_dir / "other.ply", "--reference", scene_dir / "fine.ply",
             "--no-scores", "--out", tmp_path / "o")
    assert r.exit_code == 0, r.output


# ---------------------------------------------------------------- output directories and sources
@pytest.fixture()
def two_meshes(tmp_path):
    import trimesh

    (tmp_path / "model.ply").write_bytes(trimesh.exchange.ply.export_ply(trimesh.creation.icosphere(1)))
    (tmp_path / "model.stl").write_bytes(trimesh.exchange.stl.export_stl(trimesh.creation.box()))
    return tmp_path


def test_mesh_files_with_one_stem_get_their_own_default_directories(two_meshes, monkeypatch):
    monkeypatch.chdir(two_meshes)
    for name in ("model.ply", "model.stl"):
        r = _run("render", name, "--size", "16", "--modes", "flat", "--no-scores")
        assert r.exit_code == 0, r.output
        assert _metrics(two_meshes / "out" / name)["source"] == {"mesh": str(two_meshes / name)}


def test_a_directory_of_another_source_is_refused_unless_overwrite(two_meshes):
    out = two_meshes / "o"
    common = ["--size", "16", "--modes", "flat", "--no-scores", "--out", out]
    assert _run("render", two_meshes / "model.ply", *common).exit_code == 0
    before = (out / "metrics.json").read_text()
    r = _run("render", two_meshes / "model.stl", *common)
    line = _one_error_line(r, "--out")
    assert "model.ply" in line and "model.stl" in line and "--overwrite" in line
    assert (out / "metrics.json").read_text() == before                  # nothing written
    r = _run("render", two_meshes / "model.stl", *common, "--overwrite")
    assert r.exit_code == 0, r.output
    assert _metrics(out)["source"] == {"mesh": str(two_meshes / "model.stl")}


def test_shape_parameters_are_part_of_the_source(tmp_path):
    common = ["--size", "16", "--modes", "flat", "--no-scores", "--out", tmp_path]
    assert _run("render", "sphere", "--facets", "8", *common).exit_code == 0
    assert _metrics(tmp_path)["source"] == {"shape": "sphere", "params": {"radius": 1.0}}
    # the same source at another facet count writes over it; another radius is another source
    assert _run("render", "sphere", "--facets", "16", *common).exit_code == 0
    _one_error_line(_run("render", "sphere", "--param", "radius=2", *common), "--out")
    _one_error_line(_run("render", "cylinder", *common), "--out")


def test_write_outputs_refuses_another_source_unless_overwrite(tmp_path):
    import trimesh

    from meshshade.errors import InputError
    from meshshade.pipeline.render import render
    from meshshade.reports.render_files import render_source, write_outputs
    from meshshade.request import RenderRequest

    a = render(RenderRequest(shape="sine", facets=4, size=(16, 16), modes=("flat",), scores=False))
    blob = trimesh.creation.icosphere(1)
    b = render(RenderRequest(mesh=blob, size=(16, 16), modes=("flat",), scores=False))
    assert render_source(b.request) == {"mesh": "trimesh.Trimesh", "sha256": render_source(b.request)["sha256"]}
    write_outputs(a, tmp_path)
    with pytest.raises(InputError) as err:
        write_outputs(b, tmp_path)
    assert err.value.param == "out_dir"
    assert write_outputs(b, tmp_path, overwrite=True)["source"] == render_source(b.request)
    # a metrics.json that records no source is another source too
    doc = _metrics(tmp_path)
    del doc["source"]
    (tmp_path / "metrics.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="an unrecorded source"):
        write_outputs(b, tmp_path)


# ---------------------------------------------------------------- default modes
def test_default_modes_are_the_librarys_default_set(tmp_path):
    from meshshade.request import DEFAULT_MODES

    assert "spherical" not in DEFAULT_MODES
    r = _run("render", "sphere", "--facets", "8", "--size", "16", "--no-scores", "--out", tmp_path / "a")
    assert r.exit_code == 0, r.output
    assert tuple(_metrics(tmp_path / "a")["modes"]) == tuple(DEFAULT_MODES)
    r = _run("render", "sphere", "--facets", "8", "--size", "16", "--no-scores", "--modes", "all",
             "--out", tmp_path / "b")
    assert "spherical" in _metrics(tmp_path / "b")["modes"]


def _sweep_spec(monkeypatch, *args):
    """The SweepSpec the command line builds for ``args`` (nothing runs)."""
    import meshshade.reports.sweep_report
    import meshshade.studies.sweeps

    seen = []
    monkeypatch.setattr(meshshade.studies.sweeps, "sweep", lambda spec, out, jobs=None: seen.append(spec) or [])
    monkeypatch.setattr(meshshade.reports.sweep_report, "write_report", lambda out, targets, workers: seen.append(targets))
    r = _run("sweep", *args)
    assert r.exit_code == 0, r.output
    return seen


def test_score_flags_combine_and_no_scores_refuses_them(tmp_path):
    from meshshade.request import DEFAULT_PPD

    common = ["sphere", "--size", "32", "--modes", "flat", "--out", tmp_path]
    r = _run("render", *common, "--scores", "psnr", "--scores", "ssim", "--flip-hdr")
    assert r.exit_code == 0, r.output
    doc = _metrics(tmp_path)
    assert doc["scores"] == ["psnr", "ssim", "flip-hdr"] and doc["flip"]["ppd"] == DEFAULT_PPD
    assert "FLIP HDR" in r.stderr and "FLIP surf " not in r.stderr
    for extra in (["--flip"], ["--scores", "psnr,flip"], ["--flip-hdr"]):
        line = _one_error_line(_run("render", *common, "--no-scores", *extra), "--no-scores")
        assert extra[0] in line
    assert "did you mean 'ssim'" in _one_error_line(_run("render", *common, "--scores", "psnr,sim"), "--scores")
    assert "have no FLIP" in _one_error_line(_run("render", *common, "--ppd", "40"), "--ppd")


def test_sweep_flip_flags_reach_the_spec(monkeypatch, tmp_path):
    from meshshade.request import DEFAULT_PPD

    spec, _ = _sweep_spec(monkeypatch, "sphere", "--out", tmp_path)
    assert spec.scores == ("psnr", "ssim", "flip") and spec.ppd == DEFAULT_PPD        # on by default
    spec, _ = _sweep_spec(monkeypatch, "sphere", "--no-flip", "--out", tmp_path)
    assert spec.scores == ("psnr", "ssim") and spec.ppd is None
    spec, _ = _sweep_spec(monkeypatch, "sphere", "--flip-hdr", "--ppd", "40", "--out", tmp_path)
    assert spec.scores == ("psnr", "ssim", "flip", "flip-hdr") and spec.ppd == 40.0
    scene = tmp_path / "s.toml"
    scene.write_text("[surface]\nshape = 'sphere'\nfacets = [4, 8]\n[render]\nsize = [16, 16]\n")
    spec, _ = _sweep_spec(monkeypatch, "--scene", scene, "--no-flip", "--flip-hdr", "--out", tmp_path)
    assert spec.scores == ("psnr", "ssim", "flip-hdr")
    assert "have no FLIP" in _one_error_line(_run("sweep", "sphere", "--no-flip", "--ppd", "40", "--out", tmp_path),
                                             "--ppd")


def test_sweep_default_modes_are_the_librarys_default_set(monkeypatch, tmp_path):
    from meshshade.request import DEFAULT_MODES

    spec, _ = _sweep_spec(monkeypatch, "sphere", "--out", tmp_path)
    assert spec.modes == tuple(DEFAULT_MODES)


# ---------------------------------------------------------------- help, metavars, the command list
def _help(*cmd):
    r = _run(*cmd, "--help", terminal_width=1000, max_content_width=1000)
    assert r.exit_code == 0, r.output
    return " ".join(r.stdout.split())


@pytest.mark.parametrize("command", ["render", "sweep", "crosscheck", "view", "profile", "report"])
def test_every_option_that_takes_a_value_shows_its_default(command):
    import click

    cmd = main.commands[command]
    text = _help(command)
    ctx = click.Context(cmd, info_name=command)
    for p in cmd.params:
        if isinstance(p, click.Option) and not p.is_flag and not p.hidden:
            opts, help_text = p.get_help_record(ctx)
            assert "[default: " in help_text, (command, opts, help_text)
            assert "".join(help_text.split()) in "".join(text.split())    # as --help prints it


def test_help_shows_the_librarys_defaults():
    from meshshade.camera import Camera
    from meshshade.request import DEFAULT_FACETS, DEFAULT_MODES

    text = _help("render")
    for shape, n in DEFAULT_FACETS.items():
        assert f"{shape} {n}" in text
    camera = {f.name: f.default for f in fields(Camera)}
    assert f"[default: {camera['height']:g} radii]" in text and f"[default: {camera['fov_deg']:g} degrees]" in text
    assert f"[default: {','.join(DEFAULT_MODES)}]" in text
    assert f"[default: {','.join(DEFAULT_MODES)}]" in _help("sweep")


@pytest.mark.parametrize("command,option,metavar", [
    ("render", "--size", "W[xH]"), ("render", "--light", "X,Y,Z"), ("render", "--eye", "X,Y,Z"),
    ("render", "--modes", "LIST"), ("render", "--param", "NAME=VALUE"), ("sweep", "--facets", "LIST"),
    ("sweep", "--size", "W[xH],..."), ("sweep", "--modes", "LIST"), ("sweep", "--normals", "LIST"),
    ("sweep", "--targets", "LIST"), ("sweep", "--decimate", "LIST"), ("crosscheck", "--size", "W[xH]"),
])
def test_metavars_say_the_format(command, option, metavar):
    assert f" {option} {metavar} " in _help(command)


def test_the_command_list_is_not_cut_off():
    r = _run("--help")
    listing = r.stdout.split("Commands:", 1)[1]
    assert "..." not in listing
    for name, cmd in main.commands.items():
        assert cmd.get_short_help_str(limit=1000) in " ".join(listing.split()), name


def test_top_level_help_imports_no_numpy():
    import subprocess
    import sys

    code = "import sys; from meshshade_cli.main import entry; sys.argv = ['meshshade', '--help']\n" \
           "try:\n    entry()\nexcept SystemExit:\n    pass\nprint('numpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip().splitlines()[-1] == "False", out.stdout + out.stderr


# ---------------------------------------------------------------- list syntax of sweep
@pytest.mark.parametrize("option,values,field", [
    ("--facets", ["4", "8"], "facets"),
    ("--modes", ["flat", "phong"], "modes"),
    ("--normals", ["analytic", "angle"], "normals"),
    ("--size", ["16", "24x12"], "sizes"),
    ("--targets", ["30", "45"], None),
])
def test_sweep_list_options_take_commas_and_repetition(option, values, field, monkeypatch, tmp_path):
    commas = _sweep_spec(monkeypatch, "sphere", option, ",".join(values), "--out", tmp_path)
    repeated = _sweep_spec(monkeypatch, "sphere", *(a for v in values for a in (option, v)), "--out", tmp_path)
    got = [(getattr(spec, field) if field else targets) for spec, targets in (commas, repeated)]
    assert got[0] == got[1] and len(got[0]) == 2, got


def test_sweep_decimate_takes_commas_and_repetition(monkeypatch, tmp_path):
    import trimesh

    path = tmp_path / "m.ply"
    path.write_bytes(trimesh.exchange.ply.export_ply(trimesh.creation.icosphere(2)))
    commas, _ = _sweep_spec(monkeypatch, path, "--decimate", "0.5,0.25", "--out", tmp_path / "o")
    repeated, _ = _sweep_spec(monkeypatch, path, "--decimate", "0.5", "--decimate", "0.25", "--out", tmp_path / "o")
    assert commas.decimate == repeated.decimate == (0.5, 0.25)


def test_sweep_facets_beside_a_mesh_file_is_refused(tmp_path):
    import trimesh

    path = tmp_path / "m.ply"
    path.write_bytes(trimesh.exchange.ply.export_ply(trimesh.creation.icosphere(1)))
    r = _run("sweep", path, "--facets", "8", "--decimate", "0.5", "--out", tmp_path / "o")
    assert "a mesh file sweeps --decimate" in _one_error_line(r, "--facets")


@pytest.mark.parametrize("args,message", [
    (["--size", "16,0x4"], "size must be two positive integers"),
    (["--facets", "4,x"], "expected comma-separated integers like 4,8,16"),
    (["--targets", ","], "expected at least one"),
])
def test_sweep_list_errors_name_the_flag(args, message, tmp_path):
    r = _run("sweep", "sphere", *args, "--out", tmp_path)
    assert message in _one_error_line(r, args[0])


# ---------------------------------------------------------------- --param
def test_param_sets_the_shapes_parameters(tmp_path):
    r = _run("render", "cylinder", "--param", "radius=0.5", "--param", "height=3,capped=false", "--facets", "8",
             "--size", "16", "--modes", "flat", "--no-scores", "--out", tmp_path)
    assert r.exit_code == 0, r.output
    params = _metrics(tmp_path)["scene"]["params"]
    assert (params["radius"], params["height"], params["capped"]) == (0.5, 3.0, 0.0)


def test_param_reaches_the_sweep(monkeypatch, tmp_path):
    spec, _ = _sweep_spec(monkeypatch, "sine", "--param", "amplitude=0.1", "--param", "periods=2",
                          "--facets", "4", "--out", tmp_path)
    assert spec.params == {"amplitude": 0.1, "periods": 2.0}


@pytest.mark.parametrize("item,message", [
    ("radius", "expected NAME=VALUE, e.g. radius=2, got 'radius'"),
    ("radius=", "expected NAME=VALUE"),
    ("=2", "expected NAME=VALUE"),
    ("radius=big", "radius: expected a number or true/false, got 'big'"),
    ("radius=1,radius=2", "radius is given twice"),
    ("amplitude=0.1", "amplitude"),                 # not a sphere's: the library names the parameter
])
def test_a_bad_param_is_one_line_naming_the_flag(item, message, tmp_path):
    r = _run("render", "sphere", "--param", item, "--out", tmp_path)
    assert message in _one_error_line(r, "--param")


# ---------------------------------------------------------------- view and crosscheck
def test_view_draws_normals_with_show_normals(tmp_path):
    text = _help("view")
    assert "--show-normals" in text and " --normals " not in text
    from PIL import Image

    png = tmp_path / "v.png"
    r = _run("view", "sphere", "--facets", "8", "--show-normals", "--screenshot", png)
    assert r.exit_code == 0, r.output
    img = np.asarray(Image.open(png).convert("RGB"), dtype=float)
    # the glyphs are tomato red: some strongly red pixels that the plain mesh does not have
    plain = tmp_path / "p.png"
    assert _run("view", "sphere", "--facets", "8", "--screenshot", plain).exit_code == 0
    red = lambda a: ((a[..., 0] > 200) & (a[..., 1] < 140)).sum()        # noqa: E731
    assert red(img) > red(np.asarray(Image.open(plain).convert("RGB"), dtype=float)) + 20


def test_silhouette_band_by_hand():
    from meshshade.studies.crosscheck import silhouette_band

    m = np.zeros((20, 20), dtype=bool)
    m[5:15, 5:15] = True
    band = silhouette_band(m, m, px=2)
    # inside: the square less its 4 x 4 core (three rings); outside: two rings around it
    assert band[m].sum() == 100 - 16 and band[~m].sum() == 14 * 14 - 100


def test_crosscheck_prints_a_verdict_and_where_the_differences_are():
    from meshshade.studies.crosscheck import TOLERANCE_255

    r = _run("crosscheck", "sphere", "--facets", "8", "--size", "48", "--json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    for mode in ("flat", "phong"):
        m = out[mode]
        assert m["verdict"] == ("PASS" if m["mean_abs_255"] < TOLERANCE_255 else "FAIL") == "PASS"
        reg = m["regions"]
        assert reg["silhouette"]["pixels"] + reg["interior"]["pixels"] == m["pixels"]
        assert reg["silhouette"]["pixels"] > 0 and reg["interior"]["pixels"] > 0
        line = next(ln for ln in r.stderr.splitlines() if ln.startswith(mode))
        assert f"PASS: mean |ours - VTK| {m['mean_abs_255']:.3f}/255 against a tolerance of 1/255" in line
        assert f"silhouette {reg['silhouette']['pixels']} px" in r.stderr
        assert f"interior {reg['interior']['pixels']} px" in r.stderr


def test_crosscheck_says_fail_when_over_tolerance(monkeypatch):
    import meshshade.studies.crosscheck as cc

    def bad(request):
        region = {"pixels": 10, "mean_abs_255": 3.0, "max_abs_255": 9.0, "over_tolerance": 7}
        entry = {"mean_abs_255": 2.5, "max_abs_255": 9.0, "p99_abs_255": 8.0, "full_frame_mean_abs_255": 1.0,
                 "pixels": 20, "tolerance_255": cc.TOLERANCE_255, "silhouette_px": 2,
                 "regions": {"silhouette": region, "interior": region}, "coverage_mismatch": 3}
        entry["verdict"] = cc.verdict(entry)
        return {"flat": entry, "phong": entry}

    monkeypatch.setattr(cc, "crosscheck", bad)
    r = _run("crosscheck", "sphere")
    assert r.exit_code == 0 and r.stderr.count("FAIL: mean |ours - VTK| 2.500/255") == 2, r.stderr
    assert "7 px at >= 1/255" in r.stderr and "3 px covered by one renderer only" in r.stderr
