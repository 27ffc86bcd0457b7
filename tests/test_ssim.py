"""SSIM in NumPy against scikit-image and scipy called directly (the independent references).

``meshshade.metrics.scores`` computes scikit-image's SSIM without importing it: scipy's
Gaussian filter tap for tap, the reference's moments once for every mode. These tests hold
every piece to the library it replaces: equal to the last bit where the arithmetic is the
same (and in any case to 1e-12), on images that are not square (so a swapped x and y shows).
"""

import numpy as np
import pytest
from scipy.ndimage import binary_erosion, gaussian_filter as scipy_gaussian
from skimage.metrics import structural_similarity as skimage_ssim

from meshshade.errors import InputError
from meshshade.metrics.scores import (SSIM_WEIGHTS, erode_diamond, erode_square, gaussian_filter, score, score_modes, ssim_radius,
                                      structural_similarity)

SHAPES = [(11, 11), (12, 40), (32, 48), (97, 33), (160, 200)]


def _pair(shape, seed):
    rng = np.random.default_rng(seed)
    ref = rng.uniform(0.0, 1.0, shape)
    # a smooth part, a zero background and noise: what shaded images look like
    ref[: shape[0] // 3] = 0.0
    img = np.clip(ref + rng.normal(0.0, 0.05, shape), 0.0, 1.0)
    return ref, img


def test_the_window_is_scipys_gaussian_kernel():
    # scipy's own weights: its filter of a unit impulse, read back along one axis
    impulse = np.zeros(21)
    impulse[10] = 1.0
    want = scipy_gaussian(impulse, 1.5, mode="reflect", truncate=3.5)[5:16]
    assert ssim_radius() == 5 and len(SSIM_WEIGHTS) == 11
    np.testing.assert_allclose(SSIM_WEIGHTS, want, rtol=0, atol=1e-17)
    assert SSIM_WEIGHTS.sum() == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_array_equal(SSIM_WEIGHTS, SSIM_WEIGHTS[::-1])


@pytest.mark.parametrize("shape", SHAPES)
def test_gaussian_filter_equals_scipy_bit_for_bit(shape):
    ref, img = _pair(shape, 1)
    for x in (ref, img, ref * img):
        want = scipy_gaussian(x, 1.5, mode="reflect", truncate=3.5)
        got = gaussian_filter(x)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
        assert np.array_equal(got, want)
    # a stack filters each image on its own
    stack = gaussian_filter(np.stack([ref, img]))
    assert np.array_equal(stack[1], scipy_gaussian(img, 1.5, mode="reflect", truncate=3.5))


@pytest.mark.parametrize("shape", SHAPES)
def test_structural_similarity_equals_skimage(shape):
    ref, img = _pair(shape, 2)
    want, want_map = skimage_ssim(ref, img, data_range=1.0, gaussian_weights=True, sigma=1.5,
                                  use_sample_covariance=False, full=True)
    got, got_map = structural_similarity(img, ref, data_range=1.0)
    assert abs(got - want) <= 1e-12
    np.testing.assert_allclose(got_map, want_map, rtol=0, atol=1e-12)
    assert got == want and np.array_equal(got_map, want_map)    # the same arithmetic, the same doubles


def test_structural_similarity_of_identical_images_is_one():
    ref, _ = _pair((40, 48), 3)
    value, smap = structural_similarity(ref, ref, data_range=1.0)
    assert value == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(smap, 1.0, atol=1e-12)


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("radius", [0, 1, 3, 6])
def test_erode_diamond_equals_scipy(shape, radius):
    rng = np.random.default_rng(10 + radius)
    mask = rng.uniform(size=shape) < 0.97
    for m in (mask, np.ones(shape, bool), np.zeros(shape, bool)):
        np.testing.assert_array_equal(erode_diamond(m, radius),
                                      binary_erosion(m, iterations=radius, border_value=0) if radius else m)


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("radius", [0, 1, 5])
def test_erode_square_equals_scipy(shape, radius):
    rng = np.random.default_rng(radius)
    mask = rng.uniform(size=shape) < 0.95
    mask[2:-2, 3:-3] |= rng.uniform(size=(shape[0] - 4, shape[1] - 6)) < 0.9
    want = binary_erosion(mask, structure=np.ones((2 * radius + 1,) * 2, bool), border_value=0)
    np.testing.assert_array_equal(erode_square(mask, radius), want)
    full = np.ones(shape, bool)           # outside the image counts as outside the mask
    np.testing.assert_array_equal(erode_square(full, radius),
                                  binary_erosion(full, structure=np.ones((2 * radius + 1,) * 2, bool),
                                                 border_value=0))


def _modes(shape=(48, 64), seed=4):
    ref, _ = _pair(shape, seed)
    rng = np.random.default_rng(seed)
    images = {f"m{k}": np.clip(ref + rng.normal(0.0, 0.01 * (k + 1), shape), 0.0, 1.0) for k in range(5)}
    mask = np.zeros(shape, bool)
    mask[8:40, 6:58] = True
    true_n = rng.normal(size=shape + (3,))
    true_n /= np.linalg.norm(true_n, axis=-1, keepdims=True)
    normals = {}
    for k, name in enumerate(images):
        n = true_n + rng.normal(0.0, 0.01 * (k + 1), true_n.shape)
        normals[name] = n / np.linalg.norm(n, axis=-1, keepdims=True) if k % 2 == 0 else None
    return images, ref, mask, normals, true_n


def test_every_mode_scores_as_skimage_and_its_own_score_do():
    images, ref, mask, normals, true_n = _modes()
    inner = binary_erosion(mask, structure=np.ones((11, 11), bool), border_value=0)
    out = score_modes(images, ref, mask, data_range=1.0, normals=normals, true_normal=true_n)
    assert list(out) == list(images)
    for name, img in images.items():
        want, want_map = skimage_ssim(ref, img, data_range=1.0, gaussian_weights=True, sigma=1.5,
                                      use_sample_covariance=False, full=True)
        sc = out[name]
        assert abs(sc.ssim - want) <= 1e-12
        assert abs(sc.ssim_surface - want_map[inner].mean()) <= 1e-12
        alone = score(img, ref, mask, data_range=1.0, normal=normals[name], true_normal=true_n)
        assert sc == alone
        if normals[name] is None:
            assert sc.normal_error_deg is None
        else:
            # the angle by its own definition, acos of the dot product (good to ~1e-8 rad here)
            dots = np.clip(np.sum(normals[name][mask] * true_n[mask], axis=-1), -1.0, 1.0)
            ang = np.degrees(np.arccos(dots))
            assert sc.normal_error_deg["mean"] == pytest.approx(ang.mean(), abs=1e-6)
            assert sc.normal_error_deg["max"] == pytest.approx(ang.max(), abs=1e-6)


@pytest.mark.parametrize("threads", [2, 3, 8])
def test_scores_do_not_depend_on_the_thread_count(threads):
    images, ref, mask, normals, true_n = _modes(seed=5)
    one = score_modes(images, ref, mask, data_range=1.0, normals=normals, true_normal=true_n, threads=1)
    many = score_modes(images, ref, mask, data_range=1.0, normals=normals, true_normal=true_n, threads=threads)
    assert list(many) == list(one)
    for name in one:
        assert many[name].values() == one[name].values()


def test_without_ssim_or_below_the_window_ssim_is_none():
    images, ref, mask, _, _ = _modes()
    out = score_modes(images, ref, mask, data_range=1.0, ssim=False)
    assert all(sc.ssim is None and sc.ssim_surface is None for sc in out.values())
    small = score_modes({"a": ref[:10, :30]}, ref[:10, :30], mask[:10, :30], data_range=1.0)
    assert small["a"].ssim is None and small["a"].psnr is not None


def test_bad_inputs_name_their_parameter():
    images, ref, mask, _, _ = _modes()
    with pytest.raises(InputError, match=r"image: expected two \(H, W\) images of one shape") as e:
        score_modes({"a": ref[:, :-1]}, ref, mask, data_range=1.0)
    assert e.value.param == "image"
    with pytest.raises(InputError, match="threads: expected an integer >= 1") as e:
        score_modes(images, ref, mask, data_range=1.0, threads=0)
    assert e.value.param == "threads"
    with pytest.raises(InputError, match="SSIM needs at least 11 x 11 pixels"):
        structural_similarity(ref[:10, :20], ref[:10, :20], data_range=1.0)
