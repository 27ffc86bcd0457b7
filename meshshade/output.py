"""Files of ``meshshade render``: EXR, PNG, error images, G-buffer and metrics.json.

Every file is written atomically (a temporary name in the same directory,
then ``os.replace``), so an interrupted render never leaves a truncated file
that looks valid, and a render into a directory that holds results replaces
only the files it writes. ``metrics.json`` lists every file the run wrote.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import tempfile
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path

import numpy as np

__all__ = ["write_outputs", "metrics_document", "srgb_encode", "to_json_safe", "new_figure", "save_figure",
           "SCHEMA_VERSION"]

SCHEMA_VERSION = 1
_LIBRARIES = ("numpy", "scipy", "trimesh", "scikit-image", "OpenImageIO", "matplotlib", "pyvista", "click")


def _current_umask() -> int:
    mask = os.umask(0)          # the only way to read it is to set it; put it back at once
    os.umask(mask)
    return mask


_UMASK = _current_umask()


@contextmanager
def _atomic(path: Path):
    """Yield a temporary path beside ``path`` (same extension); rename on success."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    # mkstemp makes the file 0600; the output is the user's ordinary file, so give it the
    # mode a plain open() would (0666 less the umask)
    os.fchmod(fd, 0o666 & ~_UMASK)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """sRGB transfer function (IEC 61966-2-1) of clip(I, 0, 1), as uint8.

    Parameters
    ----------
    linear : (H, W) float64 linear intensity.

    Returns
    -------
    (H, W) uint8, display-encoded.
    """
    x = np.clip(linear, 0.0, 1.0)
    enc = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(enc * 255.0).astype(np.uint8)


def _write_oiio(path: Path, pixels: np.ndarray, channels: tuple[str, ...], fmt, alpha: int = -1) -> None:
    import OpenImageIO as oiio

    h, w = pixels.shape[:2]
    nch = len(channels)
    spec = oiio.ImageSpec(w, h, nch, fmt)
    spec.channelnames = channels
    spec.alpha_channel = alpha
    with _atomic(path) as tmp:
        out = oiio.ImageOutput.create(str(tmp))
        if out is None:
            raise OSError(f"OpenImageIO cannot write {path}: {oiio.geterror()}")
        if not out.open(str(tmp), spec):
            raise OSError(f"OpenImageIO cannot open {path} for writing: {out.geterror()}")
        ok = out.write_image(np.ascontiguousarray(pixels.reshape(h, w, nch)))
        out.close()
        if not ok:
            raise OSError(f"OpenImageIO failed writing {path}: {out.geterror()}")


def write_exr(path: Path, image: np.ndarray, coverage: np.ndarray) -> None:
    """Float32 linear intensity in channel ``Y``, coverage in ``A``."""
    import OpenImageIO as oiio

    data = np.stack([image, coverage.astype(np.float64)], axis=-1).astype(np.float32)
    _write_oiio(path, data, ("Y", "A"), oiio.FLOAT, alpha=1)


def write_png(path: Path, image: np.ndarray) -> None:
    """8-bit grey PNG, sRGB-encoded from clip(I, 0, 1)."""
    import OpenImageIO as oiio

    _write_oiio(path, srgb_encode(image), ("Y",), oiio.UINT8)


def new_figure(width: float, height: float):
    """A matplotlib figure on the Agg canvas (the object API: no pyplot global state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig, directory: Path, name: str) -> bytes:
    """Write ``name.png`` and ``name.svg`` into ``directory`` atomically; return the PNG bytes."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    png = buf.getvalue()
    with _atomic(Path(directory) / f"{name}.png") as tmp:
        tmp.write_bytes(png)
    with _atomic(Path(directory) / f"{name}.svg") as tmp:
        fig.savefig(tmp, format="svg", bbox_inches="tight")
    return png


def write_error_images(out_dir: Path, errors: dict, surface_mask: np.ndarray, mismatch: np.ndarray) -> list[str]:
    """Colour-mapped |mode - reference|, one PNG per mode, all on one scale.

    The scale runs from 0 to the largest error over the surface mask among
    all modes, with a square-root colour ramp so small errors stay visible,
    and a colour bar on each image shows it. Background is dark grey. Pixels covered by
    only one of the mesh and the true surface (the silhouette mismatch, an
    O(1) error of coverage rather than of shading) are drawn magenta.

    One figure serves every mode: each mode's errors are colour-mapped to RGBA here and
    swapped into the same image, so matplotlib neither rebuilds the axes and colour bar
    nor renormalises a masked array per mode (half the time for six modes, with the same
    pixels in the PNGs).
    """
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import PowerNorm

    vmax = max((float(np.max(e[surface_mask])) if surface_mask.any() else 0.0) for e in errors.values())
    vmax = vmax if vmax > 0 else 1e-12
    norm, cmap = PowerNorm(0.5, vmin=0.0, vmax=vmax), colormaps["inferno"]
    h, w = surface_mask.shape
    fig = new_figure(6.4, 6.4 * h / w * 0.85 + 0.6)
    ax = fig.add_axes((0.03, 0.08, 0.78, 0.84))
    ax.set_facecolor("0.25")                      # shows through the transparent background
    ax.set_xticks([])
    ax.set_yticks([])
    im = ax.imshow(np.zeros((h, w, 4), dtype=np.uint8), interpolation="nearest")
    title = ax.set_title("", fontsize=9)
    cax = fig.add_axes((0.84, 0.08, 0.04, 0.84))
    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), cax=cax,
                 label="|error|, linear intensity (scale shared by all modes)")
    written = []
    for name, err in errors.items():
        rgba = cmap(norm(err), bytes=True)
        rgba[~surface_mask, 3] = 0
        rgba[mismatch] = (255, 0, 255, 255)
        im.set_data(rgba)
        title.set_text(f"|{name} - reference|  (magenta: silhouette mismatch)")
        path = out_dir / f"error_{name}.png"
        with _atomic(path) as tmp:
            # zlib level 1 instead of 6: the same pixels, 0.66x the time of six figures, files
            # about 1.35x as large (these are diagnostics, rewritten on every render)
            fig.savefig(tmp, format="png", pil_kwargs={"compress_level": 1})
        written.append(path.name)
    return written


