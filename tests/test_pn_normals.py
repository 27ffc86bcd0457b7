"""``pn-normals``: the quadratic normal field of curved PN triangles (Vlachos, Peters, Boyd &
Mitchell, "Curved PN Triangles", I3D 2001), against the paper's formula written out here.

The paper: w = 1 - u - v, b300 = P1 at w = 1, b030 = P2 at u = 1, b003 = P3 at v = 1;
n(u, v) = n200 w^2 + n020 u^2 + n002 v^2 + n110 w u + n011 u v + n101 w v (no factor 2),
n110 = normalize(N1 + N2 - v12 (P2 - P1)), v12 = 2 (P2 - P1) . (N1 + N2) / |P2 - P1|^2, and
likewise n011 (P2, P3) and n101 (P3, P1). The paper's P1, P2, P3 are a face's corners 0, 1,
2, so (w, u, v) are the G-buffer's weights (w0, w1, w2). The reference below evaluates it
per pixel (not per face, as the mode does) from the vertex data and the G-buffer's weights.

On a sphere and a cylinder with the analytic normals v12 = 0 (|P2|^2 = |P1|^2), so the
surfaces that test the reflection term are a sine sheet (seen from above and from below:
two-sided) and a perturbed icosphere with perturbed normals.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from meshshade.camera import frame_camera
from meshshade.effects import Effects, Light, Material, Specular
from meshshade.geometry.mesh import Mesh
from meshshade.pipeline.frame import shade_mesh
from meshshade.pipeline.plan import plan
from meshshade.pipeline.render import render
from meshshade.request import RenderRequest
from meshshade.shading.pn_normals import pn_mid_normals, pn_normal
from meshshade.shading.registry import MODES, default_modes, resolve_modes

SIZE = (64, 48)       # non-square, so a swapped x and y is caught
LIGHT = (-1.0, 0.6, 0.8)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _dot(a, b):
    return np.einsum("...j,...j->...", a, b)


def _paper_mid_normal(pa, pb, na, nb):
    """n_ab of the paper per row: (k, 3) each."""
    edge = pb - pa
    v = 2.0 * _dot(edge, na + nb) / _dot(edge, edge)
    return _unit(na + nb - v[:, None] * edge), v


def _paper_normals(gbuf, vertices, vertex_normals):
    """The PN field per covered pixel, written out from the paper: (n, 3) unit, toward the
    viewer; and the (3, n) reflection coefficients v12, v23, v31."""
    faces = np.asarray(gbuf.faces)[gbuf.face]                  # (n, 3): the paper's P1, P2, P3
    p1, p2, p3 = (vertices[faces[:, k]] for k in range(3))
    n200, n020, n002 = (vertex_normals[faces[:, k]] for k in range(3))
    n110, v12 = _paper_mid_normal(p1, p2, n200, n020)
    n011, v23 = _paper_mid_normal(p2, p3, n020, n002)
    n101, v31 = _paper_mid_normal(p3, p1, n002, n200)
    w, u, v = (gbuf.weights[k][:, None] for k in range(3))
    n = (n200 * w ** 2 + n020 * u ** 2 + n002 * v ** 2
         + n110 * w * u + n011 * u * v + n101 * w * v)
    n = _unit(n) * gbuf.face_sign[gbuf.face][:, None]          # two-sided: flipped on back faces
    return n, np.stack([v12, v23, v31])


def _icosphere():
    """A perturbed icosphere: vertices moved radially, normals tilted, both at random."""
    ico = trimesh.creation.icosphere(subdivisions=2)
    rng = np.random.default_rng(19)
    v0 = np.asarray(ico.vertices)
    v = v0 * (1.0 + 0.08 * rng.standard_normal((len(v0), 1)))
    normals = _unit(v0 + 0.15 * rng.standard_normal(v0.shape))
    return Mesh(v, np.asarray(ico.faces), normals)


# ------------------------------------------------------------------ mid-normals on the sphere
@pytest.mark.parametrize("shape", ["sphere", "cylinder"])
def test_on_the_sphere_and_cylinder_v_vanishes_and_the_mid_normals_are_the_normalised_sums(shape):
    mesh = render(RenderRequest(shape=shape, facets=8, size=(16, 16), modes=("flat",), scores=False)).shaded_mesh
    ft = mesh.faces_t
    p = np.take(mesh.vertices, ft, axis=0)                    # (3, F, 3)
    n = np.take(mesh.vertex_normals, ft, axis=0)
    mid, degenerate = pn_mid_normals(p, n)
    assert not degenerate.any()
    for e, (a, b) in enumerate([(0, 1), (1, 2), (2, 0)]):
        _, v = _paper_mid_normal(p[a], p[b], n[a], n[b])
        assert np.abs(v).max() < 1e-14                        # 0 up to the rounding of |P_b|^2 - |P_a|^2
        np.testing.assert_allclose(mid[e], _unit(n[a] + n[b]), atol=1e-15, rtol=0)


def test_on_the_sphere_the_field_is_a_quadratic_blend_that_differs_from_phong():
    r = render(RenderRequest(shape="sphere", facets=8, size=SIZE, modes=("phong", "pn-normals"), light=LIGHT))
    pn, ph = r.modes["pn-normals"].normal, r.modes["phong"].normal
    angle = np.degrees(np.arccos(np.clip(_dot(pn, ph), -1.0, 1.0)))
    assert 0.1 < angle.max() < 5.0                            # no factor 2: not Phong's lerp, but close
    expected, _ = _paper_normals(r.gbuffer, r.shaded_mesh.vertices, r.shaded_mesh.vertex_normals)
    np.testing.assert_allclose(pn, expected, atol=1e-14, rtol=0)


# ------------------------------------------------------------------ the formula, where v != 0
def _cases():
    for projection in ("orthographic", "perspective"):
        yield pytest.param("sine", 6, projection, (0.4, 0.7, 3.0), LIGHT, id=f"sine-above-{projection}")
        yield pytest.param("sine2", 5, projection, (0.6, -0.5, 3.0), LIGHT, id=f"sine2-{projection}")
    yield pytest.param("sine", 6, "orthographic", (0.3, 0.2, -3.0), (0.3, 0.2, -1.0), id="sine-below-two-sided")


@pytest.mark.parametrize("shape,facets,projection,eye,light", list(_cases()))
def test_sine_sheets_give_the_papers_formula(shape, facets, projection, eye, light):
    r = render(RenderRequest(shape=shape, facets=facets, size=SIZE, modes=("pn-normals", "phong"),
                             projection=projection, eye=eye, light=light))
    g, mesh = r.gbuffer, r.shaded_mesh
    expected, v = _paper_normals(g, mesh.vertices, mesh.vertex_normals)
    assert np.abs(v).max() > 0.05                             # the reflection term is exercised
    if eye[2] < 0:
        assert np.all(g.face_sign[g.face] == -1)              # every face seen from behind
    res = r.modes["pn-normals"]
    np.testing.assert_allclose(res.normal, expected, atol=1e-14, rtol=0)
    np.testing.assert_allclose(res.values, np.maximum(expected @ _unit(np.asarray(light)), 0.0), atol=1e-14, rtol=0)
    assert res.diagnostics["short_normal_fallback"] == 0
    # not Phong: the quadratic field differs by more than rounding
    assert np.abs(res.values - r.modes["phong"].values).max() > 1e-3


@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_a_perturbed_icosphere_gives_the_papers_formula(projection):
    mesh = _icosphere()
    cam = frame_camera(np.zeros(3), 1.2, (96, 72), projection, eye=(1.0, 2.0, 5.0))
    out = shade_mesh(mesh, cam, LIGHT, ("pn-normals", "phong"), may_cull=False, want_normals=True)
    g = out.gbuffer
    expected, v = _paper_normals(g, np.asarray(mesh.vertices), np.asarray(mesh.vertex_normals))
    assert np.abs(v).max() > 0.3 and g.face.size > 1000
    res = out.modes["pn-normals"]
    np.testing.assert_allclose(res.normal, expected, atol=1e-13, rtol=0)
    np.testing.assert_allclose(res.values, np.maximum(expected @ _unit(np.asarray(LIGHT)), 0.0), atol=1e-13, rtol=0)
    assert np.abs(res.values - out.modes["phong"].values).max() > 1e-2


def test_mid_normals_kept_on_the_mesh_serve_later_frames_of_other_faces():
    """The mid-normals are computed once per face drawn and kept on the mesh: a later view,
    which draws faces the first did not and some it did, still gives the paper's field; and a
    mesh holding the kept table pickles without it."""
    import pickle

    mesh = _icosphere()
    for eye in ((1.0, 2.0, 5.0), (-3.0, -1.0, -4.0), (0.0, 5.0, 0.5)):
        cam = frame_camera(np.zeros(3), 1.2, (96, 72), "orthographic", eye=eye)
        out = shade_mesh(mesh, cam, LIGHT, ("pn-normals",), want_normals=True)
        g = out.gbuffer
        expected, _ = _paper_normals(g, np.asarray(mesh.vertices), np.asarray(mesh.vertex_normals))
        np.testing.assert_allclose(out.modes["pn-normals"].normal, expected, atol=1e-13, rtol=0)
    again = pickle.loads(pickle.dumps(mesh))
    assert np.array_equal(again.vertices, mesh.vertices)
    assert again.derived("pn-normals", lambda m: "fresh") == "fresh"


def test_under_effects_the_same_normals_are_lit_per_pixel():
    # one directional light with ambient and Blinn-Phong specular, written out here
    to_light = tuple(_unit(np.asarray(LIGHT)))               # a Light's direction is given unit
    fx = Effects(lights=(Light(type="directional", to_light=to_light, position=None, intensity=1.0),),
                 material=Material(kd=0.8, ambient=0.05, specular=Specular(model="blinn", ks=0.4, exponent=20.0)))
    r = render(RenderRequest(shape="sine2", facets=5, size=SIZE, modes=("pn-normals",), eye=(0.6, -0.5, 3.0),
                             effects=fx, light=LIGHT))
    g, mesh = r.gbuffer, r.shaded_mesh
    n, _ = _paper_normals(g, mesh.vertices, mesh.vertex_normals)
    light = _unit(np.asarray(LIGHT))
    _, _, forward = r.camera.basis()
    half = _unit(light - forward)
    ndl = n @ light
    expected = 0.05 + 0.8 * np.maximum(ndl, 0.0) + np.where(ndl > 0, 0.4 * np.maximum(n @ half, 0.0) ** 20.0, 0.0)
    np.testing.assert_allclose(r.modes["pn-normals"].values, expected, atol=1e-13, rtol=0)


# ------------------------------------------------------------------ degenerate input
def test_a_vanishing_field_takes_the_fallback_and_a_zero_edge_gives_no_nan():
    e = np.array([0.0, 0.0, 1.0])
    corner = np.stack([np.tile(e, (2, 1)), np.tile(-e, (2, 1)), np.tile(e, (2, 1))])      # (3, 2, 3)
    mid = np.zeros((3, 2, 3))
    weights = np.array([[0.5, 0.6], [0.5, 0.3], [0.0, 0.1]])
    fallback = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    n, short = pn_normal(corner, mid, weights, fallback)
    assert short.tolist() == [True, False]
    np.testing.assert_array_equal(n[0], fallback[0])
    np.testing.assert_allclose(n[1], e, atol=1e-15)
    p = np.zeros((3, 1, 3))
    p[2, 0] = [1.0, 0.0, 0.0]                                 # corners 0 and 1 coincide
    nn = np.stack([e, e, e])[:, None, :]
    mids, degenerate = pn_mid_normals(p, nn)
    assert degenerate.tolist() == [True] and np.all(np.isfinite(mids))
    np.testing.assert_allclose(mids[0, 0], e, atol=1e-15)     # v taken as 0: the normalised sum


# ------------------------------------------------------------------ the spec
def test_the_spec_is_opt_in_and_plans_the_weights_only():
    spec = MODES["pn-normals"]
    assert spec.order == 1.0                                  # measured: docs/modes-pn.md
    assert not spec.default and "pn-normals" not in default_modes() and "pn-normals" in resolve_modes("all")
    assert spec.per_pixel_normal and spec.interpolates and spec.needs == {"weights"}
    names = [s.name for s in plan(RenderRequest(shape="sphere", facets=8, size=SIZE, modes=("pn-normals",),
                                                projection="perspective"))]
    assert "shade:pn-normals" in names and "runs" not in names
    assert any(n.startswith("weights") for n in names)
