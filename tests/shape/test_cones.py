import numpy as np
import pytest

from gaitfit.body import builtin_model_path, landmark_jacobian, lengths_from_height, load_model
from gaitfit.camera import Camera
from gaitfit.errors import ModelFileError
from gaitfit.estimation.numdiff import check_jacobian
from gaitfit.shape import cone_surface_points, cones_from_model, silhouette_points
from gaitfit.shape.cones import cone_silhouettes

WO = np.array([0.1, 0.2, 0.9])
WU = np.array([0.15, 0.1, 0.5])
C = np.array([2.0, -3.0, 1.2])


@pytest.mark.parametrize("method", ["exact", "calow"])
def test_derivatives_match_central_differences(method):
    p0 = np.r_[WO, WU, 0.07, 0.05]
    sil = silhouette_points(WO, WU, 0.07, 0.05, C, 9, method=method)
    for key, jac in (("w_l", sil.dw_l), ("w_r", sil.dw_r)):

        def f(p, key=key):
            return getattr(silhouette_points(p[:3], p[3:6], p[6], p[7], C, 9, method=method), key)

        assert check_jacobian(f, jac, p0) < 1e-6


def test_calow_radius_derivatives_are_4_26_to_4_29():
    sil = silhouette_points(WO, WU, 0.07, 0.05, C, 5, method="calow")
    u = sil.u[:, None]
    np.testing.assert_allclose(sil.dwl_dr[..., 0], sil.d_mn * (1 - u), atol=1e-15)
    np.testing.assert_allclose(sil.dwl_dr[..., 1], sil.d_mn * u, atol=1e-15)
    np.testing.assert_allclose(sil.dwr_dr[..., 0], -sil.d_mn * (1 - u), atol=1e-15)


def test_generators_are_tangent_to_the_cone():
    sil = silhouette_points(WO, WU, 0.07, 0.05, C, 11)
    a = (WU - WO) / np.linalg.norm(WU - WO)
    k = (0.05 - 0.07) / np.linalg.norm(WU - WO)
    wa = (1 - sil.u)[:, None] * WO + sil.u[:, None] * WU
    for w in (sil.w_l, sil.w_r):
        r = (1 - sil.u) * 0.07 + sil.u * 0.05
        np.testing.assert_allclose(np.linalg.norm(w - wa, axis=1), r, rtol=1e-12)  # on the surface
        rho = (w - wa) / np.linalg.norm(w - wa, axis=1)[:, None]
        normal = rho - k * a
        cosang = (
            np.einsum("ij,ij->i", w - C, normal)
            / np.linalg.norm(w - C, axis=1)
            / np.linalg.norm(normal, axis=1)
        )
        assert np.max(np.abs(cosang)) < 1e-12
        # a contour generator of a cone is a straight line
        d = w[1:] - w[0]
        assert np.max(np.linalg.norm(np.cross(d, d[-1]), axis=1)) < 1e-12


def test_projected_generators_are_the_image_outline():
    cam = Camera.looking_at(
        "c", position=[0.9, -1.4, 1.0], target=[0.1, 0.15, 0.7], focal_px=800, width=640, height=480
    )
    sil = silhouette_points(WO, WU, 0.07, 0.05, cam.position, 5)
    pts, _ = cone_surface_points(WO, WU, 0.07, 0.05, 40, 360)
    img = cam.project(pts.reshape(-1, 3))
    for w in (sil.w_l, sil.w_r):
        p = cam.project(w)
        d = p[-1] - p[0]
        nrm = np.array([-d[1], d[0]]) / np.linalg.norm(d)
        side = (img - p[0]) @ nrm
        # every projected surface point lies on one side of the generator's image line, touching it
        s = side if np.median(side) > 0 else -side
        assert s.min() > -1e-6 * np.abs(s).max() - 1e-9
        assert s.min() < 0.05  # px
    # the approximation of the source is off at this short distance
    approx = silhouette_points(WO, WU, 0.07, 0.05, cam.position, 5, method="calow")
    assert np.max(np.linalg.norm(approx.w_l - sil.w_l, axis=-1)) > 1e-4


