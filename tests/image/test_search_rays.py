import numpy as np
import pytest

from gaitfit.errors import InputError
from gaitfit.estimation import contour_rows
from gaitfit.image.search_rays import EdgeMatches, search_edges

H, W = 240, 320


def _rect_mask() -> np.ndarray:
    """Foreground rows 60..179, cols 100..219: borders at x = 99.5, 219.5, y = 59.5, 179.5."""
    m = np.zeros((H, W), dtype=bool)
    m[60:180, 100:220] = True
    return m


def test_rectangle_subpixel_inside_and_outside_axis_and_oblique():
    m = _rect_mask()
    rng = np.random.default_rng(3)
    a = rng.uniform(-12.0, 12.0, 400)
    a[:4] = [0.0, 0.25, -0.25, 11.9]
    theta = rng.uniform(-0.7, 0.7, 400)  # up to 40° between ray and border normal
    theta[:4] = 0.0
    # left border x = 99.5, outward normal ~ (-1, 0); edge points well away from the corners
    n = np.c_[-np.cos(theta), np.sin(theta)]
    edge = np.c_[np.full(400, 99.5), rng.uniform(85.0, 155.0, 400)]
    p = edge - a[:, None] * n
    r = search_edges(m, p, n)
    assert isinstance(r, EdgeMatches) and len(r) == 400
    assert r.found.all()
    np.testing.assert_allclose(r.distance, a, atol=0.05)
    np.testing.assert_allclose(r.targets, edge, atol=0.05)
    assert (r.n_candidates == 1).all()
    np.testing.assert_allclose(r.strength[:4], 1.0, atol=1e-9)  # perpendicular ray over a sharp edge

    # the other three borders, axis-aligned normals
    for edge_pt, nn in [
        ((219.5, 120.0), (1.0, 0.0)),
        ((160.0, 59.5), (0.0, -1.0)),
        ((160.0, 179.5), (0.0, 1.0)),
    ]:
        nn = np.broadcast_to(np.asarray(nn), (50, 2))
        aa = np.linspace(-14.0, 14.0, 50)
        pp = np.asarray(edge_pt) - aa[:, None] * nn
        rr = search_edges(m, pp, nn)
        np.testing.assert_allclose(rr.distance, aa, atol=0.05)


def test_antialiased_disc_subpixel():
    cx, cy, r0 = 160.3, 119.6, 80.37
    yy, xx = np.mgrid[:H, :W]
    rad = np.hypot(xx - cx, yy - cy)
    # soft (blurred) mask whose 0.5 level is the circle r = r0; the 3 px wide ramp is linear over every
    # pixel cell next to the level line, so bilinear interpolation reproduces it
    m = np.clip(0.5 + (r0 - rad) / 3.0, 0.0, 1.0)
    rng = np.random.default_rng(7)
    ang = rng.uniform(0.0, 2 * np.pi, 1000)
    n = np.c_[np.cos(ang), np.sin(ang)]
    a = rng.uniform(-12.0, 12.0, 1000)
    p = np.c_[cx, cy] + (r0 - a)[:, None] * n
    r = search_edges(m.astype(np.float32), p, n, radius_px=15.0)
    assert r.found.all()
    assert np.max(np.abs(r.distance - a)) < 0.05
    np.testing.assert_allclose(np.hypot(*(r.targets - [cx, cy]).T), r0, atol=0.05)


def test_binary_disc_within_rasterisation():
    cx, cy, r0 = 160.0, 120.0, 70.0
    yy, xx = np.mgrid[:H, :W]
    m = np.hypot(xx - cx, yy - cy) < r0
    ang = np.linspace(0.0, 2 * np.pi, 360, endpoint=False)
    n = np.c_[np.cos(ang), np.sin(ang)]
    p = np.c_[cx, cy] + (r0 - 5.0) * n
    r = search_edges(m, p, n)
    assert r.found.all()
    assert np.max(np.abs(r.distance - 5.0)) < 0.75  # staircase of the pixel grid


def _two_bars() -> np.ndarray:
    """Left bar cols 100..129 (right border 129.5), right bar cols 150..179 (left border 149.5)."""
    m = np.zeros((H, W), dtype=np.uint8)
    m[20:220, 100:130] = 255
    m[20:220, 150:180] = 255
    return m


def test_expected_sign_separates_the_two_legs():
    m = _two_bars()
    # model edge of the right bar's left border, outward normal pointing left; the model point lies in
    # the gap, nearer to the left bar's right border (6.5 px) than to the right bar's left border (13.5 px)
    p = np.array([[136.0, 120.0]])
    n = np.array([[-1.0, 0.0]])
    r = search_edges(m, p, n, radius_px=15.0)
    assert r.found[0]
    np.testing.assert_allclose(r.distance, [-13.5], atol=1e-9)
    np.testing.assert_allclose(r.targets, [[149.5, 120.0]], atol=1e-9)
    assert r.n_candidates[0] == 1
    # the nearer edge has the opposite sign
    r_rev = search_edges(m, p, n, radius_px=15.0, expected="out_to_in")
    np.testing.assert_allclose(r_rev.distance, [6.5], atol=1e-9)
    r_any = search_edges(m, p, n, radius_px=15.0, expected="either")
    np.testing.assert_allclose(r_any.distance, [6.5], atol=1e-9)
    assert r_any.n_candidates[0] == 2


