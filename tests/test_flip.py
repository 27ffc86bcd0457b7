"""NVIDIA FLIP as a score (issue 20, part 1), checked against FLIP's own command-line tool and
against facts independent of our code.

* identical images give 0, over the full frame and over the surface;
* ``flip``, the tool the package installs, run on the reference PNG and a mode's PNG that
  meshshade wrote, prints the mean meshshade recorded (to its 6 decimals), at our default
  pixels per degree without ``-ppd`` (ours is the package's default) and at a given one;
* ``flip_surface`` is the mean of the returned map over exactly the surface mask eroded by
  FLIP's filter radius, computed here from FLIP's published filter constants and a scipy
  erosion; a difference confined to outside the surface mask never reaches it, while a
  thinner erosion lets it in;
* the FLIP map PNG is FLIP's own magma picture of the map;
* the plan has a ``flip`` stage only when FLIP is asked for; a sweep row carries FLIP by
  default and not with ``--no-flip``;
* FLIP's OpenMP threads are bounded by the frame's thread budget, and a sweep's forked workers
  (FLIP on one thread each) finish even after the parent process ran FLIP on several threads;
* a bad ``--ppd`` (<= 0, nan, inf, without FLIP) is an ``InputError`` naming ppd; exit 2 on the
  command line.
"""

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.ndimage import binary_erosion

from meshshade.errors import InputError
from meshshade.metrics.flip import flip, flip_images, flip_inputs, flip_radius, magma
from meshshade.pipeline.plan import plan
from meshshade.pipeline.render import render
from meshshade.request import DEFAULT_PPD, RenderRequest
from meshshade.studies.sweeps import SweepSpec, sweep
from meshshade_cli.main import main

#: the FLIP tool installed beside this Python (the package's console script)
FLIP_TOOL = Path(sys.executable).parent / "flip"
SIZE = (96, 80)                  # not square: a swapped x and y is caught


def _run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """``meshshade render --flip`` of a coarse sphere, its directory and metrics document."""
    out = tmp_path_factory.mktemp("flip")
    r = _run("render", "sphere", "--facets", "8", "--size", "x".join(map(str, SIZE)), "--modes", "flat,phong",
             "--flip", "--out", out)
    assert r.exit_code == 0, r.output
    return out, json.loads((out / "metrics.json").read_text()), r.stderr


@pytest.fixture(scope="module")
def result():
    return render(RenderRequest(shape="sphere", facets=8, size=SIZE, modes=("flat", "phong"), scores="psnr,flip"))


def _tool_mean(ref: Path, test: Path, *extra) -> float:
    out = subprocess.run([str(FLIP_TOOL), "-r", str(ref), "-t", str(test), "-nerm", "-v", "1", *map(str, extra)],
                         capture_output=True, text=True, timeout=120, cwd=ref.parent)
    assert out.returncode == 0, out.stdout + out.stderr
    return float(re.search(r"Mean:\s*([0-9.eE+-]+)", out.stdout).group(1))


# ---------------------------------------------------------------- against FLIP itself


def test_identical_images_give_zero(result):
    ref = result.reference.image
    for dr in ("LDR", "HDR"):
        fs = flip(ref, ref, result.surface_mask, dynamic_range=dr, ppd=DEFAULT_PPD)
        assert fs.mean == 0.0 and fs.surface == 0.0 and not fs.error_map.any(), fs


@pytest.mark.skipif(not FLIP_TOOL.exists(), reason="the flip tool is installed beside sys.executable")
@pytest.mark.parametrize("mode", ["flat", "phong"])
def test_the_flip_tool_on_the_written_pngs_gives_our_mean(rendered, mode):
    out, doc, _ = rendered
    ours = doc["modes"][mode]["flip"]
    assert doc["flip"]["ppd"] == DEFAULT_PPD and doc["flip"]["dynamic_range"] == {"flip": "LDR"}
    # without -ppd: the tool's default viewing condition is our default
    assert _tool_mean(out / "reference.png", out / f"{mode}.png") == pytest.approx(ours, abs=1e-6)
    assert _tool_mean(out / "reference.png", out / f"{mode}.png", "-ppd", doc["flip"]["ppd"]) == \
        pytest.approx(ours, abs=1e-6)
    assert ours > 0.01


