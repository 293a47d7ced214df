import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gaitfit.estimation.numdiff import check_jacobian
from gaitfit.geometry import (
    OPERATIONS,
    elementary,
    elementary_derivative,
    elementary_inverse,
    elementary_inverse_derivative,
    invert_rigid,
    transform_points,
)

values = st.floats(min_value=-3.0, max_value=3.0, allow_nan=False)


@pytest.mark.parametrize("op", OPERATIONS)
@given(v=values)
def test_inverse_is_inverse(op, v):
    if op.startswith("s"):
        v = 0.5 + abs(v)
    np.testing.assert_allclose(elementary(op, v) @ elementary_inverse(op, v), np.eye(4), atol=1e-12)


@pytest.mark.parametrize("op", OPERATIONS)
def test_derivatives_match_central_differences(op):
    rng = np.random.default_rng(1)
    for v in rng.uniform(0.3, 2.0, 5):
        f = lambda a: elementary(op, a[0])  # noqa: E731
        assert check_jacobian(f, lambda a: elementary_derivative(op, a[0])[..., None], [v]) < 1e-6
        g = lambda a: elementary_inverse(op, a[0])  # noqa: E731
        assert check_jacobian(g, lambda a: elementary_inverse_derivative(op, a[0])[..., None], [v]) < 1e-6


def test_tables_of_appendix_d():
    a = 0.3
    c, s = np.cos(a), np.sin(a)
    np.testing.assert_allclose(elementary("rx", a)[:3, :3], [[1, 0, 0], [0, c, -s], [0, s, c]])
    np.testing.assert_allclose(elementary("ry", a)[:3, :3], [[c, 0, s], [0, 1, 0], [-s, 0, c]])
    np.testing.assert_allclose(elementary("rz", a)[:3, :3], [[c, -s, 0], [s, c, 0], [0, 0, 1]])
    np.testing.assert_allclose(elementary("ty", 2.0)[:, 3], [0, 2, 0, 1])
    np.testing.assert_allclose(elementary("s", 2.0).diagonal(), [2, 2, 2, 1])


def test_vectorised_over_leading_axes():
    v = np.linspace(-1, 1, 6).reshape(2, 3)
    T = elementary("rz", v)
    assert T.shape == (2, 3, 4, 4)
    np.testing.assert_allclose(T[1, 2], elementary("rz", v[1, 2]))
    assert elementary_derivative("tx", v).shape == (2, 3, 4, 4)


def test_invert_rigid_and_transform_points():
    T = elementary("tx", 1.0) @ elementary("rz", 0.4) @ elementary("ry", -0.2) @ elementary("tz", 0.5)
    np.testing.assert_allclose(invert_rigid(T) @ T, np.eye(4), atol=1e-12)
    p = np.array([[0.1, 0.2, 0.3], [1.0, -1.0, 2.0]])
    back = transform_points(invert_rigid(T), transform_points(T, p))
    np.testing.assert_allclose(back, p, atol=1e-12)


def test_unknown_operation_is_rejected():
    with pytest.raises(ValueError, match="unknown elementary operation 'rw'"):
        elementary("rw", 0.0)
