"""Refactoring guard: exactly the same face ids, images and scores as another revision.

    python benchmarks/guard.py REV        # e.g. the commit before a restructuring

Checks out REV into a temporary git worktree, renders the same scenes with it and with
this checkout (each in its own process, so the two versions never share a module), and
compares, with a tolerance of 0 (bit for bit):

* face ids and every mode's image: the benchmark's UV spheres (a 1M-triangle sphere at
  256^2, where faces outnumber pixels); sphere, cylinder, sine and double-sine in both
  projections with an oblique light and eye; every mode, ``spherical`` included;
  estimated normals (all four weightings); a mesh file (with and without its normals,
  and with a crease); the effects scene ``examples/two_point_lights.toml`` (point lights,
  Blinn-Phong specular, perspective) and ``examples/supersampled_sine.toml``;
* ``metrics.json`` of a render with scores, without its timings, versions and git sha;
* the scores of a small sweep (timings dropped);
* ``profiles.csv`` of a profile run.

It uses only the public API (``meshshade.RenderRequest``, ``render``, ``write_outputs``,
``load_scene``, ``sweep``, ``SweepSpec``, ``write_profiles``), so it runs unchanged on
both sides of a move of the internals. Exits 1 on any difference, 0 otherwise; fields that
only this checkout's documents have (a sweep column added since REV) are counted, not
differences.

This compares two versions of our own code, so it is a tool for whoever restructures or
optimises, not a test: the tests check the renderer against independent references.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
TOLERANCE = 0.0

DUMP = r"""
import json, shutil, sys, tempfile
from dataclasses import asdict
from pathlib import Path
sys.path.insert(0, {root!r})
import numpy as np
import trimesh
import meshshade as ms

ROOT = Path({root!r})
out, docs = {{}}, {{}}
ALL = "all"

def keep(name, r):
    out[f"{{name}}:face"] = np.asarray(r.gbuffer.face_id)
    for k, v in r.modes.items():
        out[f"{{name}}:{{k}}"] = np.asarray(v.image)
    if r.reference is not None:
        out[f"{{name}}:reference"] = np.asarray(r.reference.image)

for f, s in ((20, 512), (202, 512), (1002, 256), (20, 2048)):
    keep(f"sphere{{f}}@{{s}}", ms.render(ms.RenderRequest(shape="sphere", facets=f, size=(s, s),
                                                         modes=("flat", "gouraud", "gouraud-signed", "phong", "slerp"),
                                                         scores=False)))
for shape in ("sine", "cylinder", "sine2", "sphere"):
    for proj in ("orthographic", "perspective"):
        keep(f"{{shape}}-{{proj}}", ms.render(ms.RenderRequest(shape=shape, facets=12, size=(300, 200), modes=ALL,
                                             projection=proj, scores=False, light=(-1.0, 0.4, 0.6),
                                             eye=(1.0, 2.0, 4.0))))
for kind in ("uniform", "area", "angle", "max"):
    keep(f"ico-{{kind}}", ms.render(ms.RenderRequest(shape="sphere", sphere_kind="ico", facets=2, normals=kind,
                                                     size=(160, 160), modes=ALL)))
# one directory for both sides, emptied first: file paths recorded in metrics.json are then the same
tmp = Path({work!r})
shutil.rmtree(tmp, ignore_errors=True)
tmp.mkdir()
torus = trimesh.creation.torus(1.0, 0.4, major_sections=24, minor_sections=12)
(tmp / "torus.obj").write_text(trimesh.exchange.obj.export_obj(torus, include_normals=True))
box = trimesh.creation.box((1.0, 2.0, 0.5))
(tmp / "box.obj").write_text(trimesh.exchange.obj.export_obj(box, include_normals=False))
keep("mesh-file", ms.render(ms.RenderRequest(mesh=str(tmp / "torus.obj"), size=(200, 160), modes=ALL)))
keep("mesh-angle", ms.render(ms.RenderRequest(mesh=str(tmp / "torus.obj"), normals="angle", size=(200, 160),
                                              modes=ALL, projection="perspective")))
keep("mesh-crease", ms.render(ms.RenderRequest(mesh=str(tmp / "box.obj"), normals="area", crease=45.0,
                                               size=(120, 120), modes=ALL)))
for scene in ("two_point_lights", "supersampled_sine"):
    req = ms.load_scene(ROOT / "examples" / f"{{scene}}.toml")
    keep(f"scene-{{scene}}", ms.render(req))
    req = ms.load_scene(ROOT / "examples" / f"{{scene}}.toml", {{"modes": ALL, "size": (96, 80)}})
    keep(f"scene-{{scene}}-all", ms.render(req))