def test_several_candidates_nearest_and_strongest():
    m = _two_bars()
    # outward normal pointing left: in->out crossings at both bars' left borders 99.5 and 149.5
    p = np.array([[140.0, 120.0]])
    n = np.array([[-1.0, 0.0]])
    r = search_edges(m, p, n, radius_px=45.0)
    assert r.n_candidates[0] == 2
    np.testing.assert_allclose(r.distance, [-9.5], atol=1e-9)  # nearest: |a| smallest
    grad = np.zeros((H, W, 2))
    grad[:, 95:105, 0] = -40.0  # strong image gradient at the far edge x = 99.5
    grad[:, 145:155, 0] = 10.0
    r_s = search_edges(m, p, n, radius_px=45.0, gradient=grad, choose="strongest")
    np.testing.assert_allclose(r_s.distance, [40.5], atol=1e-9)
    np.testing.assert_allclose(r_s.strength, [40.0], atol=1e-9)  # |n·∇I|
    r_n = search_edges(m, p, n, radius_px=45.0, gradient=grad)
    np.testing.assert_allclose(r_n.strength, [10.0], atol=1e-9)
    r_mag = search_edges(m, p, n, radius_px=45.0, gradient=np.abs(grad[..., 0]), choose="strongest")
    np.testing.assert_allclose(r_mag.distance, [40.5], atol=1e-9)


def test_no_edge_within_radius():
    m = _rect_mask()
    p = np.array([[160.0, 120.0], [20.0, 20.0], [99.5 + 20.0, 120.0]])  # deep inside, far outside, 20 px
    n = np.array([[-1.0, 0.0], [1.0, 0.0], [-1.0, 0.0]])
    r = search_edges(m, p, n, radius_px=15.0)
    assert not r.found.any()
    assert np.isnan(r.distance).all() and np.isnan(r.targets).all() and np.isnan(r.strength).all()
    assert (r.n_candidates == 0).all()
    r2 = search_edges(np.zeros((H, W), dtype=bool), p, n)
    assert not r2.found.any()


def test_rays_leaving_the_image_count_as_background():
    m = np.zeros((H, W), dtype=bool)
    m[:, :50] = True  # foreground touching the left image border
    p = np.array([[5.0, 100.0], [W - 3.0, 10.0], [-30.0, 100.0], [np.nan, 5.0]])
    n = np.array([[-1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    r = search_edges(m, p, n, radius_px=10.0)
    np.testing.assert_allclose(r.distance[0], 5.5, atol=1e-9)  # edge at x = -0.5
    np.testing.assert_allclose(r.targets[0], [-0.5, 100.0], atol=1e-9)
    np.testing.assert_array_equal(r.found, [True, False, False, False])
    # full-image foreground: the only in->out edge is half a pixel beyond the last pixel centre
    full = np.ones((H, W), dtype=np.float64)
    r_full = search_edges(full, [[W - 4.0, 50.0], [50.0, 2.0]], [[1.0, 0.0], [0.0, -1.0]])
    np.testing.assert_allclose(r_full.targets, [[W - 0.5, 50.0], [50.0, -0.5]], atol=1e-9)


def test_mask_dtypes_agree_and_normals_are_normalised():
    m = _rect_mask()
    rng = np.random.default_rng(1)
    p = np.c_[rng.uniform(90, 110, 100), rng.uniform(80, 160, 100)]
    n = np.c_[-np.ones(100), rng.uniform(-0.5, 0.5, 100)]
    ref = search_edges(m, p, n / np.hypot(*n.T)[:, None])
    for mk in (
        m.astype(np.uint8),
        m.astype(np.uint8) * 255,
        m.astype(np.int32),
        m.astype(np.float32),
        m * 1.0,
    ):
        r = search_edges(mk, p, 3.0 * n)
        np.testing.assert_allclose(r.distance, ref.distance, atol=1e-9)
    r_step = search_edges(m, p, n, radius_px=15.0, step_px=0.25)
    np.testing.assert_allclose(r_step.distance, ref.distance, atol=1e-9)


def test_targets_feed_contour_rows():
    m = _rect_mask()
    a = np.array([-3.25, 0.5, 7.0])
    n = np.array([[-1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])
    edge = np.array([[99.5, 100.0], [99.5, 130.0], [150.0, 179.5]])
    p = edge - a[:, None] * n
    r = search_edges(m, p, n)
    rows = contour_rows(p, np.zeros((3, 2, 1)), r.targets, n, 0.7, [0])
    np.testing.assert_allclose(rows.r, a, atol=1e-9)  # a_i = n_iᵀ(z_i − p_i) (6.8)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"mask": np.zeros((4, 5, 3))}, "mask"),
        ({"mask": np.zeros(10)}, "mask"),
        ({"mask": np.zeros((0, 5))}, "mask"),
        ({"mask": np.zeros((H, W), dtype=complex)}, "mask"),
        ({"points": np.zeros((3, 3))}, "points"),
        ({"points": np.zeros(2)}, "points"),
        ({"normals": np.ones((2, 2))}, "normals"),
        ({"normals": np.zeros((3, 2))}, "normals"),
        ({"normals": np.ones((3, 3))}, "normals"),
        ({"radius_px": 0.0}, "radius_px"),
        ({"radius_px": np.nan}, "radius_px"),
        ({"step_px": 0.0}, "step_px"),
        ({"step_px": 100.0}, "step_px"),
        ({"expected": "inwards"}, "expected"),
        ({"choose": "best"}, "choose"),
        ({"gradient": np.zeros((H, W, 3))}, "gradient"),
        ({"gradient": np.zeros((10, 10))}, "gradient"),
    ],
)
def test_bad_input_names_the_argument(kwargs, name):
    args = {"mask": _rect_mask(), "points": np.zeros((3, 2)), "normals": np.ones((3, 2))}
    args.update(kwargs)
    with pytest.raises(ValueError, match=name) as exc:
        search_edges(**args)
    assert isinstance(exc.value, InputError)
