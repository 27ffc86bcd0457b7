"""Scores of a shaded image against the reference, on float images.

* PSNR and SSIM over the full frame. SSIM is scikit-image's
  ``structural_similarity(..., data_range=1.0, gaussian_weights=True,
  sigma=1.5, use_sample_covariance=False)``, following Wang et al., "Image
  quality assessment: from error visibility to structural similarity", IEEE
  TIP 2004, computed here in NumPy with the same arithmetic in the same order
  (``gaussian_filter`` is scipy.ndimage's, tap for tap), so that its values are
  scikit-image's to the last bit, without importing scipy or scikit-image (0.3 s and
  more at start-up). The reference's Gaussian moments are computed once for all
  the modes of a frame (``score_modes``), each mode's own and cross moments per mode.
* PSNR over the *surface* mask: pixels covered by both the mesh and the
  true surface (silhouette differences are O(1) per pixel and would cap every
  mode near +6 dB per doubling; docs/numerics.md).
* SSIM over the surface mask: the mean of the SSIM map over the surface mask
  eroded by the Gaussian window's radius (5 px for sigma 1.5, truncate 3.5),
  so that no window sees a silhouette pixel (``erode_square``: scipy's
  ``binary_erosion`` with a square structure and ``border_value=0``).
* The maximum absolute error over the surface mask.
* ``normal_error_deg``: mean and max angle between the mode's per-pixel
  normal and the true normal over the surface mask (None for Gouraud).
* NVIDIA FLIP, when asked for, is computed apart (``meshshade.metrics.flip``, a stage of its
  own) and carried here (``Scores.flip``).

Identical images give PSNR = inf (written to JSON as the string "inf").
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..kernels import angle_between_soa

__all__ = ["Scores", "score", "score_modes", "psnr", "structural_similarity", "gaussian_filter", "erode_square", "erode_diamond", "SSIM_SIGMA",
           "ssim_radius"]

SSIM_SIGMA = 1.5
SSIM_TRUNCATE = 3.5   # scikit-image's Gaussian truncation for SSIM
SSIM_K1, SSIM_K2 = 0.01, 0.03   # scikit-image's (and Wang et al.'s) constants


def ssim_radius(sigma: float = SSIM_SIGMA) -> int:
    """Radius (px) of scikit-image's Gaussian SSIM window: win_size = 2 r + 1."""
    return int(SSIM_TRUNCATE * sigma + 0.5)


def _gaussian_weights(sigma: float, radius: int) -> np.ndarray:
    # scipy.ndimage's _gaussian_kernel1d (order 0), expression for expression
    x = np.arange(-radius, radius + 1)
    phi = np.exp(-0.5 / (sigma * sigma) * x ** 2)
    return phi / phi.sum()


#: The SSIM window's 1-D weights, (2 r + 1,) float64 (symmetric, summing to 1).
SSIM_WEIGHTS = _gaussian_weights(SSIM_SIGMA, ssim_radius())


#: Rows filtered at a time by ``gaussian_filter``: a block's temporaries stay in the L2 cache
#: (at 512 px a row, 32 rows of 3 stacked images are 0.4 MB). Each output sample is computed
#: by the same operations whatever the block.
FILTER_ROWS = 32


def _taps(shifted, weights: np.ndarray) -> np.ndarray:
    """One pass of scipy.ndimage.correlate1d's loop for a symmetric kernel: ``shifted(k)`` is
    the input moved by k - r samples along the pass's axis; per output sample it computes
    ``x[i] w[r]``, then for j = r, r - 1, ..., 1 adds ``(x[i - j] + x[i + j]) w[r - j]``: the
    operations of scipy's C loop, in its order, so the same doubles."""
    r = len(weights) // 2
    out = shifted(r) * weights[r]
    pair = np.empty_like(out)
    for j in range(r, 0, -1):                     # a loop over the kernel's taps, not over pixels
        np.add(shifted(r - j), shifted(r + j), out=pair)
        pair *= weights[r - j]
        out += pair
    return out


