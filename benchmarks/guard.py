"""Optimisation guard: the same face ids and images (within 1e-12) as another revision.

    python benchmarks/guard.py REV        # e.g. the commit before an optimisation

Checks out REV into a temporary git worktree, renders the same scenes with it and with
this checkout (each in its own process, so the two versions never share a module), and
compares: face ids must be identical and every mode's image within 1e-12 (float64).
Exits 1 on any difference, 0 otherwise. The scenes: the benchmark's UV spheres (a 1M
sphere at 256^2, where faces outnumber pixels), plus perspective and orthographic
sine, cylinder, double-sine and sphere scenes with an oblique light and eye.

This compares two versions of our own code, so it is a tool for whoever optimises, not
a test: the tests check the renderer against independent references.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
MODES = ("flat", "gouraud", "gouraud-signed", "phong", "slerp")
TOLERANCE = 1e-12

DUMP = r"""
import sys
sys.path.insert(0, {root!r})
import numpy as np
from assets_gen import Sphere
from meshshade.camera import frame_camera
from meshshade.mesh import Mesh
from meshshade.pipeline import DEFAULT_LIGHT, RenderRequest, render, shade_mesh
modes = {modes!r}
out = {{}}
for f, s in ((20, 512), (202, 512), (1002, 256), (20, 2048)):
    m = Sphere(1.0).tessellate(f)
    mesh = Mesh(np.asarray(m.vertices), np.asarray(m.faces), np.asarray(m.vertex_normals))
    r = shade_mesh(mesh, frame_camera(np.zeros(3), 1.0, (s, s)), DEFAULT_LIGHT, modes)
    out[f"sphere{{f}}@{{s}}:face"] = r.gbuffer.face_id
    for k, v in r.modes.items():
        out[f"sphere{{f}}@{{s}}:{{k}}"] = v.image
for shape in ("sine", "cylinder", "sine2", "sphere"):
    for proj in ("orthographic", "perspective"):
        r = render(RenderRequest(shape=shape, facets=12, size=(300, 200), modes=modes, projection=proj,
                                 scores=False, light=(-1.0, 0.4, 0.6), eye=(1.0, 2.0, 4.0)))
        out[f"{{shape}}-{{proj}}:face"] = r.gbuffer.face_id
        for k, v in r.modes.items():
            out[f"{{shape}}-{{proj}}:{{k}}"] = v.image
np.savez_compressed({path!r}, **out)
"""


def dump(root: Path, path: Path) -> None:
    code = DUMP.format(root=str(root), modes=MODES, path=str(path))
    subprocess.run([sys.executable, "-c", code], check=True, cwd=tempfile.gettempdir())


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
            dump(tree, Path(tmp) / "base.npz")
            dump(ROOT, Path(tmp) / "this.npz")
            base, this = np.load(Path(tmp) / "base.npz"), np.load(Path(tmp) / "this.npz")
            face_bad, image_bad, worst = 0, 0, 0.0
            for key in base.files:
                if key.endswith(":face"):
                    n = int((base[key] != this[key]).sum())
                    if n:
                        face_bad += 1
                        print(f"{key}: {n} face ids differ")
                else:
                    d = float(np.abs(base[key] - this[key]).max())
                    worst = max(worst, d)
                    if d > TOLERANCE:
                        image_bad += 1
                        print(f"{key}: images differ by {d:.3g} (> {TOLERANCE:g})")
            print(f"against {rev}: {'identical' if not face_bad else f'{face_bad} scenes with different'} "
                  f"face ids; largest image difference {worst:.3g} (limit {TOLERANCE:g})")
            return 1 if face_bad or image_bad else 0
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)],
                           check=False, capture_output=True)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
