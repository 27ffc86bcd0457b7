"""Error by region of the surface: the interior, the terminator band and the silhouette band.

* *terminator band*: surface pixels where the true surface has |N.L| < 0.1, where clipping
  at the shadow boundary makes Gouraud kink;
* *silhouette band*: surface pixels within 3 pixels (4-connected steps) of a pixel off the
  surface or off the image, where every mode's error is O(h);
* *interior*: the rest of the surface mask.

Like every score here, these see only images and masks; they know no renderer.
"""

from __future__ import annotations

import math

import numpy as np

from .scores import erode_diamond, psnr

__all__ = ["REGIONS", "TERMINATOR_BAND", "SILHOUETTE_PX", "region_masks", "region_rms"]

#: the regions, in the order the report shows them
REGIONS = ("interior", "terminator", "silhouette")
#: the terminator band: |N.L| below this on the true surface
TERMINATOR_BAND = 0.1
#: the silhouette band's width in pixels
SILHOUETTE_PX = 3


def region_masks(surface_mask: np.ndarray, true_normal: np.ndarray, light) -> dict:
    """The three regions of a surface mask.

    Parameters
    ----------
    surface_mask : (H, W) bool, pixels covered by both the mesh and the true surface.
    true_normal : (H, W, 3) float64, the true surface's unit normal per pixel.
    light : (3,) unit direction toward the light.

    Returns
    -------
    dict region name -> (H, W) bool mask, for the names in ``REGIONS``.
    """
    mask = np.asarray(surface_mask, dtype=bool)
    ndl = np.abs(true_normal @ np.asarray(light))
    terminator = mask & (ndl < TERMINATOR_BAND)
    inner = erode_diamond(mask, SILHOUETTE_PX)
    return {"interior": inner & ~terminator, "terminator": terminator, "silhouette": mask & ~inner}


def region_rms(images: dict, reference: np.ndarray, surface_mask: np.ndarray, true_normal: np.ndarray,
               light) -> dict:
    """RMS error and PSNR of each image in each region (see ``region_masks``).

    Parameters
    ----------
    images : dict name -> (H, W) float64 linear intensity.
    reference : (H, W) float64, the reference image.
    surface_mask, true_normal, light : as for ``region_masks``.

    Returns
    -------
    dict name -> {region: {"rms", "psnr" (dB, inf for no error), "pixels"}}; a region with
    no pixels is left out.
    """
    masks = region_masks(surface_mask, true_normal, light)
    out = {}
    for name, image in images.items():
        err = image - reference
        row = {}
        for region in REGIONS:
            rm = masks[region]
            if rm.any():
                mse = float(np.mean(err[rm] ** 2))
                row[region] = {"rms": math.sqrt(mse), "psnr": psnr(mse, data_range=1.0),
                               "pixels": int(rm.sum())}
        out[name] = row
    return out