def test_vectorised_over_frames():
    wo = np.stack([WO, WO + 0.1])
    wu = np.stack([WU, WU + 0.2])
    sil = silhouette_points(wo, wu, [0.07, 0.06], 0.05, C, 6)
    assert sil.w_l.shape == (2, 6, 3) and sil.dw_l.shape == (2, 6, 3, 8)
    one = silhouette_points(wo[1], wu[1], 0.06, 0.05, C, 6)
    np.testing.assert_allclose(sil.w_r[1], one.w_r)


def test_errors():
    with pytest.raises(ValueError, match="inside"):
        silhouette_points(WO, WU, 0.07, 0.05, (WO + WU) / 2 + [0.02, 0.0, 0.0], 4)
    with pytest.raises(ValueError, match="zero length"):
        silhouette_points(WO, WO, 0.07, 0.05, C, 4)
    with pytest.raises(ValueError, match="method"):
        silhouette_points(WO, WU, 0.07, 0.05, C, 4, method="wachter")


def test_cones_from_model_and_chained_jacobian():
    model = load_model("legs_cones")
    L = lengths_from_height(model, 1.8)
    cones = cones_from_model(model, L, 1.8)
    assert [c.name for c in cones] == ["thigh_l", "shank_l", "thigh_r", "shank_r"]
    assert cones[0].r_o == pytest.approx(0.052 * 1.8)
    x = model.default_state()
    x[model.dof_index("knee_flex_l")] = 0.4
    x[model.dof_index("hip_flex_l")] = 0.3
    sil, dl, dr = cones[1].silhouette(model, x, L, C, 7)
    assert check_jacobian(lambda v: cones[1].silhouette(model, v, L, C, 7)[0].w_l, dl, x) < 1e-6
    assert check_jacobian(lambda v: cones[1].silhouette(model, v, L, C, 7)[0].w_r, dr, x) < 1e-6
    lj = landmark_jacobian(model, x, L, ("knee_l", "ankle_l"))
    np.testing.assert_allclose(sil.w_l[0] - lj.w[0], sil.w_l[0] - lj.w[0])


def _model_with(tmp_path, shapes):
    text = builtin_model_path("legs").read_text(encoding="utf-8") + shapes
    p = tmp_path / "m.toml"
    p.write_text(text)
    return load_model(p)


@pytest.mark.parametrize(
    ("shapes", "match"),
    [
        (
            '[shapes.cones.t]\nfrom = "hip_l"\nto = "knee_l"\nradius = [0.05, 0.03]\ncolour = 1\n',
            "unknown key 'colour'",
        ),
        ('[shapes.cones.t]\nfrom = "hip_l"\nto = "nose"\nradius = [0.05, 0.03]\n', "not a landmark"),
        ('[shapes.cones.t]\nfrom = "hip_l"\nto = "knee_l"\n', "missing key 'radius'"),
        ('[shapes.cones.t]\nfrom = "hip_l"\nto = "knee_l"\nradius = [0.05]\n', "radius must be"),
        ('[shapes.cones.t]\nfrom = "hip_l"\nto = "knee_l"\nradius = ["a", 0.03]\n', "numbers"),
        ("[shapes.spheres.t]\nr = 1\n", "unknown key 'spheres'"),
    ],
)
def test_bad_cone_attachments(tmp_path, shapes, match):
    model = _model_with(tmp_path, shapes)
    with pytest.raises(ModelFileError, match=match) as exc:
        cones_from_model(model, lengths_from_height(model, 1.7), 1.7)
    assert "m.toml" in str(exc.value) and "\n" not in str(exc.value)


def test_string_radii_accepted(tmp_path):
    model = _model_with(
        tmp_path, '[shapes.cones.t]\nfrom = "hip_l"\nto = "knee_l"\nradius = ["0.05", "0.03"]\n'
    )
    (cone,) = cones_from_model(model, lengths_from_height(model, 2.0), 2.0)
    assert cone.r_u == pytest.approx(0.06)


