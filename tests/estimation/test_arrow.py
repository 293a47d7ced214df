import numpy as np
import pytest
import scipy.linalg as sla

from gaitfit.estimation import arrow as arrow_module
from gaitfit.estimation.arrow import ArrowSystem, band_inverse_blocks

# --- helpers -------------------------------------------------------------------------------------


def random_band_spd(n, w, rng, spread=0.0):
    """A random SPD matrix of lower bandwidth w (diagonally dominant), optionally badly scaled."""
    D = np.zeros((n, n))
    for k in range(1, min(w, n - 1) + 1):
        d = rng.normal(size=n - k)
        D += np.diag(d, -k) + np.diag(d, k)
    D += np.diag(np.abs(D).sum(axis=1) + rng.uniform(0.5, 2.0, n))
    s = 10.0 ** rng.uniform(-spread, spread, n)
    return D * np.outer(s, s)


def to_lower_band(D, w):
    n = D.shape[0]
    Db = np.zeros((w + 1, n))
    for k in range(w + 1):
        Db[k, : max(n - k, 0)] = np.diag(D, -k)
    return Db


def random_arrow(g, F, L, rng, spread=2.0):
    """A dense SPD arrowhead matrix [[A, B], [Bᵀ, D]] with D of bandwidth 2L, and a right-hand side."""
    nl = F * L
    w = 2 * L
    D = random_band_spd(nl, w, rng)
    B = 0.3 * rng.normal(size=(g, nl))
    # A large enough that the whole matrix is SPD: A − B·D⁻¹·Bᵀ ≻ 0
    S0 = B @ np.linalg.solve(D, B.T)
    G = rng.normal(size=(g, g))
    A = S0 + G @ G.T + g * np.eye(g)
    N = np.block([[A, B], [B.T, D]])
    s = 10.0 ** rng.uniform(-spread, spread, g + nl)  # very different column scales
    N = N * np.outer(s, s)
    n = rng.normal(size=g + nl) * s
    assert np.all(np.linalg.eigvalsh(N / np.outer(s, s)) > 0)
    return N, n


