"""Shading modes: per-face invariants, Duff's identity, the scanline decomposition,
and the error ordering on the sphere."""

import math

import numpy as np
import pytest

from meshshade.request import RenderRequest
from meshshade.pipeline.render import render
from meshshade.shading.common import clip_at_zero
from meshshade.shading.registry import MODES, ShadeContext, resolve_modes
from meshshade.shading.slerp import scanline_parameters

SMALL = (48, 32)     # non-square, so a swapped x and y is caught


def _render(shape="sphere", facets=8, size=SMALL, **kw):
    kw.setdefault("scores", False)
    return render(RenderRequest(shape=shape, facets=facets, size=size, modes="all", **kw))


CASES = [("sphere", 8), ("sphere", 16), ("cylinder", 8), ("sine", 4), ("sine2", 4)]


@pytest.mark.parametrize("shape,facets", CASES)
def test_flat_is_constant_per_face(shape, facets):
    r = _render(shape, facets)
    g, vals = r.gbuffer, r.modes["flat"].values
    lo = np.full(len(g.faces), np.inf)
    hi = np.full(len(g.faces), -np.inf)
    np.minimum.at(lo, g.face, vals)
    np.maximum.at(hi, g.face, vals)
    drawn = np.isfinite(lo)
    assert drawn.any()
    assert np.all(hi[drawn] - lo[drawn] == 0.0)


@pytest.mark.parametrize("shape,facets", CASES)
@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_vertex_clipped_gouraud_stays_in_face_range(shape, facets, projection):
    r = _render(shape, facets, projection=projection)
    g = r.gbuffer
    vi = np.maximum(r.mesh.vertex_normals @ np.array(r.request.light), 0.0)
    corner = np.maximum(vi[g.corners] * g.face_sign[g.face], 0.0)   # (3, n); back faces are flipped
    vals = r.modes["gouraud"].values
    assert np.all(vals >= corner.min(axis=0) - 1e-15)
    assert np.all(vals <= corner.max(axis=0) + 1e-15)


def _lerp_length(r):
    g = r.gbuffer
    vn = np.asarray(r.mesh.vertex_normals)
    lerp = np.einsum("kn,knd->nd", g.weights, vn[g.corners])
    return np.linalg.norm(lerp, axis=1)


@pytest.mark.parametrize("shape,facets", CASES + [("sine", 2)])
@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_duff_identity_signed_gouraud(shape, facets, projection):
    """Duff (1979): I_Phong = I_G / s exactly, for the article's signed Gouraud, where I_G > 0."""
    r = _render(shape, facets, projection=projection)
    s = _lerp_length(r)
    ip, ig = r.modes["phong"].values, r.modes["gouraud-signed"].values
    pos = ig > 0
    assert pos.sum() > 10
    np.testing.assert_allclose(ip[pos], ig[pos] / s[pos], rtol=0, atol=1e-12)
    assert np.all(ip[~pos] == 0.0)                    # max(0, I_G / s) is 0 where I_G <= 0


@pytest.mark.parametrize("shape,facets", CASES)
def test_duff_bound_vertex_clipped_gouraud(shape, facets):
    """For vertex-clipped Gouraud, I_Phong * s <= I_G everywhere, with equality on faces
    that have no clipped vertex (docs/numerics.md). A low light makes some vertices clip."""
    r = _render(shape, facets, light=(-1.0, 0.2, 0.35))
    g = r.gbuffer
    s = _lerp_length(r)
    ip, ig = r.modes["phong"].values, r.modes["gouraud"].values
    assert np.all(ip * s <= ig + 1e-12)
    vl = (np.asarray(r.mesh.vertex_normals) @ np.array(r.request.light))[g.corners] * g.face_sign[g.face]
    unclipped = np.all(vl >= 0, axis=0)
    assert unclipped.sum() > 10 and (~unclipped).sum() > 0
    np.testing.assert_allclose((ip * s)[unclipped], ig[unclipped], rtol=0, atol=1e-12)


def test_scanline_decomposition_with_lerp_equals_barycentric():
    """Phong's lerp is linear, so lerping along the edges and then the span reproduces
    barycentric interpolation (docs/numerics.md); this checks the scanline parameters that
    slerp uses, in both projections."""
    for projection in ("orthographic", "perspective"):
        r = _render("sphere", 8, size=(64, 40), projection=projection)
        g = r.gbuffer
        vn = np.asarray(r.mesh.vertex_normals)
        ends, u, v, s = scanline_parameters(g)
        e1 = (1 - u)[:, None] * vn[ends[0]] + u[:, None] * vn[ends[1]]
        e2 = (1 - v)[:, None] * vn[ends[2]] + v[:, None] * vn[ends[3]]
        walk = (1 - s)[:, None] * e1 + s[:, None] * e2
        bary = np.einsum("kn,knd->nd", g.weights, vn[g.corners])
        np.testing.assert_allclose(walk, bary, atol=1e-9)


