"""NVIDIA FLIP of a shaded image against the reference, through the ``flip-evaluator`` package.

FLIP: Andersson, Nilsson, Akenine-Moller, Oskarsson, Astrom and Fairchild, "FLIP: A Difference
Evaluator for Alternating Images", HPG 2020; HDR-FLIP: Andersson, Nilsson, Shirley and
Akenine-Moller, "Visualizing Errors in Rendered High Dynamic Range Images", Eurographics 2021.
The error map and its mean are the package's (``flip_evaluator.evaluate``); nothing of FLIP is
written here.

* LDR-FLIP compares the display-encoded images: the sRGB encoding of clip(I, 0, 1) at the
  white level 1 that PSNR uses, quantised to 8 bits exactly as the PNGs are written
  (``meshshade.io.images.srgb_encode``), so FLIP's own command line run on ``reference.png`` and
  ``<mode>.png`` gives the same mean.
* HDR-FLIP compares the linear intensities, tone-mapped over the exposures FLIP chooses from
  the reference. Its values are not comparable with LDR-FLIP's.
* ``mean`` is FLIP's own mean of the full-frame map; ``surface`` the mean of the map over the
  surface mask eroded by FLIP's filter radius (``flip_radius``), as surface SSIM erodes by its
  window, so that no filter tap reaches across the silhouette.

FLIP runs its own OpenMP threads (the package ships its own libgomp). Every evaluation runs
under ``threadpoolctl.threadpool_limits(threads, user_api="openmp")``: the limit takes effect
whatever the process did before, and 1 is what a forked worker needs (a forked child whose
parent ran FLIP's OpenMP pool hangs in its first parallel region unless it runs on one thread).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import numpy as np

from ..io.images import srgb_encode
from .scores import erode_square

__all__ = ["FlipScore", "flip", "flip_images", "flip_radius", "flip_inputs", "magma", "DYNAMIC_RANGES"]

#: FLIP's dynamic ranges -> the key of the score they give (metrics.json, the sweep's columns)
DYNAMIC_RANGES = {"LDR": "flip", "HDR": "flip_hdr"}

# FLIP's constants for its filters, as flip-evaluator 1.7 defines them (FLIP.h; Andersson et al.
# 2020, Sec. 3.1, Table 1, and Sec. 3.2): the scale parameters b of the sum-of-Gaussians contrast
# sensitivity functions (achromatic, red-green, blue-yellow), and the feature detectors' width
# w in degrees.
_CSF_B = (0.0047, 0.0053, 0.04, 1.0e-5, 1.0e-5, 0.025)
_FEATURE_WIDTH_DEG = 0.082


def flip_radius(ppd: float) -> int:
    """The radius (px) of FLIP's filters at ``ppd`` pixels per degree: how far a pixel of the error
    map sees into its inputs.

    FLIP filters with two separable square kernels, clamped at the image border:

    * the spatial (contrast sensitivity) filter, radius ``ceil(3 sqrt(b_max / (2 pi^2)) ppd)``
      with b_max = 0.04 the widest Gaussian's scale parameter (FLIP.h,
      ``calculateSpatialFilterRadius``; Andersson et al. 2020, Sec. 3.1);
    * the edge and point detectors, radius ``ceil(3 sigma)`` with sigma = w ppd / 2 and
      w = 0.082 degrees (FLIP.h, ``setFeatureFilter``; Sec. 3.2).

    The error at a pixel is a function of both filtered images there, so it sees the square of
    the larger radius (the spatial one: 0.135 ppd against 0.123 ppd). 10 px at the default 67.02
    ppd. In float32, as FLIP computes it, so that the radius is the one it uses.

    Returns
    -------
    int
    """
    f = np.float32
    pi_sq = f(math.pi) * f(math.pi)
    spatial = math.ceil(f(3.0) * np.sqrt(f(max(_CSF_B)) / (f(2.0) * pi_sq)) * f(ppd))
    feature = math.ceil(f(3.0) * (f(0.5) * f(_FEATURE_WIDTH_DEG) * f(ppd)))
    return int(max(spatial, feature))


@dataclass(frozen=True, eq=False, repr=False)
class FlipScore:
    """FLIP of one image against the reference, in one dynamic range.

    Attributes
    ----------
    dynamic_range : "LDR" or "HDR"
    ppd : float, the pixels per degree it was evaluated at.
    mean : float, FLIP's mean over the full frame (0 for identical images).
    surface : float or None, the mean over the surface mask eroded by ``radius``; None when
        nothing is left of the mask.
    radius : int, the erosion (px): ``flip_radius(ppd)``.
    surface_pixels : int, the pixels of the eroded mask.
    error_map : (H, W) float32 in [0, 1], FLIP's error map.
    """

    dynamic_range: str
    ppd: float
    mean: float
    surface: float | None
    radius: int
    surface_pixels: int
    error_map: np.ndarray = field(compare=False)

    @property
    def key(self) -> str:
        """The score's key: ``"flip"`` (LDR) or ``"flip_hdr"``."""
        return DYNAMIC_RANGES[self.dynamic_range]

    def values(self) -> dict:
        """``{key: mean, key + "_surface": surface}``: the score as metrics.json and the sweep store it."""
        return {self.key: self.mean, f"{self.key}_surface": self.surface}

    def __repr__(self) -> str:
        surf = "-" if self.surface is None else f"{self.surface:.4f}"
        return f"<FlipScore {self.dynamic_range} {self.mean:.4f}, surface {surf}, {self.ppd:g} ppd>"


