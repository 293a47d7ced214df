import numpy as np
import pytest
from scipy.interpolate import BSpline

from gaitfit.body import lengths_from_height, load_model
from gaitfit.errors import ModelFileError
from gaitfit.estimation.numdiff import check_jacobian
from gaitfit.shape import (
    ContourTemplate,
    bspline_basis,
    clamped_knots,
    observation_rows,
    templates_from_model,
)
from gaitfit.shape.templates import chained_plane_contours

TPL = ContourTemplate([30.0, 50.0, 42.0, 25.0, 20.0], [20.0, 40.0, 45.0, 30.0, 22.0])
PK = np.array([100.0, 200.0])
PF = np.array([120.0, 520.0])


def test_basis_matches_scipy_and_partition_of_unity():
    t = clamped_knots(6, 3)
    u = np.linspace(0, 1, 23)
    B = bspline_basis(u, t, 3)
    np.testing.assert_allclose(B.sum(axis=1), 1.0, atol=1e-14)
    for i in range(6):
        c = np.zeros(6)
        c[i] = 1.0
        np.testing.assert_allclose(B[:, i], BSpline(t, c, 3)(u), atol=1e-14)


def test_derivatives_2d():
    c = TPL.evaluate(PK, PF, 9)
    assert check_jacobian(lambda q: TPL.evaluate(q, PF, 9).points, c.dp_dpk, PK) < 1e-6
    assert check_jacobian(lambda q: TPL.evaluate(PK, q, 9).points, c.dp_dpf, PF) < 1e-6
    f_left = lambda q: TPL.replace_control_points(q, TPL.right).evaluate(PK, PF, 9).points[0]  # noqa: E731
    f_right = lambda q: TPL.replace_control_points(TPL.left, q).evaluate(PK, PF, 9).points[1]  # noqa: E731
    assert check_jacobian(f_left, c.dp_dc[0], TPL.left) < 1e-6
    assert check_jacobian(f_right, c.dp_dc[1], TPL.right) < 1e-6
    # (4.9), (4.10) are the leading terms
    np.testing.assert_allclose(
        c.dp_dpk[0, 0], np.eye(2) * (1 - c.u[0]) - (c.dp_dpf[0, 0] - np.eye(2) * c.u[0])
    )


def test_derivatives_3d_segment_plane():
    pk, pf, side = np.array([0.0, 0.1, 0.3]), np.array([0.25, 0.05, 0.02]), np.array([0.1, 0.3, 1.0])
    t = ContourTemplate([0.02, 0.05, 0.04, 0.01], [0.0, 0.01, 0.01, 0.0])
    c = t.evaluate(pk, pf, 7, side=side)
    assert check_jacobian(lambda q: t.evaluate(q, pf, 7, side=side).points, c.dp_dpk, pk) < 1e-6
    assert check_jacobian(lambda q: t.evaluate(pk, q, 7, side=side).points, c.dp_dpf, pf) < 1e-6
    assert check_jacobian(lambda q: t.evaluate(pk, pf, 7, side=q).points, c.dp_dside, side) < 1e-6
    # the contour lies in the plane of the axis and the side vector
    plane_n = np.cross(pf - pk, side)
    assert np.max(np.abs((c.points - pk) @ plane_n)) < 1e-12


def test_constant_template_is_a_parallel_strip():
    t = ContourTemplate([25.0] * 6, [15.0] * 6)
    c = t.evaluate(PK, PF, 15)
    a = (PF - PK) / np.linalg.norm(PF - PK)
    na = np.array([-a[1], a[0]])
    for side, d, sign in ((0, 25.0, 1.0), (1, 15.0, -1.0)):
        rel = c.points[side] - PK
        np.testing.assert_allclose(rel @ na, sign * d, atol=1e-10)  # constant distance from the axis
        np.testing.assert_allclose(c.normals[side], np.broadcast_to(sign * na, (15, 2)), atol=1e-12)
        np.testing.assert_allclose(c.search_normals()[side], np.broadcast_to(sign * na, (15, 2)), atol=1e-12)
    np.testing.assert_allclose(c.points[0, [0, -1]], [PK + 25 * na, PF + 25 * na])