def test_slerp_steps_in_equal_angles_along_sine_rows():
    """On the extruded sine sheet every row is the article's 1D case: slerp between the
    two vertex normals of the facet, in equal angles of x."""
    from assets_gen import SineSheet

    surf = SineSheet()
    r = render(RenderRequest(shape="sine", facets=4, size=(64, 16), modes=("slerp",), scores=True,
                             height=2.0 * 16 / 64 * 1.1))
    g = r.gbuffer
    n = r.modes["slerp"].normal
    cam = r.camera
    w = cam.size[0]
    x_world = ((g.pixel % w) + 0.5) / w * cam.height * cam.aspect - cam.height * cam.aspect / 2
    lam = surf.wavelength
    x0 = -lam / 2
    k = np.floor((x_world - x0) / (lam / 4))
    xa = x0 + k * lam / 4
    t = (x_world - xa) / (lam / 4)
    na = surf.normal(np.stack([xa, 0 * xa, 0 * xa], 1))
    nb = surf.normal(np.stack([xa + lam / 4, 0 * xa, 0 * xa], 1))
    ang_a = np.arctan2(na[:, 0], na[:, 2])
    ang_b = np.arctan2(nb[:, 0], nb[:, 2])
    ang = np.arctan2(n[:, 0], n[:, 2])
    ok = (t > 1e-6) & (t < 1 - 1e-6)
    np.testing.assert_allclose(ang[ok], ((1 - t) * ang_a + t * ang_b)[ok], atol=1e-9)


def test_sphere_16_facets_psnr_ordering():
    r = render(RenderRequest(shape="sphere", facets=16, size=(256, 256), modes="all"))
    p = {m: r.scores[m].psnr_surface for m in r.modes}
    assert p["flat"] < p["gouraud"] < p["phong"]
    assert abs(p["slerp"] - p["phong"]) < 0.5


def test_only_requested_modes_are_shaded():
    r = render(RenderRequest(shape="sphere", facets=8, size=SMALL, modes=("flat",), scores=False))
    assert list(r.modes) == ["flat"]
    names = [s.name for s in r.plan]
    for absent in ("vertex-light", "weights", "edge-angles", "reference", "weights:perspective",
                   "interpolate:normal", "runs"):
        assert absent not in names
    assert "vertex-light" not in r.time_s and r.modes["flat"].normal is None
    # deferred: neither the per-pixel weights nor the runs were built, since no pass read them
    # (flat gathers one intensity per face for each covered pixel)
    assert "weights" not in vars(r.gbuffer) and "runs" not in vars(r.gbuffer)
    r = render(RenderRequest(shape="sphere", facets=8, size=SMALL, modes=("phong",), scores=False))
    assert "edge-angles" not in [s.name for s in r.plan] and "face-normals" not in [s.name for s in r.plan]
    assert "weights" not in vars(r.gbuffer)
    r = render(RenderRequest(shape="sphere", facets=8, size=SMALL, modes=("spherical",), scores=False))
    assert "weights" in [s.name for s in r.plan] and "weights" in vars(r.gbuffer)


def test_a_fresh_mesh_computes_edge_tables_only_for_the_faces_it_draws():
    from assets_gen import Sphere
    from meshshade.camera import frame_camera
    from meshshade.geometry.mesh import Mesh
    from meshshade.request import DEFAULT_LIGHT
    from meshshade.pipeline.frame import shade_mesh

    m = Sphere(1.0).tessellate(64)
    mesh = Mesh(np.asarray(m.vertices), np.asarray(m.faces), np.asarray(m.vertex_normals))
    out = shade_mesh(mesh, frame_camera(np.zeros(3), 1.0, (96, 96)), DEFAULT_LIGHT, ("slerp",))
    drawn = np.unique(out.gbuffer.runs.face)
    rows = mesh._edge_rows
    assert rows.n_done == drawn.size < len(mesh.faces) / 2      # culled: under half the faces
    assert np.array_equal(np.flatnonzero(rows.done), drawn)
    mesh.edge_tables                                            # asking for all fills the rest
    assert rows.complete and rows.done.all()


def test_registry_drives_mode_names():
    assert resolve_modes("all") == tuple(MODES)
    with pytest.raises(ValueError, match="unknown shading mode 'foo'; expected 'all' or any of flat"):
        resolve_modes("phong,foo")


def test_back_faces_of_open_sheet_are_flipped_toward_viewer():
    # view the sine sheet from below: every triangle is back-facing, and is lit as seen from -z
    r = render(RenderRequest(shape="sine", facets=8, size=SMALL, modes="all", eye=(0, 0, -5),
                             light=(0.3, 0.2, -1.0)))
    g = r.gbuffer
    assert np.all(g.face_sign[g.face] == -1)
    assert not r.diagnostics["back_face_culling"]
    assert r.scores["phong"].psnr_surface > 30