def build(N, n, g, F, L, dummy):
    """The ArrowSystem of the dense (N, n): frame blocks via add_frame_blocks, the rest via add_band."""
    nl = F * L
    sys_ = ArrowSystem.zeros(g, F, L, dummy)
    A, B, D = N[:g, :g], N[:g, g:], N[g:, g:]
    Bgl = np.stack([B[:, t * L : (t + 1) * L] for t in range(F)])  # (F, g, L)
    Dll = np.stack([D[t * L : (t + 1) * L, t * L : (t + 1) * L] for t in range(F)])
    sys_.add_frame_blocks(A, Bgl, Dll, n[:g], n[g:].reshape(F, L))
    # off-diagonal frame blocks of the band, lower triangle only, in two batches
    i, j = np.tril_indices(nl, -1)
    off = (i // L != j // L) & (i - j <= 2 * L)
    i, j = i[off], j[off]
    half = i.size // 2
    sys_.add_band(i[:half], j[:half], D[i[:half], j[:half]])
    sys_.add_band(j[half:], i[half:], D[i[half:], j[half:]])  # the upper order means the same entry
    return sys_


# --- band_inverse_blocks -------------------------------------------------------------------------


@pytest.mark.parametrize(("L", "F"), [(1, 9), (1, 2), (2, 7), (3, 6), (4, 5), (2, 1)])
def test_band_inverse_blocks_equal_dense_inverse(L, F):
    rng = np.random.default_rng(100 + 10 * L + F)
    n, w = F * L, 2 * L
    D = random_band_spd(n, w, rng, spread=1.5)
    c = sla.cholesky_banded(to_lower_band(D, w), lower=True)
    Z = band_inverse_blocks(c, L)
    Q = np.linalg.inv(D)
    assert Z.shape == (F, L, L)
    for t in range(F):
        blk = Q[t * L : (t + 1) * L, t * L : (t + 1) * L]
        np.testing.assert_allclose(Z[t], blk, rtol=1e-10, atol=1e-10 * np.abs(blk).max())
        np.testing.assert_array_equal(Z[t], Z[t].T)


def test_band_inverse_blocks_wider_band_than_needed():
    """A factor stored with more band rows than the matrix has (zeros) gives the same blocks."""
    rng = np.random.default_rng(101)
    L, F = 2, 8
    D = random_band_spd(F * L, 2, rng)
    Q = np.linalg.inv(D)
    for w in (2, 5, 9):
        c = sla.cholesky_banded(to_lower_band(D, w), lower=True)
        Z = band_inverse_blocks(c, L)
        for t in range(F):
            np.testing.assert_allclose(Z[t], Q[2 * t : 2 * t + 2, 2 * t : 2 * t + 2], rtol=1e-10, atol=1e-12)


def test_band_inverse_blocks_empty():
    assert band_inverse_blocks(np.zeros((3, 0)), 1).shape == (0, 1, 1)


# --- band_inverse_blocks: the block-diagonal fast path -------------------------------------------


def random_block_diagonal_spd(F, L, rng):
    blocks = []
    for _ in range(F):
        M = rng.normal(size=(L, L))
        s = 10.0 ** rng.uniform(-1.0, 1.0, L)
        blocks.append((M @ M.T + L * np.eye(L)) * np.outer(s, s))
    return sla.block_diag(*blocks)


def assert_diagonal_blocks(Z, D, L):
    Q = np.linalg.inv(D)
    F = D.shape[0] // L
    assert Z.shape == (F, L, L)
    for t in range(F):
        blk = Q[t * L : (t + 1) * L, t * L : (t + 1) * L]
        np.testing.assert_allclose(Z[t], blk, rtol=1e-10, atol=1e-10 * np.abs(blk).max())


@pytest.mark.parametrize(("F", "L"), [(7, 1), (6, 2), (5, 3), (4, 4), (1, 3)])
def test_band_inverse_blocks_of_a_block_diagonal_matrix_equal_the_dense_inverse(F, L):
    D = random_block_diagonal_spd(F, L, np.random.default_rng(10 * F + L))
    c = sla.cholesky_banded(to_lower_band(D, L - 1), lower=True)
    assert not arrow_module._couples_blocks(c, L)  # the fast path
    assert_diagonal_blocks(band_inverse_blocks(c, L), D, L)


@pytest.mark.parametrize(("F", "L", "w"), [(6, 2, 1), (5, 3, 2), (4, 4, 3), (3, 3, 1), (3, 4, 1)])
def test_band_inverse_blocks_of_a_narrow_band_coupling_frames_take_the_recursion(F, L, w, monkeypatch):
    """w < L but D[i + k, i] crosses block borders: not block-diagonal, however narrow the band
    (below L − 1 the band is widened by zero diagonals for the recursion)."""
    rng = np.random.default_rng(20 * F + L + w)
    D = np.zeros((F * L, F * L))
    for k in range(1, w + 1):
        d = rng.uniform(0.3, 0.9, F * L - k) * rng.choice([-1.0, 1.0], F * L - k)
        D += np.diag(d, -k) + np.diag(d, k)
    D += np.diag(np.abs(D).sum(axis=1) + rng.uniform(0.5, 2.0, F * L))
    c = sla.cholesky_banded(to_lower_band(D, w), lower=True)
    assert arrow_module._couples_blocks(c, L)
    Z = band_inverse_blocks(c, L)
    assert_diagonal_blocks(Z, D, L)
    # the routing matters: the block-diagonal formula would be wrong here
    monkeypatch.setattr(arrow_module, "_couples_blocks", lambda c, L: False)
    wrong = band_inverse_blocks(c, L)
    assert not np.allclose(wrong, Z, rtol=1e-6, atol=0.0)


# --- ArrowSystem ---------------------------------------------------------------------------------


def test_zeros_shapes():
    s = ArrowSystem.zeros(4, 5, 3, np.zeros(15, bool))
    assert s.A.shape == (4, 4) and s.B.shape == (4, 15) and s.Db.shape == (7, 15)
    assert s.bg.shape == (4,) and s.bl.shape == (15,)
    assert s.bandwidth == 6  # 2L: the same unknown two frames away


@pytest.mark.parametrize(("g", "F", "L"), [(5, 8, 1), (7, 6, 2), (4, 5, 3), (1, 4, 2)])
@pytest.mark.parametrize("mu", [0.0, 1e-3, 0.5])
def test_solve_equals_dense(g, F, L, mu):
    rng = np.random.default_rng(200 + g + 10 * F + 100 * L)
    N, n = random_arrow(g, F, L, rng)
    sys_ = build(N, n, g, F, L, np.zeros(F * L, bool))
    # the assembled matrix is the dense one
    np.testing.assert_allclose(sys_.A, N[:g, :g], rtol=1e-14)
    np.testing.assert_allclose(sys_.B, N[:g, g:], rtol=1e-14)
    np.testing.assert_allclose(sys_.Db, to_lower_band(N[g:, g:], 2 * L), rtol=1e-14)
    sys_.finish()
    dg, dl = sys_.solve(mu)
    ref = np.linalg.solve(N + mu * np.diag(np.diag(N)), n)
    np.testing.assert_allclose(dg, ref[:g], rtol=1e-9, atol=1e-9 * np.abs(ref[:g]).max())
    np.testing.assert_allclose(dl, ref[g:], rtol=1e-9, atol=1e-9 * np.abs(ref[g:]).max())


def test_scaled_system_has_unit_diagonal():
    rng = np.random.default_rng(201)
    g, F, L = 3, 5, 2
    N, n = random_arrow(g, F, L, rng)
    sys_ = build(N, n, g, F, L, np.zeros(F * L, bool))
    sys_.finish()
    As, Bs, Dbs, sg, sl = sys_.scaled(0.25)
    np.testing.assert_allclose(np.concatenate([sg, sl]), np.sqrt(np.diag(N)), rtol=1e-14)
    np.testing.assert_allclose(np.diag(As), 1.25, rtol=1e-13)
    np.testing.assert_allclose(Dbs[0], 1.25, rtol=1e-13)
    s = np.sqrt(np.diag(N))
    Ns = N / np.outer(s, s)
    np.testing.assert_allclose(Bs, Ns[:g, g:], rtol=1e-12)
    np.testing.assert_allclose(Dbs[1:], to_lower_band(Ns[g:, g:], 2 * L)[1:], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("mu", [0.0, 1e-2])
def test_dummy_slots_get_zero_step_and_do_not_couple(mu):
    rng = np.random.default_rng(202)
    g, F, L = 4, 7, 3
    N, n = random_arrow(g, F, L, rng)
    dummy = np.zeros(F * L, bool)
    dummy[[3 * L + L - 1, 0, F * L - 1]] = True  # a frame's last slot, the very first and the very last
    keep = np.concatenate([np.ones(g, bool), ~dummy])
    sys_ = build(N, n, g, F, L, dummy)
    sys_.finish()
    dg, dl = sys_.solve(mu)
    np.testing.assert_array_equal(dl[dummy], 0.0)
    Nk = N[np.ix_(keep, keep)]
    ref = np.linalg.solve(Nk + mu * np.diag(np.diag(Nk)), n[keep])
    got = np.concatenate([dg, dl[~dummy]])
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
    # finish left the dummies inert: no coupling, unit diagonal, zero right-hand side
    idx = np.flatnonzero(dummy)
    np.testing.assert_array_equal(sys_.B[:, idx], 0.0)
    np.testing.assert_array_equal(sys_.bl[idx], 0.0)
    np.testing.assert_array_equal(sys_.Db[0, idx], 1.0)
    for k in range(1, sys_.bandwidth + 1):
        np.testing.assert_array_equal(sys_.Db[k, idx], 0.0)
        np.testing.assert_array_equal(sys_.Db[k, idx[idx >= k] - k], 0.0)
    # whatever the dummies' rows held before, the step is the same
    N2, n2 = N.copy(), n.copy()
    rows = g + idx
    N2[rows, :] *= 3.0
    N2[:, rows] *= 3.0
    n2[rows] = 1e3
    sys2 = build(N2, n2, g, F, L, dummy)
    sys2.finish()
    dg2, dl2 = sys2.solve(mu)
    np.testing.assert_allclose(dg2, dg, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(dl2, dl, rtol=1e-12, atol=1e-15)


def test_add_band_is_symmetric_and_accumulates():
    s = ArrowSystem.zeros(1, 4, 2, np.zeros(8, bool))
    s.add_band(np.array([5, 2, 2, 3]), np.array([2, 5, 2, 3]), np.array([1.0, 2.0, 0.5, 0.25]))
    assert s.Db[3, 2] == 3.0  # D[5, 2] from both orders
    assert s.Db[0, 2] == 0.5 and s.Db[0, 3] == 0.25
    assert np.count_nonzero(s.Db) == 3


def test_add_band_rejects_entries_outside_the_band():
    L = 2
    s = ArrowSystem.zeros(2, 5, L, np.zeros(10, bool))
    before = s.Db.copy()
    with pytest.raises(ValueError, match="band"):
        s.add_band(np.array([0, 3 * L]), np.array([0, 0]), np.array([1.0, 1.0]))
    with pytest.raises(ValueError, match="band"):
        s.add_band(np.array([1]), np.array([1 + 3 * L]), np.array([1.0]))
    np.testing.assert_array_equal(s.Db, before)  # nothing added on error
    s.add_band(np.array([2 * L]), np.array([0]), np.array([1.0]))  # the widest entry is fine
    assert s.Db[2 * L, 0] == 1.0


def test_solve_without_local_unknowns():
    rng = np.random.default_rng(203)
    G = rng.normal(size=(4, 4))
    A = G @ G.T + np.eye(4)
    s = ArrowSystem.zeros(4, 6, 0, np.zeros(0, bool))
    s.add_frame_blocks(A, np.zeros((6, 4, 0)), np.zeros((6, 0, 0)), np.arange(4.0), np.zeros((6, 0)))
    s.finish()
    dg, dl = s.solve(0.1)
    assert dl.shape == (0,)
    np.testing.assert_allclose(dg, np.linalg.solve(A + 0.1 * np.diag(np.diag(A)), np.arange(4.0)), rtol=1e-12)


def test_solve_without_global_unknowns_keeps_the_dummy_slots_still():
    """g = 0: the frames' step is the dense solve of the unknowns' block, zero at the dummy slot."""
    dummy = np.array([False, True, False, False])
    system = ArrowSystem.zeros(0, 2, 2, dummy, bandwidth=1)
    system.Db[0] = [2.0, 3.0, 2.5, 4.0]
    system.Db[1, :3] = [0.5, 0.7, -0.4]
    system.bl[:] = [1.0, 2.0, -1.0, 0.5]
    system.finish()
    dg, dl = system.solve(0.0)
    keep = np.flatnonzero(~dummy)
    D = np.diag(system.Db[0]) + np.diag(system.Db[1, :3], -1) + np.diag(system.Db[1, :3], 1)
    assert dg.shape == (0,)
    assert dl[1] == 0.0
    np.testing.assert_allclose(dl[keep], np.linalg.solve(D[np.ix_(keep, keep)], system.bl[keep]), rtol=1e-12)


def test_solve_raises_if_not_positive_definite():
    g, F, L = 2, 4, 1
    s = ArrowSystem.zeros(g, F, L, np.zeros(F, bool))
    s.add_frame_blocks(np.eye(g), np.zeros((F, g, L)), -np.ones((F, L, L)), np.zeros(g), np.zeros((F, L)))
    s.finish()
    with pytest.raises(np.linalg.LinAlgError):
        s.solve(0.0)