def to_json_safe(obj):
    """Replace non-finite floats: inf -> "inf", -inf -> "-inf", NaN -> None; arrays -> lists."""
    if isinstance(obj, dict):
        return {str(k): to_json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_json_safe(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        if math.isnan(v):
            return None
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return v
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def _git_sha() -> str | None:
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def _versions() -> dict:
    out = {}
    for lib in _LIBRARIES:
        try:
            out[lib] = metadata.version(lib)
        except metadata.PackageNotFoundError:
            out[lib] = None
    return out


def metrics_document(result, files: list[str] | None = None, write_time: float | None = None) -> dict:
    """The metrics document of a render (see README, "metrics.json").

    Parameters
    ----------
    result : RenderResult
    files : names of the files written, or None when nothing was written.
    write_time : seconds spent writing, if any.
    """
    from . import __version__

    req, cam = result.request, result.camera
    plan = [s.name for s in result.plan] + (["write"] if files is not None else [])
    modes = {}
    for name, res in result.modes.items():
        entry = {"time_s": {"shade": result.mode_time_s[name]}, "diagnostics": res.diagnostics}
        if result.scores is not None:
            entry.update(result.scores[name].to_json())
        if files is not None:
            entry["image"] = f"{name}.exr"
            if result.scores is not None:
                entry["error_image"] = f"error_{name}.png"
        modes[name] = entry
    times = dict(result.time_s)
    if write_time is not None:
        times["write"] = write_time
        times["total"] = times.get("total", 0.0) + write_time
    doc = {
        "schema_version": SCHEMA_VERSION,
        "meshshade_version": __version__,
        "git_sha": _git_sha(),
        "libraries": _versions(),
        "scene": {
            "shape": result.mesh.metadata.get("shape", req.shape), "params": result.mesh.metadata.get("params", {}),
            "tessellation": result.mesh.metadata.get("kind", "grid" if req.shape.startswith("sine") else "rings"),
            "crease_deg": req.crease,
            "facets": result.mesh.metadata.get("facets", req.facets), "triangles": int(len(result.mesh.faces)),
            "vertices": int(len(result.mesh.vertices)),
            "normals": result.diagnostics.get("normals_used", req.normals), "size": list(req.size),
            "light": list(req.light), "kd": req.effects.material.kd, "effects": req.effects.to_json(),
            "camera": cam.to_json(),
        },
        "plan": plan,
        "reference": ({**(result.reference_info or {"kind": "analytic"}),
                       "image": "reference.exr" if files is not None else None}
                      if result.reference is not None else None),
        "modes": modes,
        "normals_error_deg": result.normals_error_deg,
        "diagnostics": result.diagnostics,
        "time_s": times,
    }
    if files is not None:
        doc["files"] = sorted(files + ["metrics.json"])
    return to_json_safe(doc)


def ensure_writable_dir(out_dir) -> Path:
    """Create ``out_dir`` if needed and prove it writable with a probe file.

    Raises
    ------
    OSError naming the directory when it cannot be created or written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fd, probe = tempfile.mkstemp(prefix=".meshshade-probe-", dir=out)
    os.close(fd)
    os.unlink(probe)
    return out


def write_outputs(result, out_dir, buffers: bool | None = None) -> dict:
    """Write every output file of a render into ``out_dir`` and return the metrics document.

    Parameters
    ----------
    result : RenderResult
    out_dir : str or Path, created if missing.
    buffers : bool, optional
        Write ``gbuffer.npz`` (defaults to ``result.request.buffers``).
    """
    import time

    t0 = time.perf_counter()
    out = ensure_writable_dir(out_dir)
    files: list[str] = []
    cover = result.coverage if result.coverage is not None else result.gbuffer.mask
    for name, res in result.modes.items():
        write_exr(out / f"{name}.exr", res.image, cover)
        write_png(out / f"{name}.png", res.image)
        files += [f"{name}.exr", f"{name}.png"]
    if result.reference is not None:
        ref = result.reference
        write_exr(out / "reference.exr", ref.image, ref.mask)
        write_png(out / "reference.png", ref.image)
        files += ["reference.exr", "reference.png"]
        errors = {m: np.abs(r.image - ref.image) for m, r in result.modes.items()}
        files += write_error_images(out, errors, result.surface_mask, (cover > 0) ^ ref.mask)
    if buffers if buffers is not None else result.request.buffers:
        g = result.gbuffer
        arrays = {"face_id": g.face_id, "depth": g.depth, "mask": cover}
        if result.reference is not None:
            arrays.update(reference_mask=result.reference.mask, surface_mask=result.surface_mask,
                          true_normal=result.reference.normal.astype(np.float32))
        for name, res in result.modes.items():
            if res.normal is not None:
                arrays[f"normal_{name}"] = g.scatter(res.normal).astype(np.float32)
        with _atomic(out / "gbuffer.npz") as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, **arrays)
        files.append("gbuffer.npz")
    doc = metrics_document(result, files, write_time=time.perf_counter() - t0)
    with _atomic(out / "metrics.json") as tmp:
        tmp.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    return doc