# Surface-mask PSNR (dB) of a UV sphere, poles on y, analytic normals, light (-1, 1, 1)/sqrt(3),
# at 256x256, measured by an independent slow renderer (docs/numerics.md, "Convergence").
INDEPENDENT_PSNR = {
    8: {"flat": 16.9, "gouraud": 22.2, "phong": 26.5, "slerp": 26.6},
    16: {"flat": 22.7, "gouraud": 31.4, "phong": 36.6, "slerp": 36.6},
    32: {"flat": 28.7, "gouraud": 40.8, "phong": 47.0, "slerp": 47.0},
}


@pytest.mark.parametrize("facets", sorted(INDEPENDENT_PSNR))
def test_sphere_psnr_matches_independent_renderer(facets):
    r = render(RenderRequest(shape="sphere", facets=facets, size=(256, 256),
                             modes=("flat", "gouraud", "phong", "slerp")))
    for mode, expect in INDEPENDENT_PSNR[facets].items():
        # the table is rounded to 0.1 dB
        assert abs(r.scores[mode].psnr_surface - expect) < 0.1, (mode, r.scores[mode].psnr_surface, expect)


# (sphere, 96) and (sine2, 40) have more faces than covered pixels, which switches the
# passes from per-face tables to per-pixel vertex gathers; (cylinder, 3) has vertex normals
# 120 degrees apart, so wide spans on the Gram-form fast path
@pytest.mark.parametrize("shape,facets", CASES + [("sine", 2), ("cylinder", 3), ("cylinder", 5), ("sphere", 96), ("sine2", 40)])
@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_fast_intensities_equal_the_explicit_vector_normals(shape, facets, projection):
    """Phong (Duff's identity with a per-run quadratic for |lerp|^2) and slerp (scalar run-length
    form) compute intensities without normals; the explicit per-pixel normals, computed
    independently by lerp/slerp of vectors, must light to the same values."""
    r = render(RenderRequest(shape=shape, facets=facets, size=(40, 56), modes=("flat", "gouraud", "phong", "slerp"),
                             projection=projection, light=(-1.0, 0.4, 0.6), eye=(1.0, 2.0, 4.0)))
    light = np.array(r.request.light)
    for m in ("flat", "phong", "slerp"):
        res = r.modes[m]
        np.testing.assert_allclose(res.values, np.maximum(res.normal @ light, 0), atol=1e-12, rtol=0)
    # and the Gouraud passes against corner intensities gathered here
    g = r.gbuffer
    d = (np.asarray(r.mesh.vertex_normals) @ light)[g.corners] * g.face_sign[g.face]
    np.testing.assert_allclose(r.modes["gouraud"].values, np.einsum("kn,kn->n", g.weights, np.maximum(d, 0)),
                               atol=1e-14, rtol=0)


@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_run_chunks_give_the_same_images(monkeypatch, projection):
    import meshshade.raster as raster

    req = RenderRequest(shape="sphere", facets=12, size=(64, 48), modes="all", scores=False,
                        projection=projection)
    monkeypatch.setattr(raster, "RUN_CHUNK", 1 << 30)     # one chunk
    whole = render(req)
    assert len(whole.gbuffer.runs.chunks) == 1
    monkeypatch.setattr(raster, "RUN_CHUNK", 97)          # many chunks of whole runs
    chunked = render(req)
    assert len(chunked.gbuffer.runs.chunks) > 10
    monkeypatch.setattr(raster, "RUN_CHUNK", 1 << 30)     # many chunks by the run budget
    monkeypatch.setattr(raster, "RUN_CHUNK_RUNS", 7)
    by_runs = render(req)
    chunks = by_runs.gbuffer.runs.chunks
    assert len(chunks) > 10 and all(c.b - c.a <= 7 for c in chunks)
    for m in whole.modes:
        np.testing.assert_allclose(chunked.modes[m].values, whole.modes[m].values, atol=1e-15, rtol=0)
        np.testing.assert_allclose(by_runs.modes[m].values, whole.modes[m].values, atol=1e-15, rtol=0)


@pytest.mark.parametrize("shape,projection,eye", [("sphere", "orthographic", (1.0, 2.0, 4.0)),
                                                  ("sphere", "perspective", (1.0, 2.0, 4.0)),
                                                  ("sine2", "orthographic", (0.3, 4.0, 0.5))])