def flip_inputs(image: np.ndarray, dynamic_range: str) -> np.ndarray:
    """An image as FLIP takes it: three equal channels, float32, C-contiguous.

    FLIP needs (H, W, 3): an (H, W, 1) image gives a wrong mean, or crashes, in flip-evaluator
    1.7, so the grey channel is replicated.

    Parameters
    ----------
    image : (H, W) float64 linear intensity.
    dynamic_range : "LDR": the 8-bit sRGB values of the PNGs, as v / 255 in float32 (what FLIP's
        own loader makes of a PNG); "HDR": the linear intensities.

    Returns
    -------
    (H, W, 3) float32
    """
    if dynamic_range == "LDR":
        grey = srgb_encode(image).astype(np.float32) / np.float32(255.0)
    else:
        grey = image.astype(np.float32)
    return np.ascontiguousarray(np.repeat(grey[:, :, None], 3, axis=2))


def flip_images(images: dict, reference: np.ndarray, surface_mask: np.ndarray, *, dynamic_ranges, ppd: float,
                threads: int) -> dict:
    """FLIP of every image against the reference, in each dynamic range.

    Parameters
    ----------
    images : dict name -> (H, W) float64 linear intensity.
    reference : (H, W) float64 linear intensity.
    surface_mask : (H, W) bool, pixels covered by both the mesh and the true surface.
    dynamic_ranges : sequence of "LDR", "HDR".
    ppd : float, pixels per degree (positive and finite: ``RenderRequest`` checks it).
    threads : int, FLIP's OpenMP threads, at least 1.

    Returns
    -------
    dict name -> tuple of FlipScore, one per dynamic range, in the order given.
    """
    import flip_evaluator                       # heavy (OpenMP extension): only when FLIP runs
    from threadpoolctl import threadpool_limits

    radius = flip_radius(ppd)
    inner = erode_square(surface_mask, radius)
    n_inner = int(inner.sum())
    out: dict = {name: [] for name in images}
    # after the import, so that threadpoolctl sees the package's own OpenMP runtime
    with threadpool_limits(limits=int(threads), user_api="openmp"):
        for dr in dynamic_ranges:
            ref = flip_inputs(reference, dr)
            # FLIP is a function of its two inputs alone: images whose inputs are the same bytes
            # (gouraud-signed and phong-unnormalized at 8 bits, almost always) are evaluated once
            done: dict = {}
            for name, image in images.items():
                test = flip_inputs(image, dr)
                key = hashlib.blake2b(test, digest_size=32).digest()     # not the bytes: 48 MB at 2048^2
                if key not in done:
                    emap, mean, _ = flip_evaluator.evaluate(ref, test, dr, inputsRGB=dr == "LDR", applyMagma=False,
                                                            computeMeanError=True, parameters={"ppd": float(ppd)})
                    emap = np.ascontiguousarray(emap[:, :, 0])                  # (H, W, 1) -> (H, W) float32
                    emap.flags.writeable = False           # one map may serve several modes
                    surface = float(np.mean(emap[inner], dtype=np.float64)) if n_inner else None
                    done[key] = FlipScore(dynamic_range=dr, ppd=float(ppd), mean=float(mean), surface=surface,
                                          radius=radius, surface_pixels=n_inner, error_map=emap)
                out[name].append(done[key])
    return {name: tuple(scores) for name, scores in out.items()}


def flip(image: np.ndarray, reference: np.ndarray, surface_mask: np.ndarray, *, dynamic_range: str = "LDR",
         ppd: float, threads: int = 1) -> FlipScore:
    """FLIP of one image against the reference (``flip_images`` for one image and one range).

    Parameters
    ----------
    image, reference : (H, W) float64 linear intensities.
    surface_mask : (H, W) bool.
    dynamic_range : "LDR" or "HDR".
    ppd : float, pixels per degree, positive and finite.
    threads : int, FLIP's OpenMP threads.

    Returns
    -------
    FlipScore
    """
    return flip_images({"image": image}, reference, surface_mask, dynamic_ranges=(dynamic_range,), ppd=ppd,
                       threads=threads)["image"][0]


def magma(error_map: np.ndarray) -> np.ndarray:
    """FLIP's visualisation of an error map: its magma colour map, as FLIP applies it.

    FLIP's table is matplotlib's 256-entry magma (Smith and van der Walt), indexed by
    ``int(255 v + 0.5)`` (FLIP.h, ``colorMap``); applied to the map already computed, so that the
    picture costs no second evaluation.

    Parameters
    ----------
    error_map : (H, W) float32 in [0, 1].

    Returns
    -------
    (H, W, 3) uint8 RGB.
    """
    from matplotlib import colormaps

    table = colormaps["magma"].resampled(256)(np.arange(256))[:, :3]          # (256, 3) float64
    index = np.clip((np.asarray(error_map, dtype=np.float32) * np.float32(255.0) + np.float32(0.5)).astype(np.int64),
                    0, 255)
    return np.round(table[index] * 255.0).astype(np.uint8)