def untimed(obj):
    if isinstance(obj, dict):
        return {{k: untimed(v) for k, v in obj.items()
                 if k not in ("time_s", "git_sha", "libraries", "meshshade_version")}}
    if isinstance(obj, list):
        return [untimed(v) for v in obj]
    return obj

r = ms.render(ms.RenderRequest(shape="cylinder", facets=10, size=(200, 160), modes=ALL, buffers=True))
docs["metrics"] = untimed(ms.write_outputs(r, tmp / "render"))
r = ms.render(ms.RenderRequest(mesh=str(tmp / "torus.obj"), size=(120, 100), modes=ALL))
docs["metrics-mesh"] = untimed(ms.write_outputs(r, tmp / "render-mesh"))
rows = ms.sweep(ms.SweepSpec(shape="sphere", facets=(6, 10), modes=("all",), normals=("analytic", "angle"),
                             sizes=((64, 64),), repeats=1), tmp / "sweep", jobs=1, progress=False)
docs["sweep"] = sorted((json.loads(json.dumps({{k: v for k, v in asdict(row).items()
                                                if not k.endswith("_ms") and k not in ("key", "workers")}},
                                               default=list)) for row in rows),
                       key=lambda d: json.dumps(d, sort_keys=True))
ms.write_profiles(tmp / "profile", facets=(6, 12))
docs["profiles.csv"] = (tmp / "profile" / "profiles.csv").read_text()
np.savez_compressed({path!r}, **out)
Path({docs!r}).write_text(json.dumps(docs, indent=1, sort_keys=True, default=str))
"""


def dump(root: Path, path: Path, docs: Path) -> None:
    code = DUMP.format(root=str(root), path=str(path), docs=str(docs), work=str(path.parent / "work"))
    subprocess.run([sys.executable, "-c", code], check=True, cwd=tempfile.gettempdir())


def _diff_docs(a, b, where="") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{where}/{k}: only in {'this' if k in b else 'base'}")
            else:
                out += _diff_docs(a[k], b[k], f"{where}/{k}")
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _diff_docs(x, y, f"{where}[{i}]")]
    return [] if a == b else [f"{where}: {str(a)[:80]!r} != {str(b)[:80]!r}"]


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python benchmarks/guard.py REV", file=sys.stderr)
        return 2
    rev = argv[0]
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "base"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), rev],
                       check=True, capture_output=True)
        try:
            t = Path(tmp)
            dump(tree, t / "base.npz", t / "base.json")
            dump(ROOT, t / "this.npz", t / "this.json")
            base, this = np.load(t / "base.npz"), np.load(t / "this.npz")
            face_bad, image_bad, worst = 0, 0, 0.0
            for key in sorted(set(base.files) ^ set(this.files)):
                image_bad += 1
                print(f"{key}: only in {'this checkout' if key in this.files else rev}")
            for key in sorted(set(base.files) & set(this.files)):
                a, b = base[key], this[key]
                if a.shape != b.shape:
                    image_bad += 1
                    print(f"{key}: shape {a.shape} != {b.shape}")
                elif key.endswith(":face"):
                    n = int((a != b).sum())
                    if n:
                        face_bad += 1
                        print(f"{key}: {n} face ids differ")
                else:
                    same = np.array_equal(a, b, equal_nan=True)
                    d = 0.0 if same else float(np.nanmax(np.abs(a - b)))
                    worst = max(worst, d)
                    if not same and d >= TOLERANCE:
                        image_bad += 1
                        print(f"{key}: images differ by {d:.3g} (tolerance {TOLERANCE:g})")
            every = _diff_docs(json.loads((t / "base.json").read_text()), json.loads((t / "this.json").read_text()))
            # keys only this checkout has are fields added since REV (new sweep columns, say):
            # counted, not differences; every other difference is printed
            added = [d for d in every if d.endswith(": only in this")]
            docs = [d for d in every if not d.endswith(": only in this")]
            for d in docs:
                print(f"document {d}")
            print(f"against {rev}: {len(base.files)} arrays; "
                  f"{'identical' if not face_bad else f'{face_bad} scenes with different'} face ids; "
                  f"largest image difference {worst:.3g} (tolerance {TOLERANCE:g}); "
                  f"{len(docs)} differences in metrics.json, sweep scores and profiles.csv, and "
                  f"{len(added)} fields only this checkout has")
            return 1 if face_bad or image_bad or docs else 0
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)],
                           check=False, capture_output=True)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