def test_one_pixel_runs_give_the_same_images(monkeypatch, shape, projection, eye):
    """Every pixel its own run (as fine meshes at low resolution get) against maximal runs:
    the passes' unit-chunk shortcuts (no step along a run, no expansion) must not change
    the image beyond rounding. The double sine sheet is drawn two-sided and seen from
    this eye partly from behind, so back faces flip."""
    import meshshade.raster as raster

    req = RenderRequest(shape=shape, facets=12, size=(64, 48), modes="all", scores=False,
                        projection=projection, light=(-1.0, 0.4, 0.6), eye=eye)
    maximal = render(req)
    g = maximal.gbuffer
    assert not g.runs.unit
    assert shape != "sine2" or 0 < int((g.face_sign[g.face] < 0).sum()) < g.pixel.size
    monkeypatch.setattr(raster, "_UNIT_RUNS", 1e9)
    unit = render(req)
    runs = unit.gbuffer.runs
    assert runs.unit and runs.face.size == runs.n and all(c.unit for c in runs.chunks)
    for m in maximal.modes:
        np.testing.assert_allclose(unit.modes[m].values, maximal.modes[m].values, atol=1e-13, rtol=0)


def test_repeat_and_gather_expansions_give_identical_images(monkeypatch):
    import meshshade.raster as raster

    req = RenderRequest(shape="sphere", facets=24, size=(64, 48), modes="all", scores=False)
    monkeypatch.setattr(raster, "_LONG_RUNS", 1)           # per-run values by np.repeat
    by_repeat = render(req)
    monkeypatch.setattr(raster, "_LONG_RUNS", 1 << 30)     # by a gather per pixel
    by_gather = render(req)
    for m in by_repeat.modes:
        np.testing.assert_array_equal(by_gather.modes[m].values, by_repeat.modes[m].values)


def test_scanline_slerp_depends_on_screen_orientation_and_phong_does_not():
    """Rolling the camera by 90 degrees maps the pixel grid onto itself, so every surface
    point is sampled again at the same barycentric weights. Phong's normal depends only on
    those weights; the scanline slerp also depends on which edges a scanline crosses, and
    changes by ~1e-2 rad for vertex normals ~1 rad apart (docs/numerics.md)."""
    from scipy.spatial import cKDTree

    from meshshade.camera import Camera
    from meshshade.kernels import angle_between
    from meshshade.geometry.mesh import Mesh
    from meshshade.pipeline.frame import shade_mesh

    v = np.array([[-1, -1, 0], [1, -1, 0], [0, 1, 0.0]])
    n = np.array([[np.sin(-0.5), 0, np.cos(0.5)], [np.sin(0.5), 0, np.cos(0.5)], [0, np.sin(0.6), np.cos(0.6)]])
    mesh = Mesh(v, np.array([[0, 1, 2]]), n)

    def run(up):
        cam = Camera("orthographic", eye=(0, 0, 5), target=(0, 0, 0), up=up, size=(200, 200), height=3.0,
                     near=0.0, far=10.0)
        out = shade_mesh(mesh, cam, (0, 0, 1), ("phong", "slerp"), may_cull=False, want_normals=True)
        return out.gbuffer.weights.T, out.modes["phong"].normal, out.modes["slerp"].normal

    wa, pa, sa = run((0, 1, 0))
    wb, pb, sb = run((1, 0, 0))
    d, idx = cKDTree(wb).query(wa)
    same = d < 1e-12
    assert same.sum() > 5000
    assert angle_between(pa[same], pb[idx[same]]).max() < 1e-12
    assert angle_between(sa[same], sb[idx[same]]).max() > 5e-3


def test_spherical_average_is_stationary_for_widely_spread_normals():
    # the Buss-Fillmore average is where sum_k w_k log_q(n_k) = 0 (its defining condition, not
    # the iteration); three normals up to ~3 rad apart converge slowly (a fixed 12 steps left
    # pixels 0.65 rad off), so each pixel is iterated until it stops moving
    from meshshade.shading.spherical import spherical_average

    rng = np.random.default_rng(3)
    n = 4000
    base = rng.normal(size=(n, 3))
    base /= np.linalg.norm(base, axis=1, keepdims=True)
    normals = base + 1.5 * rng.normal(size=(3, n, 3)) / np.sqrt(3)
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    weights = rng.dirichlet([1, 1, 1], size=n).T
    q, short, unconverged = spherical_average(normals, weights, base)
    assert not short.any() and not unconverged.any()
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    residual = np.zeros((n, 3))
    for k in range(3):                          # log_q(n_k), written out with arccos
        d = np.clip(np.sum(normals[k] * q, axis=1), -1.0, 1.0)
        perp = normals[k] - d[:, None] * q
        length = np.linalg.norm(perp, axis=1)
        residual += (weights[k] * np.arccos(d) / np.where(length > 0, length, 1.0))[:, None] * perp
    spread = np.max([np.arccos(np.clip(np.sum(normals[i] * normals[j], axis=1), -1, 1))
                     for i, j in ((0, 1), (0, 2), (1, 2))], axis=0)
    assert (spread > 2.5).sum() > 200
    assert np.linalg.norm(residual, axis=1).max() < 1e-9
    # with a cap too low to get there, the slow pixels are counted, not passed off as converged
    _, _, early = spherical_average(normals, weights, base, max_iterations=12)
    assert 0 < early.sum() < n