@pytest.mark.skipif(not FLIP_TOOL.exists(), reason="the flip tool is installed beside sys.executable")
def test_the_flip_tool_agrees_at_another_ppd(tmp_path):
    r = _run("render", "sphere", "--facets", "6", "--size", "72x64", "--modes", "gouraud", "--flip", "--ppd", "30",
             "--out", tmp_path)
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["flip"]["ppd"] == 30.0 and doc["flip"]["surface_erosion_px"] == flip_radius(30)
    assert _tool_mean(tmp_path / "reference.png", tmp_path / "gouraud.png", "-ppd", "30") == \
        pytest.approx(doc["modes"]["gouraud"]["flip"], abs=1e-6)


def test_ldr_inputs_are_the_pngs_as_flip_reads_them(rendered, result):
    import flip_evaluator

    out, _, _ = rendered
    for name, image in (("reference", result.reference.image), ("phong", result.modes["phong"].image)):
        read = flip_evaluator.load(str(out / f"{name}.png"))
        assert read.shape == (*image.shape, 3)
        np.testing.assert_array_equal(flip_inputs(image, "LDR"), read)


def test_the_flip_png_is_flips_own_magma_picture(rendered, result):
    import flip_evaluator
    from PIL import Image

    out, doc, _ = rendered
    fs = result.scores["phong"].flip[0]
    ref, test = flip_inputs(result.reference.image, "LDR"), flip_inputs(result.modes["phong"].image, "LDR")
    theirs, mean, _ = flip_evaluator.evaluate(ref, test, "LDR", inputsRGB=True, applyMagma=True,
                                              computeMeanError=True, parameters={"ppd": DEFAULT_PPD})
    assert mean == fs.mean
    np.testing.assert_array_equal(magma(fs.error_map), np.round(theirs * 255).astype(np.uint8))
    png = np.asarray(Image.open(out / doc["modes"]["phong"]["flip_image"]).convert("RGB"))
    np.testing.assert_array_equal(png, magma(fs.error_map))
    assert {"flip_flat.png", "flip_phong.png"} <= set(doc["files"])


# ---------------------------------------------------------------- the surface variant


def _radius_by_hand(ppd):
    # FLIP's filters (Andersson et al. 2020, Sec. 3.1-3.2; FLIP.h): the CSF kernel's radius from
    # the widest Gaussian (b = 0.04), the feature detectors' from sigma = 0.082 deg / 2
    spatial = math.ceil(3 * math.sqrt(0.04 / (2 * math.pi ** 2)) * ppd)
    feature = math.ceil(3 * 0.5 * 0.082 * ppd)
    return max(spatial, feature)


@pytest.mark.parametrize("ppd", [DEFAULT_PPD, 30.0, 45.5, 120.0])
def test_flip_surface_averages_exactly_the_eroded_mask(result, ppd):
    r = _radius_by_hand(ppd)
    assert flip_radius(ppd) == r
    mask = result.surface_mask
    fs = flip(result.modes["phong"].image, result.reference.image, mask, ppd=ppd)
    inner = binary_erosion(mask, structure=np.ones((2 * r + 1, 2 * r + 1), bool), border_value=0)
    assert inner.any() and fs.surface_pixels == inner.sum()
    assert fs.surface == np.mean(fs.error_map[inner], dtype=np.float64)
    assert fs.mean == pytest.approx(float(fs.error_map.mean(dtype=np.float64)), abs=1e-7)   # FLIP's own mean
    assert fs.radius == r


def test_the_default_radius_is_ten_pixels():
    assert flip_radius(DEFAULT_PPD) == 10


def test_a_difference_outside_the_surface_never_reaches_flip_surface(result):
    ref, mask = result.reference.image, result.surface_mask
    test = ref.copy()
    test[~mask] = np.where(ref[~mask] > 0.5, 0.0, 1.0)           # the silhouette band and the background
    for dr in ("LDR", "HDR"):
        fs = flip(test, ref, mask, dynamic_range=dr, ppd=DEFAULT_PPD)
        assert fs.mean > 0.01 and fs.surface == 0.0, fs
    # eroded by less than FLIP's reach, the difference shows
    thin = binary_erosion(mask, structure=np.ones((3, 3), bool), border_value=0)
    assert fs.error_map[thin].max() > 0