def gaussian_filter(images: np.ndarray) -> np.ndarray:
    """The SSIM window's Gaussian filter over the last two axes: for each (H, W) image,
    ``scipy.ndimage.gaussian_filter(image, SSIM_SIGMA, mode="reflect", truncate=3.5)``, bit for bit:
    scipy's correlate1d along the rows' axis, then the columns', each with scipy's "reflect"
    boundary, which is NumPy's "symmetric" padding (d c b a | a b c d), in blocks of
    ``FILTER_ROWS`` rows.

    Parameters
    ----------
    images : (..., H, W) float64

    Returns
    -------
    (..., H, W) float64
    """
    x = np.asarray(images, dtype=np.float64)
    w = SSIM_WEIGHTS
    r = len(w) // 2
    h, width = x.shape[-2:]
    lead = [(0, 0)] * (x.ndim - 2)
    padded = np.pad(x, lead + [(r, r), (0, 0)], mode="symmetric")      # (..., H + 2 r, W)
    out = np.empty_like(x)
    for i0 in range(0, h, FILTER_ROWS):           # blocks of rows, each filtered down, then across
        i1 = min(h, i0 + FILTER_ROWS)
        down = _taps(lambda k: padded[..., i0 + k:i1 + k, :], w)
        across = np.pad(down, lead + [(0, 0), (r, r)], mode="symmetric")
        out[..., i0:i1, :] = _taps(lambda k: across[..., k:k + width], w)
    return out


def erode_square(mask: np.ndarray, radius: int) -> np.ndarray:
    """Pixels whose whole (2 radius + 1)^2 square lies in ``mask``, outside the image counting as
    outside the mask: ``scipy.ndimage.binary_erosion(mask, structure=np.ones((2 r + 1,) * 2),
    border_value=0)``, as a row erosion and then a column erosion.

    Parameters
    ----------
    mask : (H, W) bool
    radius : int >= 0

    Returns
    -------
    (H, W) bool
    """
    m = np.pad(np.asarray(mask, dtype=bool), radius, mode="constant", constant_values=False)
    width = 2 * radius + 1
    windows = np.lib.stride_tricks.sliding_window_view
    rows = windows(m, width, axis=0).all(axis=-1)                  # (H, W + 2 r)
    return windows(rows, width, axis=1).all(axis=-1)               # (H, W)


def erode_diamond(mask: np.ndarray, radius: int) -> np.ndarray:
    """Pixels whose whole diamond of ``radius`` (|dx| + |dy| <= radius) lies in ``mask``, outside
    the image counting as outside the mask: ``scipy.ndimage.binary_erosion(mask,
    iterations=radius, border_value=0)`` (its default cross, ``radius`` times) for radius >= 1;
    the mask itself for radius 0 (where scipy's ``iterations=0`` erodes until nothing changes).

    Parameters
    ----------
    mask : (H, W) bool
    radius : int >= 0

    Returns
    -------
    (H, W) bool
    """
    m = np.asarray(mask, dtype=bool).copy()
    for _ in range(radius):              # a few iterations of whole-image operations, not per pixel
        p = np.pad(m, 1, mode="constant", constant_values=False)
        m &= p[:-2, 1:-1]
        m &= p[2:, 1:-1]
        m &= p[1:-1, :-2]
        m &= p[1:-1, 2:]
    return m


@dataclass(frozen=True)
class _ReferenceMoments:
    """The reference's half of SSIM, shared by every mode: its Gaussian mean, variance and
    squared mean (scikit-image's ux, vx and ux**2)."""

    image: np.ndarray
    mean: np.ndarray
    variance: np.ndarray
    mean_sq: np.ndarray

    @classmethod
    def of(cls, reference: np.ndarray) -> "_ReferenceMoments":
        ux, uxx = gaussian_filter(np.stack([reference, reference * reference]))
        return cls(reference, ux, 1.0 * (uxx - ux * ux), ux ** 2)


def _ssim_map(ref: _ReferenceMoments, image: np.ndarray, data_range: float) -> np.ndarray:
    """scikit-image's SSIM map of (reference, image), population covariance, its expressions
    in its order (im1 = the reference, im2 = the image)."""
    ux, im1 = ref.mean, ref.image
    uy, uyy, uxy = gaussian_filter(np.stack([image, image * image, im1 * image]))
    vy = 1.0 * (uyy - uy * uy)
    vxy = 1.0 * (uxy - ux * uy)
    c1 = (SSIM_K1 * data_range) ** 2
    c2 = (SSIM_K2 * data_range) ** 2
    a1 = 2 * ux * uy + c1
    a2 = 2 * vxy + c2
    b1 = ref.mean_sq + uy ** 2 + c1
    b2 = ref.variance + vy + c2
    return (a1 * a2) / (b1 * b2)