def test_spherical_average_is_slerp_on_edges_and_orientation_free():
    from meshshade.kernels import slerp
    from meshshade.shading.spherical import spherical_average

    rng = np.random.default_rng(4)
    p = rng.normal(size=(50, 3))
    r = rng.normal(size=(50, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    t = rng.uniform(0, 1, 50)
    keep = np.linalg.norm(p + r, axis=1) > 0.3                    # away from antipodal pairs
    normals = np.stack([p, r, np.tile([0.0, 0, 1], (50, 1))])
    weights = np.stack([1 - t, t, np.zeros(50)])
    q, _, _ = spherical_average(normals, weights, p)
    expect, _ = slerp(p, r, t, p)
    np.testing.assert_allclose(q[keep], expect[keep], atol=1e-12)
    # the same 90-degree camera roll that moves the scanline slerp leaves it unchanged
    from scipy.spatial import cKDTree

    from meshshade.camera import Camera
    from meshshade.kernels import angle_between
    from meshshade.geometry.mesh import Mesh
    from meshshade.pipeline.frame import shade_mesh

    v = np.array([[-1, -1, 0], [1, -1, 0], [0, 1, 0.0]])
    nv = np.array([[np.sin(-0.5), 0, np.cos(0.5)], [np.sin(0.5), 0, np.cos(0.5)], [0, np.sin(0.6), np.cos(0.6)]])
    mesh = Mesh(v, np.array([[0, 1, 2]]), nv)
    outs = []
    for up in ((0, 1, 0), (1, 0, 0)):
        cam = Camera("orthographic", eye=(0, 0, 5), target=(0, 0, 0), up=up, size=(120, 120), height=3.0,
                     near=0.0, far=10.0)
        o = shade_mesh(mesh, cam, (0, 0, 1), ("spherical",), may_cull=False, want_normals=True)
        outs.append((o.gbuffer.weights.T, o.modes["spherical"].normal))
    d, idx = cKDTree(outs[1][0]).query(outs[0][0])
    same = d < 1e-12
    assert same.sum() > 1000
    assert angle_between(outs[0][1][same], outs[1][1][idx[same]]).max() < 1e-12


def test_spherical_mode_scores_like_slerp_on_the_sphere():
    r = render(RenderRequest(shape="sphere", facets=16, size=(128, 128), modes=("slerp", "spherical")))
    assert abs(r.scores["spherical"].psnr_surface - r.scores["slerp"].psnr_surface) < 0.5
    assert np.all(np.isfinite(r.modes["spherical"].image))


def _ld_slerp(p, r, t):
    """slerp of unit vectors in long double (80-bit on x86-64), by Kahan's angle."""
    d, s = np.sqrt(np.sum((p - r) ** 2)), np.sqrt(np.sum((p + r) ** 2))
    th = 2 * np.arctan2(d, s)
    q = p if th == 0 else (np.sin((1 - t) * th) * p + np.sin(t * th) * r) / np.sin(th)
    return q / np.sqrt(np.sum(q * q))


def _ld_scanline_slerp(xy, n, px, py):
    """An independent scanline slerp at one pixel centre, in long double: along the long edge
    T->B and the short edge the row crosses, then along the span (the article's walk)."""
    ld = np.longdouble
    xy, n = xy.astype(ld), n.astype(ld)
    T, M, B = np.argsort(xy[:, 1], kind="stable")
    A, C = (T, M) if py < xy[M, 1] else (M, B)
    u = (ld(py) - xy[T, 1]) / (xy[B, 1] - xy[T, 1])
    v = (ld(py) - xy[A, 1]) / (xy[C, 1] - xy[A, 1])
    xl = xy[T, 0] + u * (xy[B, 0] - xy[T, 0])
    xs = xy[A, 0] + v * (xy[C, 0] - xy[A, 0])
    return _ld_slerp(_ld_slerp(n[T], n[B], u), _ld_slerp(n[A], n[C], v), (ld(px) - xl) / (xs - xl))


@pytest.mark.parametrize("delta", [0.5, 0.25, 0.1, 1e-2, 1e-3, 2e-4, 1.01e-4])
def test_slerp_near_antiparallel_normals_matches_a_long_double_walk(delta):
    """Vertex normals pi - delta apart (a fuzzing find: the Gram form of the span angle squares
    the edge slerp's coefficients, of size 1 / delta, and lost 1.5e-10 at delta = 1e-3 while
    such edges stayed on the fast path). Against an 80-bit scanline walk the error may grow
    like 1e-16 / delta (the slerp's own conditioning there), and fast and explicit agree."""
    from meshshade.camera import Camera
    from meshshade.geometry.mesh import Mesh
    from meshshade.pipeline.frame import shade_mesh

    w = h = 16
    cam = Camera("orthographic", eye=(0, 0, 5), target=(0, 0, 0), up=(0, 1, 0), size=(w, h),
                 height=float(h), near=0.0, far=10.0)
    xy = np.array([[1.0, 1.0], [4.0, 15.0], [15.0, 3.0]])          # raster corners
    verts = np.column_stack([xy[:, 0] - w / 2, h / 2 - xy[:, 1], np.zeros(3)])
    light = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    n0, theta = np.array([0.0, 0.6, 0.8]), np.pi - delta
    n1 = np.cos(theta) * n0 + np.sin(theta) * np.array([1.0, 0.0, 0.0])
    mesh = Mesh(verts, np.array([[0, 1, 2]]), np.stack([n0, n1, [0.0, 0.0, 1.0]]))
    out = shade_mesh(mesh, cam, light, ("slerp",), may_cull=False, want_normals=True)
    g, res = out.gbuffer, out.modes["slerp"]
    assert g.pixel.size > 50
    np.testing.assert_allclose(res.values, np.maximum(res.normal @ light, 0), atol=1e-12, rtol=0)
    ref = [max(0.0, float(_ld_scanline_slerp(xy, mesh.vertex_normals, c + 0.5, r + 0.5).astype(float) @ light))
           for r, c in zip(g.rows, g.cols)]
    np.testing.assert_allclose(res.values, ref, atol=1e-14 + 5e-16 / delta, rtol=0)


@pytest.mark.parametrize("amplitude", [5.0, 50.0])
def test_slerp_on_a_steep_sine_sheet_equals_the_explicit_normals(amplitude):
    """Two facets per period of a steep sine sheet: vertex normals 172.7 and 179.3 degrees
    apart on every facet, through the public API."""
    r = render(RenderRequest(shape="sine", facets=2, params={"amplitude": amplitude}, size=(116, 116),
                             modes=("slerp",), scores=False, buffers=True, light=(-1.0, 0.4, 0.6),
                             eye=(1.0, 2.0, 4.0)))
    res = r.modes["slerp"]
    assert res.values.size > 0 and r.shaded_mesh.edge_tables.max_angle > np.pi - 0.25
    np.testing.assert_allclose(res.values, np.maximum(res.normal @ np.array(r.request.light), 0),
                               atol=1e-12, rtol=0)


@pytest.mark.parametrize("chunk", [None, 1])           # whole, or one pixel and run at a time
def test_thin_faces_shade_with_clamped_weights_on_every_path(chunk, monkeypatch):
    """A triangle collinear in world space projects to a doubled area of ~1e-14 px^2 and is
    drawn (a fuzzing find): its plane weights at its own pixels came out as -0.125, and the
    run-based Gouraud and Phong passes extrapolated them while the explicit forms clamp.
    Thin faces now go per pixel, so the fast passes equal the clamped weights' sums; in
    chunks too (``RUN_CHUNK``), down to one pixel each."""
    import meshshade.raster as raster
    from meshshade.camera import Camera
    from meshshade.geometry.mesh import Mesh
    from meshshade.pipeline.frame import shade_mesh
    from meshshade.shading.gouraud import gouraud_clipped
    from meshshade.shading.gouraud_signed import gouraud_signed

    w, h = 22, 60
    cam = Camera("orthographic", eye=(0, 0, 5), target=(0, 0, 0), up=(0, 1, 0), size=(w, h),
                 height=float(h), near=0.0, far=10.0)
    # (4, -25), (11, -18), (7.5, -21.5): exactly on the line y = x - 29, with a sound face
    # beside it so that the frame has ordinary runs too
    verts = np.array([[4.0, -25.0, -0.066], [11.0, -18.0, -0.862], [7.5, -21.5, 1.417],
                      [-9.0, -20.0, 0.0], [-2.0, 20.0, 0.0], [-9.0, 20.0, 0.0]])
    normals = np.array([[0.8146897965919431, -0.2960742853340004, 0.4986186447506143],
                        [-0.8146897965919431, 0.2960742853340004, -0.4986186447506143],
                        [-0.5641302074648781, 0.807167260737367, -0.17389112173819846],
                        [0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.0, 0.6, 0.8]])
    light = np.array([-0.8060543365187094, -0.5297161118864475, -0.26396448129869216])
    mesh = Mesh(verts, np.array([[0, 1, 2], [3, 4, 5]]), normals)
    if chunk:
        monkeypatch.setattr(raster, "RUN_CHUNK", chunk)
    out = shade_mesh(mesh, cam, light, ("gouraud", "gouraud-signed", "phong"), may_cull=False, want_normals=True)
    g = out.gbuffer
    thin = g.face[g.thin_pixels]
    assert thin.size > 0 and np.all(thin == 0)          # the sliver is thin, the sound face is not
    assert g.stats.faces_degenerate == 0 and np.any(g.face == 1)
    corner = (normals @ light)[g.corners] * g.face_sign[g.face]
    w8 = g.weights
    assert w8.min() >= 0.0
    for m, ref in (("gouraud", gouraud_clipped(corner, w8)), ("gouraud-signed", gouraud_signed(corner, w8)),
                   ("phong", np.maximum(out.modes["phong"].normal @ light, 0))):
        np.testing.assert_allclose(out.modes[m].values, ref, atol=1e-12, rtol=0, err_msg=m)


@pytest.mark.parametrize("chunk", [None, 7])           # whole, or in chunks of 7 pixels and runs
@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_per_pixel_path_of_thin_faces_equals_the_explicit_forms(projection, chunk, monkeypatch):
    """With every face counted as thin, every pixel takes the thin-face path (per pixel, in
    ``GBuffer.interpolate_runs`` and Phong's hard pixels), in both projections."""
    import meshshade.raster as raster

    monkeypatch.setattr(raster, "THIN_FACE", 0.0)
    if chunk:
        monkeypatch.setattr(raster, "RUN_CHUNK", chunk)
    r = render(RenderRequest(shape="sphere", facets=10, size=(40, 56), modes=("gouraud", "gouraud-signed", "phong"),
                             projection=projection, light=(-1.0, 0.4, 0.6), eye=(1.0, 2.0, 4.0), scores=False,
                             buffers=True))
    g, light = r.gbuffer, np.array(r.request.light)
    assert g.thin_pixels.size == g.pixel.size
    corner = (np.asarray(r.mesh.vertex_normals) @ light)[g.corners] * g.face_sign[g.face]
    np.testing.assert_allclose(r.modes["gouraud"].values, np.einsum("kn,kn->n", g.weights, np.maximum(corner, 0)),
                               atol=1e-14, rtol=0)
    np.testing.assert_allclose(r.modes["gouraud-signed"].values,
                               np.maximum(np.einsum("kn,kn->n", g.weights, corner), 0), atol=1e-14, rtol=0)
    np.testing.assert_allclose(r.modes["phong"].values, np.maximum(r.modes["phong"].normal @ light, 0),
                               atol=1e-14, rtol=0)


def test_thin_faces_of_a_sphere_are_few():
    """The thin-face path is per pixel: on a UV sphere only faces seen edge-on at the
    silhouette are thin, and they draw a handful of pixels."""
    from meshshade.camera import frame_camera
    from meshshade.geometry.mesh import Mesh
    from meshshade.pipeline.frame import shade_mesh
    from assets_gen import Sphere

    m = Sphere(1.0).tessellate(202)
    mesh = Mesh(np.asarray(m.vertices), np.asarray(m.faces), np.asarray(m.vertex_normals))
    g = shade_mesh(mesh, frame_camera(np.zeros(3), 1.0, (256, 256)), (0.3, 0.4, 0.866), ("gouraud",)).gbuffer
    thin = np.concatenate(g.setup.thin)
    # edge-on: the view direction (+z toward the viewer) nearly in the face's plane
    assert np.abs(mesh.face_normals[thin, 2]).max() < 0.05
    assert g.thin_pixels.size < 1e-3 * g.pixel.size


def test_spherical_average_of_three_minimises_the_weighted_geodesic_energy():
    from scipy.optimize import minimize
    from meshshade.kernels import angle_between
    from meshshade.shading.spherical import spherical_average

    n = np.array([[1.0, 0, 0], [0, 1.0, 0], [0.3, 0.2, 1.0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    wts = np.array([0.5, 0.3, 0.2])

    def energy(p):
        q = np.array([math.sin(p[0]) * math.cos(p[1]), math.sin(p[0]) * math.sin(p[1]), math.cos(p[0])])
        return float(np.sum(wts * angle_between(np.tile(q, (3, 1)), n) ** 2))

    best = minimize(energy, [0.8, 0.7], method="Nelder-Mead", options=dict(xatol=1e-12, fatol=1e-16, maxiter=4000)).x
    want = np.array([math.sin(best[0]) * math.cos(best[1]), math.sin(best[0]) * math.sin(best[1]), math.cos(best[0])])
    q, _, _ = spherical_average(n[:, None, :], wts[:, None], np.array([[0.0, 0, 1]]))
    assert angle_between(q, want[None])[0] < 1e-7


def test_phong_in_perspective_keeps_its_digits_for_short_normals_seen_close():
    """Perspective runs interpolate M = sum_k w_k N_k / z_k, whose length is s Q with Q =
    sum_k w_k / z_k; the short-normal test must compare the true s (s^2 < 0.01 takes the
    explicit path), not |M|. Seen from 0.002 away (Q = 500), a lerped normal of length 5e-4
    has |M|^2 = 0.06, and the run's quadratic form would lose ~1e-16 / s^2 of it. Reference:
    the same weights, lerped and normalised in extended precision."""
    from meshshade.camera import Camera
    from meshshade.geometry.mesh import Mesh
    from meshshade.pipeline.frame import shade_mesh

    half, eps = 6e-4, 5e-4
    v = np.array([[-half, -half, 0.0], [half, -half, 0.0], [half, half, 0.0], [-half, half, 0.0]])
    left, right = np.array([1.0, 0.0, eps]), np.array([-1.0, 0.0, eps])        # nearly antiparallel
    n = np.array([left, right, right, left])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    # an odd width puts pixel centres on x = 0, where the lerp is shortest (length eps)
    cam = Camera("perspective", eye=(0.0, 1e-4, 0.002), target=(0.0, 1e-4, 0.0), up=(0, 1, 0), size=(65, 48),
                 fov_deg=40.0, near=1e-3, far=1.0)
    light = np.array([0.3, 0.2, 1.0]) / math.sqrt(1.13)
    out = shade_mesh(Mesh(v, np.array([[0, 1, 2], [0, 2, 3]]), n), cam, light, ("phong",), may_cull=False)
    g = out.gbuffer
    assert np.allclose(g.perspective_q, 500.0)
    lerp = np.einsum("kn,knd->nd", g.weights.astype(np.longdouble), n.astype(np.longdouble)[g.corners])
    s = np.sqrt(np.sum(lerp * lerp, axis=1))
    assert s.min() < 1e-3 and s.size > 1000
    ref = np.maximum(lerp @ light.astype(np.longdouble) / s, 0.0)
    np.testing.assert_allclose(out.modes["phong"].values, ref.astype(np.float64), atol=1e-12, rtol=0)


@pytest.mark.parametrize("n", [0, 1, 7, 65_535, 65_536, 65_537, 200_003])
def test_clip_at_zero_is_np_maximum_bit_for_bit(n):
    rng = np.random.default_rng(n)
    x = rng.standard_normal(n) * 10.0 ** rng.integers(-320, 300, n)   # subnormals to huge
    special = np.array([0.0, -0.0, np.nan, -np.nan, np.inf, -np.inf, 5e-324, -5e-324])
    x[: min(n, special.size)] = special[: min(n, special.size)]
    want = np.maximum(x, 0.0)
    for got in (clip_at_zero(x), clip_at_zero(x[::-1].copy())[::-1], clip_at_zero(x.copy(), out=None)):
        assert got.view(np.uint64).tolist() == want.view(np.uint64).tolist()
    inplace = x.copy()
    assert clip_at_zero(inplace, out=inplace) is inplace
    assert inplace.view(np.uint64).tolist() == want.view(np.uint64).tolist()
    if n > 3:                                  # a strided view as input
        view = x[1::2]
        assert clip_at_zero(view).view(np.uint64).tolist() == np.maximum(view, 0.0).view(np.uint64).tolist()


# closed and culled; an open sheet seen from below, drawn two-sided (every face flipped)
@pytest.mark.parametrize(("shape", "eye"), [("sphere", (1.0, 2.0, 4.0)), ("sine", (1.0, 1.0, -3.0))])
def test_flat_is_the_face_normals_n_dot_l_with_or_without_the_face_light_stage(shape, eye):
    r = render(RenderRequest(shape=shape, facets=8, size=SMALL, modes=("flat",), scores=False,
                             light=(-1.0, 0.4, 0.6), eye=eye))
    g, mesh = r.gbuffer, r.shaded_mesh
    assert (g.face_sign[g.face] < 0).any() == (shape == "sine")
    light = np.array([-1.0, 0.4, 0.6]) / np.linalg.norm([-1.0, 0.4, 0.6])
    fn = np.asarray(mesh.face_normals)[g.face]                     # per pixel, in the test
    want = np.maximum(0.0, np.einsum("ij,j->i", fn, light) * g.face_sign[g.face])
    np.testing.assert_allclose(r.modes["flat"].values, want, atol=1e-15, rtol=0)
    # a context built without the stage's table (outside the pipeline) gets the same values
    bare = MODES["flat"].shade(g, ShadeContext(light=light, mesh=mesh))
    np.testing.assert_allclose(bare.values, want, atol=1e-15, rtol=0)