def test_batched_over_cameras_and_cones():
    wo = np.stack([WO, WO + 0.1, WO - 0.05])
    wu = np.stack([WU, WU + 0.2, WU + 0.03])
    cams = np.stack([C, C + [0.5, -1.0, 0.2]])[:, None, :]  # (2, 1, 3) with cones (3,)
    radii_o, radii_u = np.array([0.07, 0.06, 0.05]), np.array([0.05, 0.05, 0.04])
    sil = silhouette_points(wo, wu, radii_o, radii_u, cams, 6)
    assert sil.dw_r.shape == (2, 3, 6, 3, 8)
    for k in range(2):
        for i in range(3):
            one = silhouette_points(wo[i], wu[i], radii_o[i], radii_u[i], cams[k, 0], 6)
            np.testing.assert_allclose(sil.w_l[k, i], one.w_l, atol=1e-14)
            np.testing.assert_allclose(sil.dw_r[k, i], one.dw_r, atol=1e-12)
    with pytest.raises(ValueError, match="inside"):  # one bad cone of the batch fails the call
        silhouette_points(wo, wu, radii_o, radii_u, np.stack([C, (WO + WU) / 2 + [0.02, 0, 0]])[:, None], 4)


@pytest.mark.parametrize("method", ["exact", "calow"])
def test_cone_silhouettes_of_every_cone_from_every_centre(method):
    wo = np.stack([WO, WO + 0.1, WO - 0.05])
    wu = np.stack([WU, WU + 0.2, WO - 0.05])  # the last axis has zero length
    radii_o, radii_u = np.array([0.07, 0.06, 0.05]), np.array([0.05, 0.05, 0.04])
    inside = (WO + WU) / 2 + [0.02, 0, 0]
    centres = np.stack([C, C + [0.5, -1.0, 0.2], inside])
    uu = np.linspace(0.0, 1.0, 5)
    w, dw, bad = cone_silhouettes(wo, wu, radii_o, radii_u, centres, uu, method)
    assert w.shape == (3, 3, 2, 5, 3) and dw.shape == (3, 3, 2, 5, 3, 8)
    for k in range(3):
        for i in range(3):
            try:
                one = silhouette_points(wo[i], wu[i], radii_o[i], radii_u[i], centres[k], u=uu, method=method)
            except ValueError:
                assert bad[k, i]
                continue
            assert not bad[k, i]
            np.testing.assert_array_equal(w[k, i], np.stack([one.w_l, one.w_r]))
            np.testing.assert_array_equal(dw[k, i], np.stack([one.dw_l, one.dw_r]))
    assert bad[:, 2].all() and bad[2, 0] == (method == "exact") and not bad[:2, :2].any()


def test_cone_surface_points_are_the_frame_formula():
    """The mantle points and normals bit for bit as np.cross and np.linalg.norm give them."""
    rng = np.random.default_rng(9)
    for wo, wu in ((WO, WU), (WO, WO + [0.3, 0.0, 0.0]), (rng.normal(size=3), rng.normal(size=3))):
        pts, nrm = cone_surface_points(wo, wu, 0.07, 0.04, n_u=5, n_theta=9)
        a = wu - wo
        ah = a / np.linalg.norm(a)
        e1 = np.cross(ah, [1.0, 0.0, 0.0] if abs(ah[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(ah, e1)
        u = np.linspace(0.0, 1.0, 5)[:, None, None]
        th = np.linspace(0.0, 2 * np.pi, 9, endpoint=False)[None, :, None]
        rho = np.cos(th) * e1 + np.sin(th) * e2
        np.testing.assert_array_equal(pts, (1 - u) * wo + u * wu + ((1 - u) * 0.07 + u * 0.04) * rho)
        ref = rho - (0.04 - 0.07) / np.linalg.norm(a) * ah
        np.testing.assert_array_equal(
            nrm, np.broadcast_to(ref / np.linalg.norm(ref, axis=-1, keepdims=True), pts.shape)
        )
        assert nrm.flags.writeable and pts.flags.writeable