def structural_similarity(image: np.ndarray, reference: np.ndarray, *, data_range: float) -> tuple[float, np.ndarray]:
    """Full-frame SSIM and its map: scikit-image's ``structural_similarity(reference, image,
    data_range=data_range, gaussian_weights=True, sigma=1.5, use_sample_covariance=False,
    full=True)``, bit for bit.

    Parameters
    ----------
    image, reference : (H, W) float64, both sides at least 2 r + 1 = 11 px.
    data_range : float

    Returns
    -------
    (float, (H, W) float64): the mean of the map over the frame less its r-pixel border, and the map.

    Raises
    ------
    InputError (param ``image``) for images of different shapes or smaller than the window.
    """
    image, reference = _checked(image, reference)
    r = ssim_radius()
    if min(image.shape) < 2 * r + 1:
        raise InputError(f"image: SSIM needs at least {2 * r + 1} x {2 * r + 1} pixels, got "
                         f"{image.shape[1]} x {image.shape[0]}", "image")
    smap = _ssim_map(_ReferenceMoments.of(reference), image, data_range)
    return float(smap[r:-r, r:-r].mean(dtype=np.float64)), smap


def _checked(image, reference) -> tuple[np.ndarray, np.ndarray]:
    image, reference = np.asarray(image, dtype=np.float64), np.asarray(reference, dtype=np.float64)
    if image.ndim != 2 or image.shape != reference.shape:
        raise InputError(f"image: expected two (H, W) images of one shape, got {image.shape} and "
                         f"{reference.shape}", "image")
    return image, reference


@dataclass(frozen=True, repr=False)
class Scores:
    """Scores of one mode. PSNR in dB (``inf`` for identical images).

    Surface scores are None when the surface mask (or its eroded interior,
    for SSIM) is empty; SSIM is None for images smaller than its 11 x 11 window, and when it
    was not asked for. ``flip`` holds a ``meshshade.metrics.flip.FlipScore`` per dynamic range
    FLIP was asked for (none by default).
    """

    psnr: float
    ssim: float | None
    psnr_surface: float | None
    ssim_surface: float | None
    max_abs_error: float | None
    normal_error_deg: dict | None
    surface_pixels: int
    flip: tuple = field(default=(), compare=False)

    def __repr__(self) -> str:
        def num(v, spec):
            return "-" if v is None else format(v, spec)
        flip = "".join(f", FLIP {fs.dynamic_range} {num(fs.mean, '.4f')}, surface {num(fs.surface, '.4f')}"
                       for fs in self.flip)
        return (f"<Scores PSNR {num(self.psnr, '.2f')} dB, surface {num(self.psnr_surface, '.2f')} dB, "
                f"SSIM {num(self.ssim, '.4f')}, surface {num(self.ssim_surface, '.4f')}{flip}, "
                f"{self.surface_pixels} surface px>")

    def values(self) -> dict:
        """Every score by its name in metrics.json and the sweep's columns (``flip``,
        ``flip_surface``, ``flip_hdr``, ``flip_hdr_surface`` only when FLIP ran)."""
        out = {"psnr": self.psnr, "ssim": self.ssim, "psnr_surface": self.psnr_surface,
               "ssim_surface": self.ssim_surface, "max_abs_error": self.max_abs_error,
               "normal_error_deg": self.normal_error_deg, "surface_pixels": self.surface_pixels}
        for fs in self.flip:
            out.update(fs.values())
        return out

    def to_json(self) -> dict:
        return self.values()


def psnr(mse: float, data_range: float = 1.0) -> float:
    """PSNR in dB from a mean squared error; ``inf`` when the MSE is 0."""
    if mse <= 0:
        return math.inf
    return 10.0 * math.log10(data_range * data_range / mse)


def score(image: np.ndarray, reference: np.ndarray, surface_mask: np.ndarray, *, data_range: float,
          normal: np.ndarray | None = None, true_normal: np.ndarray | None = None, ssim: bool = True) -> Scores:
    """Score one image (``score_modes`` of one mode).

    Parameters
    ----------
    image, reference : (H, W) float64 linear intensities.
    surface_mask : (H, W) bool, pixels covered by both mesh and true surface.
    data_range : float
        Required, not guessed from the dtype (as scikit-image insists); 1.0
        for our linear intensities in [0, 1].
    normal, true_normal : (H, W, 3) float64, optional
        Per-pixel normals of the mode and of the true surface.
    ssim : bool
        Compute SSIM (full and surface); without it both are None.
    """
    return score_modes({"image": image}, reference, surface_mask, data_range=data_range,
                       normals={"image": normal}, true_normal=true_normal, ssim=ssim)["image"]