def test_search_normals_follow_the_shape_and_make_pose_observable():
    c = TPL.evaluate(PK, PF, 12)
    ns = c.search_normals()
    # not all parallel (ch. 4.2): they differ from n_a
    assert np.ptp(np.arctan2(ns[0, :, 1], ns[0, :, 0])) > 0.05
    # close to the analytic contour normals, outward
    assert np.min(np.einsum("snd,snd->sn", ns, c.normals)) > 0.98
    # the pose rows (4.15) of both contours determine all four end-point coordinates
    J = np.concatenate([c.dp_dpk, c.dp_dpf], axis=-1)
    rows = observation_rows(ns, J).reshape(-1, 4)
    assert np.linalg.matrix_rank(rows, tol=1e-8) == 4


def test_vectorised_over_frames():
    pk = np.stack([PK, PK + 5])
    c = TPL.evaluate(pk, PF, 6)
    assert c.points.shape == (2, 2, 6, 2) and c.dp_dpk.shape == (2, 2, 6, 2, 2)
    np.testing.assert_allclose(c.points[1], TPL.evaluate(PK + 5, PF, 6).points)


def test_errors():
    with pytest.raises(ValueError, match="same number"):
        ContourTemplate([1.0, 2.0, 3.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="side is required"):
        TPL.evaluate(np.zeros(3), np.ones(3))
    with pytest.raises(ValueError, match="differ"):
        TPL.evaluate(PK, PK)


def test_foot_templates_from_model():
    model = load_model("legs_cones")
    L = lengths_from_height(model, 1.75)
    feet = templates_from_model(model, 1.75)
    assert [f.name for f in feet] == ["foot_l", "foot_r"]
    x = model.default_state()
    x[model.dof_index("ankle_flex_l")] = 0.2
    c, dp = feet[0].evaluate(model, x, L, 8)
    assert check_jacobian(lambda v: feet[0].evaluate(model, v, L, 8)[0].points, dp, x) < 1e-6
    # the sole contour (d = 0) runs from heel to toe; the upper contour lies above it
    assert np.all(c.points[0, 1:-1, 2] > c.points[1, 1:-1, 2])


def test_bad_template(tmp_path):
    from gaitfit.body import builtin_model_path

    text = builtin_model_path("legs").read_text(encoding="utf-8")
    text += '[shapes.templates.f]\nfrom = "heel_l"\nto = "toe_l"\nbone = "toe"\nside = [0, 0, 1]\n'
    text += "left = [0.1, 0.1]\nright = [0.0, 0.0]\n"
    p = tmp_path / "m.toml"
    p.write_text(text)
    with pytest.raises(ModelFileError, match=r"m.toml: \[shapes.templates.f\]: bone"):
        templates_from_model(load_model(p), 1.7)


def test_profiles_and_distance_equal_scipys_spline_evaluation():
    """d, d' from the basis and its derivative recursion = scipy's de Boor evaluation, on and off the grid."""
    from scipy.interpolate import BSpline

    rng = np.random.default_rng(3)
    for n_control in (2, 3, 4, 6, 9):
        for degree in (1, 2, 3):
            tpl = ContourTemplate(rng.normal(size=n_control), rng.normal(size=n_control), degree)
            splines = [BSpline(tpl.knots, c, tpl.degree) for c in (tpl.left, tpl.right)]
            for n in (2, 5, 12, 20):
                uu = np.linspace(0.0, 1.0, n)
                d, dd, basis = tpl.profiles(n)
                np.testing.assert_allclose(d, [s(uu) for s in splines], rtol=0, atol=1e-14)
                np.testing.assert_allclose(dd, [s.derivative(1)(uu) for s in splines], rtol=0, atol=1e-12)
                np.testing.assert_array_equal(basis, tpl.basis(uu))
                assert not d.flags.writeable and not dd.flags.writeable
            u = rng.uniform(-0.2, 1.2, 40)  # clipped to [0, 1]
            uc = np.clip(u, 0.0, 1.0)
            for k in range(min(tpl.degree, 2) + 1):
                ref = [s.derivative(k)(uc) if k else s(uc) for s in splines]
                np.testing.assert_allclose(tpl.distance(u, k), ref, rtol=0, atol=1e-11)


def test_plane_points_are_evaluates_points_and_n_a():
    rng = np.random.default_rng(11)
    tpl = ContourTemplate([0.02, 0.05, 0.04, 0.01], [0.0, 0.01, 0.01, 0.0])
    for _ in range(20):
        pk, pf, side = rng.normal(size=(3, 3))
        c = tpl.evaluate(pk, pf, 16, side=side)
        points, n_a = tpl.plane_points(pk, pf, 16, side)
        np.testing.assert_array_equal(points, c.points)  # the same expressions: the same numbers
        np.testing.assert_array_equal(n_a, c.n_a)
    with pytest.raises(ValueError, match="differ"):
        tpl.plane_points(pk, pk, 16, side)
    with pytest.raises(ValueError, match="parallel"):
        tpl.plane_points(pk, pf, 16, pf - pk)


def test_chained_plane_contours_equal_evaluate_chained():
    """All templates at once (different control points) with ∂/∂x chained, against evaluate's blocks."""
    rng = np.random.default_rng(7)
    tpls = [
        ContourTemplate([0.02, 0.05, 0.04, 0.01], [0.0, 0.01, 0.01, 0.0]),
        ContourTemplate([0.03, 0.04, 0.05, 0.02, 0.01], [0.01, 0.0, 0.02, 0.01, 0.0], degree=2),
    ]
    pk = np.array([[0.0, 0.1, 0.3], [0.4, -0.2, 0.1]])
    pf = pk + [[0.25, 0.05, -0.28], [0.2, 0.1, -0.02]]
    side = np.array([[0.1, 0.3, 1.0], [0.0, 0.0, 1.0]])
    dpk, dpf, dside = (rng.normal(size=(2, 3, 5)) for _ in range(3))
    n = 7
    uu = np.linspace(0.0, 1.0, n)
    d = np.stack([t.profiles(n)[0] for t in tpls])
    dd = np.stack([t.profiles(n)[1] for t in tpls])
    points, normals, na, dp_dx = chained_plane_contours(uu, d, dd, pk, pf, side, dpk, dpf, dside)
    assert points.shape == (2, 2, n, 3) and dp_dx.shape == (2, 2, n, 3, 5)
    for t, tpl in enumerate(tpls):
        c = tpl.evaluate(pk[t], pf[t], n, side=side[t])
        np.testing.assert_array_equal(tpl.profiles(n)[2], tpl.basis(uu))
        np.testing.assert_allclose(points[t], c.points, rtol=0, atol=1e-15)
        np.testing.assert_allclose(normals[t], c.normals, rtol=0, atol=1e-15)
        np.testing.assert_allclose(na[t], c.n_a, rtol=0, atol=1e-15)
        ref = c.dp_dpk @ dpk[t] + c.dp_dpf @ dpf[t] + c.dp_dside @ dside[t]
        np.testing.assert_allclose(dp_dx[t], ref, rtol=0, atol=1e-14 * np.abs(ref).max())


def test_chained_plane_contours_against_central_differences():
    t = ContourTemplate([0.02, 0.05, 0.04, 0.01], [0.0, 0.01, 0.01, 0.0])
    n, uu = 6, np.linspace(0.0, 1.0, 6)
    d, dd, _ = t.profiles(n)
    # end points and side vector as functions of 4 parameters
    A = np.random.default_rng(8).normal(size=(3, 3, 4))

    def parts(q):  # noqa: ANN001, ANN202
        return (
            np.array([0.0, 0.1, 0.3]) + A[0] @ q,
            np.array([0.25, 0.05, 0.02]) + A[1] @ q + 0.1 * np.sin(q[0]),
            np.array([0.1, 0.3, 1.0]) + A[2] @ q * q[1],
        )

    def f(q):  # noqa: ANN001, ANN202
        pk, pf, s = parts(q)
        return chained_plane_contours(uu, d[None], dd[None], pk[None], pf[None], s[None], *_d(q))[0]

    def _d(q):  # noqa: ANN001, ANN202
        from gaitfit.estimation.numdiff import central_difference

        return [central_difference(lambda v, i=i: parts(v)[i], q)[None] for i in range(3)]

    q0 = np.array([0.1, -0.2, 0.05, 0.3])
    dp_dx = chained_plane_contours(uu, d[None], dd[None], *(p[None] for p in parts(q0)), *_d(q0))[3]
    assert check_jacobian(f, dp_dx, q0) < 1e-6
    with pytest.raises(ValueError, match="differ"):
        pk = np.zeros((1, 3))
        chained_plane_contours(uu, d[None], dd[None], pk, pk, np.ones((1, 3)), *_d(q0))
    with pytest.raises(ValueError, match="parallel"):
        chained_plane_contours(uu, d[None], dd[None], pk, pk + 1, np.ones((1, 3)), *_d(q0))