def test_an_empty_eroded_mask_gives_none():
    img = np.full((30, 40), 0.4)
    mask = np.zeros((30, 40), bool)
    mask[5:25, 5:25] = True                                      # 20 px across: nothing left after 10
    fs = flip(img, img * 0.9, mask, ppd=DEFAULT_PPD)
    assert fs.surface is None and fs.surface_pixels == 0 and fs.mean > 0


# ---------------------------------------------------------------- the render, its plan and files


def test_the_plan_has_flip_only_when_asked():
    names = [s.name for s in plan(RenderRequest())]
    assert "flip" not in names and names[-1] == "scores"
    for scores in ("psnr,flip", "psnr,ssim,flip-hdr"):
        stages = plan(RenderRequest(scores=scores))
        assert [s.name for s in stages][-2:] == ["scores", "flip"]
        assert f"{DEFAULT_PPD:.4g} ppd" in stages[-1].reason and "eroded by 10 px" in stages[-1].reason
    r = _run("render", "sphere", "--explain")
    assert not re.search(r"^flip\b", r.stdout, re.M)
    r = _run("render", "sphere", "--flip", "--explain")
    assert re.search(r"^flip +NVIDIA FLIP", r.stdout, re.M) and "FLIP maps" in r.stdout


def test_flip_is_timed_and_recorded(rendered):
    _, doc, stderr = rendered
    assert doc["plan"][-2:] == ["flip", "write"] and doc["time_s"]["flip"] > 0
    assert doc["scores"] == ["psnr", "ssim", "flip"]
    for m in ("flat", "phong"):
        entry = doc["modes"][m]
        assert 0 < entry["flip"] < 1 and "flip_surface" in entry and "flip_hdr" not in entry
    # the printed table has the FLIP columns
    head = next(ln for ln in stderr.splitlines() if ln.startswith("mode "))
    assert "FLIP" in head and "FLIP surf" in head and "HDR" not in head


def test_without_flip_no_map_no_key_no_column(tmp_path):
    r = _run("render", "sphere", "--facets", "8", "--size", "32", "--modes", "flat", "--out", tmp_path)
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["flip"] is None and "flip" not in doc["modes"]["flat"] and "flip" not in doc["plan"]
    assert not list(tmp_path.glob("flip_*.png"))
    assert "FLIP" not in r.stderr


def test_hdr_is_recorded_as_such_in_its_own_keys(tmp_path):
    r = _run("render", "sphere", "--facets", "8", "--size", "64x48", "--modes", "phong", "--flip", "--flip-hdr",
             "--out", tmp_path)
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["flip"]["dynamic_range"] == {"flip": "LDR", "flip_hdr": "HDR"}
    e = doc["modes"]["phong"]
    assert e["flip_hdr"] > 0 and e["flip_hdr"] != e["flip"] and "flip_hdr_surface" in e
    assert (tmp_path / e["flip_hdr_image"]).is_file() and e["flip_hdr_image"] == "flip_hdr_phong.png"
    assert "FLIP HDR" in r.stderr


def test_scores_without_ssim_skip_it(result):
    res = render(RenderRequest(shape="sphere", facets=8, size=SIZE, modes=("phong",), scores="psnr"))
    assert res.scores["phong"].ssim is None and res.scores["phong"].psnr_surface is not None
    assert res.scores["phong"].psnr == result.scores["phong"].psnr


# ---------------------------------------------------------------- threads


def test_flip_runs_within_the_thread_budget(monkeypatch, result):
    import flip_evaluator
    from threadpoolctl import threadpool_info

    seen = []
    real = flip_evaluator.evaluate

    def spy(*args, **kwargs):
        seen.append([i["num_threads"] for i in threadpool_info() if "flip_evaluator" in i["filepath"]])
        return real(*args, **kwargs)

    monkeypatch.setattr(flip_evaluator, "evaluate", spy)
    images = {m: r.image for m, r in result.modes.items()}
    flip_images(images, result.reference.image, result.surface_mask, dynamic_ranges=("LDR",), ppd=DEFAULT_PPD,
                threads=1)
    assert seen == [[1], [1]]                # threadpoolctl sees FLIP's own OpenMP runtime, limited to 1