def score_modes(images: dict, reference: np.ndarray, surface_mask: np.ndarray, *, data_range: float,
                normals: dict | None = None, true_normal: np.ndarray | None = None, ssim: bool = True,
                threads: int = 1) -> dict:
    """Score every mode's image against one reference.

    What depends on the reference alone (its Gaussian moments for SSIM, the eroded surface
    mask) is computed once; each mode is then scored on its own, on up to ``threads``
    threads. Every mode's scores are computed by the same operations whatever the thread
    count, so they do not depend on it.

    Parameters
    ----------
    images : dict mode -> (H, W) float64 linear intensities.
    reference : (H, W) float64
    surface_mask : (H, W) bool, pixels covered by both mesh and true surface.
    data_range : float, required (1.0 for our linear intensities in [0, 1]).
    normals : dict mode -> (H, W, 3) float64 or None, optional: the modes' per-pixel normals.
    true_normal : (H, W, 3) float64, optional: the true surface's.
    ssim : bool, compute SSIM (full and surface); without it both are None.
    threads : int >= 1, threads to score the modes on.

    Returns
    -------
    dict mode -> Scores, in the order of ``images``.

    Raises
    ------
    InputError (param ``image``) for images of a shape other than the reference's;
    (``threads``) for a thread count below 1.
    """
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise InputError(f"threads: expected an integer >= 1, got {threads!r}", "threads")
    reference = np.asarray(reference, dtype=np.float64)
    surface_mask = np.asarray(surface_mask, dtype=bool)
    checked = {name: _checked(img, reference)[0] for name, img in images.items()}
    r = ssim_radius()
    with_ssim = ssim and min(reference.shape) >= 2 * r + 1   # smaller than one window: undefined, not guessed
    moments = _ReferenceMoments.of(reference) if with_ssim and checked else None
    inner = erode_square(surface_mask, r) if with_ssim else None
    normals = normals or {}
    # the true normal's components over the surface, gathered once for every mode
    true_soa = ([np.asarray(true_normal)[..., k][surface_mask] for k in range(3)]
                if true_normal is not None and surface_mask.any() else None)

    def one(name):
        return _score_one(checked[name], reference, moments, surface_mask, inner, data_range, normals.get(name),
                          true_soa)

    names = list(checked)
    if threads > 1 and len(names) > 1:
        with ThreadPoolExecutor(max_workers=min(int(threads), len(names))) as pool:
            return dict(zip(names, pool.map(one, names)))
    return {name: one(name) for name in names}


def _score_one(image, reference, moments, surface_mask, inner, data_range, normal, true_soa) -> Scores:
    diff = image - reference
    ssim_full = surf_ssim = None
    if moments is not None:
        smap = _ssim_map(moments, image, data_range)
        r = ssim_radius()
        ssim_full = float(smap[r:-r, r:-r].mean(dtype=np.float64))
        surf_ssim = float(np.mean(smap[inner])) if inner.any() else None
    full_psnr = psnr(float(np.mean(diff * diff)), data_range)
    n_surf = int(surface_mask.sum())
    if n_surf:
        d = diff[surface_mask]
        surf_psnr = psnr(float(np.mean(d * d)), data_range)
        max_err = float(np.max(np.abs(d)))
    else:
        surf_psnr, max_err = None, None      # undefined, written as null (never NaN)
    nerr = None
    if normal is not None and true_soa is not None:
        # kernels.angle_between on components: the same operations, without (n, 3) row reductions
        normal = np.asarray(normal)
        ang = np.degrees(angle_between_soa([normal[..., k][surface_mask] for k in range(3)], true_soa))
        nerr = {"mean": float(ang.mean()), "max": float(ang.max())}
    return Scores(psnr=full_psnr, ssim=ssim_full, psnr_surface=surf_psnr, ssim_surface=surf_ssim,
                  max_abs_error=max_err, normal_error_deg=nerr, surface_pixels=n_surf)
