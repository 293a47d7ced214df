"""The compiled image terms of the contour points (fit/contour_image.py) against numpy's expressions."""

from __future__ import annotations

import numpy as np

from gaitfit.fit.contour_image import contour_image_terms


def _normals(p: np.ndarray, hint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """np.gradient's tangent turned by 90°, normalised where longer than 1e-9, signed like the hint."""
    t = np.gradient(p, axis=-2)
    nrm = np.stack([-t[..., 1], t[..., 0]], axis=-1)
    ln = np.sqrt(nrm[..., 0] ** 2 + nrm[..., 1] ** 2)
    ok = np.isfinite(ln) & (ln > 1e-9)
    with np.errstate(invalid="ignore"):
        nrm = np.where(ok[..., None], nrm / np.where(ok, ln, 1.0)[..., None], np.nan)
        sign = np.sign(np.sum(nrm * hint, axis=-1))
    return nrm * np.where(sign == 0, 1.0, sign)[..., None], ok


def test_image_terms_equal_numpy() -> None:
    rng = np.random.default_rng(11)
    K, C, T, n, P, Pt = 3, 2, 2, 6, 9, 7
    S = C + T
    P_img = rng.uniform(0, 400, (K, S, 2, n, 2))
    P_img[0, 1, 0, 2] = P_img[0, 1, 0, 3] = P_img[0, 1, 0, 1]  # a point whose tangent vanishes
    P_img[1, 2, 1, 4] = np.nan  # a point without projection
    dp_dw = rng.normal(0, 500, (K, S, 2, n, 2, 3))
    lz = rng.uniform(0.5, 6, (K, S, 2, n))
    lz[2, 0, 1, :2] = -1.0  # behind the camera
    lz[2, 3, 0, 5] = -1.0
    W = rng.normal(size=(K, S, 2, n, 3))
    w_o, w_u, uu = rng.normal(size=(C, 3)), rng.normal(size=(C, 3)), np.linspace(0, 1, n)
    dw = rng.normal(size=(K, C, 2, n, 3, 8))
    d_axis = rng.normal(size=(C, 6, P - 3))  # the last 3 columns: radii
    bad = np.zeros((K, C), bool)
    bad[1, 1] = True
    t_normals = rng.normal(size=(T, 2, n, 3))
    t_normals[1, 0, :3] *= 1e-4  # nearly edge-on
    t_dp = rng.normal(size=(T, 2, n, 3, Pt))
    rc = np.array([[P - 3, P - 2], [P - 1, P - 1]])
    cs = np.array([800.0, 900.0, 1000.0])
    J, nrm, ok = contour_image_terms(
        P_img.copy(), dp_dw, lz, W, (w_o, w_u, uu, dw, d_axis, bad), (t_normals, t_dp), rc, cs, 0.25, P
    )
    # numpy: the outward directions, their images, the normals and the validity
    out = np.concatenate(
        [
            W[:, :C] - ((1 - uu)[:, None] * w_o[:, None] + uu[:, None] * w_u[:, None])[:, None],
            np.broadcast_to(t_normals, (K, T, 2, n, 3)),
        ],
        axis=1,
    )
    H = np.einsum("ksinrj,ksinj->ksinr", dp_dw, out)
    ref_n, ref_ok = _normals(P_img, H)
    ref_ok &= np.isfinite(P_img).all(axis=-1) & (lz > 0)
    hn = np.linalg.norm(H[:, C:], axis=-1)
    ref_ok[:, C:] &= hn >= 0.25 * cs[:, None, None, None] / lz[:, C:]
    ref_ok[:, :C] &= ~bad[..., None, None]
    ref_n[:, :C][bad] = np.nan
    ref_J = np.zeros((K, S, 2, n, 2, P))
    ref_J[:, :C, ..., : P - 3] = (dp_dw[:, :C] @ dw[..., :6]) @ d_axis[:, None, None]
    dp_dr = dp_dw[:, :C] @ dw[..., 6:]
    for c, (i_o, i_u) in enumerate(rc):
        ref_J[:, c, ..., i_o] += dp_dr[:, c, ..., 0]
        ref_J[:, c, ..., i_u] += dp_dr[:, c, ..., 1]
    ref_J[:, C:, ..., :Pt] = dp_dw[:, C:] @ t_dp
    ref_J[:, :C][bad] = 0.0
    np.testing.assert_array_equal(ok, ref_ok)
    assert not ok[0, 1, 0, 2] and not ok[1, 2, 1, 4] and not ok[2, 0, 1, :2].any() and not ok[1, 1].any()
    assert not ok[:, 3, 0, :3].any()  # the edge-on template points
    np.testing.assert_allclose(nrm[ok], ref_n[ok], rtol=0, atol=1e-13)
    assert np.isnan(nrm[~ok & np.isnan(ref_n[..., 0])]).all()
    np.testing.assert_allclose(J, ref_J, rtol=0, atol=1e-12 * np.abs(ref_J).max())


def test_image_terms_without_cones_or_templates() -> None:
    rng = np.random.default_rng(12)
    K, n = 2, 4
    for C, T in ((0, 1), (1, 0)):
        S = C + T
        args = (
            rng.uniform(0, 100, (K, S, 2, n, 2)),
            rng.normal(size=(K, S, 2, n, 2, 3)),
            np.ones((K, S, 2, n)),
        )
        cones = (np.zeros((C, 3)), np.ones((C, 3)), np.linspace(0, 1, n), rng.normal(size=(K, C, 2, n, 3, 8)),
                 rng.normal(size=(C, 6, 5)), np.zeros((K, C), bool))  # fmt: skip
        J, nrm, ok = contour_image_terms(
            *args, rng.normal(size=(K, S, 2, n, 3)), cones,
            (rng.normal(size=(T, 2, n, 3)), rng.normal(size=(T, 2, n, 3, 5))), np.zeros((0, 2), np.int64),
            np.ones(K), 0.0, 6,
        )  # fmt: skip
        assert J.shape == (K, S, 2, n, 2, 6) and nrm.shape == (K, S, 2, n, 2) and ok.all()
        assert np.all(J[..., 5] == 0)