def test_images_with_the_same_flip_inputs_are_evaluated_once(monkeypatch, result):
    import flip_evaluator

    calls = []
    real = flip_evaluator.evaluate

    def spy(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(flip_evaluator, "evaluate", spy)
    phong = result.modes["phong"].image
    # an ulp apart: the same 8-bit values, so the same LDR inputs (the HDR inputs differ in float32)
    nudged = np.nextafter(phong, 2.0)
    nudged[phong == 0] = 0.0
    images = {"phong": phong, "copy": phong.copy(), "nudged": nudged, "flat": result.modes["flat"].image}
    got = flip_images(images, result.reference.image, result.surface_mask, dynamic_ranges=("LDR",), ppd=DEFAULT_PPD,
                      threads=1)
    assert len(calls) == 2                    # phong (and its two equals) and flat
    # each score is FLIP's own for that pair of inputs
    for name, image in images.items():
        emap, mean, _ = real(flip_inputs(result.reference.image, "LDR"), flip_inputs(image, "LDR"), "LDR",
                             applyMagma=False, computeMeanError=True, parameters={"ppd": DEFAULT_PPD})
        assert got[name][0].mean == mean
        assert np.array_equal(got[name][0].error_map, emap[:, :, 0])


def test_forked_sweep_workers_finish_after_the_parent_ran_flip(tmp_path):
    # a child forked after its parent ran FLIP's OpenMP threads hangs in its first parallel region
    # unless it runs on one thread: the sweep's workers do
    code = (
        "from meshshade.pipeline.render import render\n"
        "from meshshade.request import RenderRequest\n"
        "from meshshade.studies.sweeps import SweepSpec, sweep\n"
        "render(RenderRequest(size=(128, 128), modes=('phong',), scores='psnr,flip', max_threads=2))\n"
        f"rows = sweep(SweepSpec(shape='sphere', facets=(4, 8, 16), modes=('flat',), sizes=((64, 64),), repeats=1),"
        f" {str(tmp_path)!r}, jobs=2, progress=False)\n"
        "print(len(rows), all(r.flip is not None for r in rows))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["3", "True"]


# ---------------------------------------------------------------- sweeps


def test_a_sweep_row_carries_flip_by_default_and_not_without(tmp_path):
    base = dict(shape="sphere", facets=(8,), modes=("phong",), sizes=((64, 48),), repeats=1)
    rows = sweep(SweepSpec(**base), tmp_path / "on", jobs=1, progress=False)
    assert [r.flip is not None and r.flip > 0 for r in rows] == [True]
    assert rows[0].ppd == DEFAULT_PPD and rows[0].flip_hdr is None
    spec = SweepSpec(**base, scores=("psnr", "ssim"))
    rows = sweep(spec, tmp_path / "off", jobs=1, progress=False)
    assert rows[0].flip is None and rows[0].flip_surface is None and rows[0].ppd is None
    assert rows[0].psnr_surface is not None


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize("ppd", [0, -1.0, float("nan"), float("inf"), "67", True])
def test_a_bad_ppd_is_refused_naming_ppd(ppd):
    with pytest.raises(InputError, match="ppd must be a positive number of pixels per degree") as exc:
        RenderRequest(scores="psnr,flip", ppd=ppd)
    assert exc.value.param == "ppd"
    with pytest.raises(InputError) as exc:
        SweepSpec(shape="sphere", facets=(4,), ppd=ppd)
    assert exc.value.param == "ppd"


def test_ppd_without_flip_is_refused():
    with pytest.raises(InputError, match="have no FLIP") as exc:
        RenderRequest(ppd=40)
    assert exc.value.param == "ppd"


@pytest.mark.parametrize("value", ["0", "-2", "nan", "inf"])
def test_a_bad_ppd_on_the_command_line_exits_2(value, tmp_path):
    r = _run("render", "sphere", "--size", "16", "--flip", "--ppd", value, "--out", tmp_path)
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("meshshade: error: --ppd: ppd must be a positive"), r.stderr
    assert not (tmp_path / "metrics.json").exists()
    r = _run("sweep", "sphere", "--facets", "4", "--size", "16", "--ppd", value, "--out", tmp_path / "s")
    assert r.exit_code == 2 and r.stderr.startswith("meshshade: error: --ppd: "), r.stderr


@pytest.mark.parametrize("scores,message", [
    ("flip", "leaves out psnr"), ("psnr,flp", "did you mean 'flip'"), ("yes", "is not a score")])
def test_a_bad_score_set_is_refused_naming_scores(scores, message):
    with pytest.raises(InputError, match=message) as exc:
        RenderRequest(scores=scores)
    assert exc.value.param == "scores"
