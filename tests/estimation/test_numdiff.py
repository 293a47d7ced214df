import numpy as np
import pytest

from gaitfit.errors import InputError
from gaitfit.estimation import central_difference, check_jacobian


def f_vec(x):
    return np.array([x[0] ** 2 * x[1], np.sin(x[1]) + x[2] ** 3, np.exp(0.5 * x[0])])


def jac_vec(x):
    return np.array(
        [
            [2 * x[0] * x[1], x[0] ** 2, 0.0],
            [0.0, np.cos(x[1]), 3 * x[2] ** 2],
            [0.5 * np.exp(0.5 * x[0]), 0.0, 0.0],
        ]
    )


def test_central_difference_matches_analytic():
    x = np.array([0.3, -1.2, 2.0])
    assert np.allclose(central_difference(f_vec, x), jac_vec(x), rtol=1e-8, atol=1e-9)


def test_quadratic_is_exact_up_to_rounding():
    # (F.3) is exact for polynomials of degree ≤ 2
    a = np.array([[1.0, 2.0], [3.0, -4.0]])
    x = np.array([0.7, -0.2])
    J = central_difference(lambda z: z @ a @ z, x, step=0.1)
    assert np.allclose(J, (a + a.T) @ x, atol=1e-12)


def test_per_component_steps_and_matrix_valued_f():
    x = np.array([1.0, 2.0])
    J = central_difference(lambda z: np.outer(z, z), x, step=np.array([1e-3, 1e-5]))
    assert J.shape == (2, 2, 2)
    expected = np.zeros((2, 2, 2))
    for j in range(2):
        e = np.eye(2)[j]
        expected[..., j] = np.outer(e, x) + np.outer(x, e)
    assert np.allclose(J, expected, atol=1e-8)


def test_does_not_modify_x():
    x = np.array([0.3, -1.2, 2.0])
    x_copy = x.copy()
    central_difference(f_vec, x)
    assert np.array_equal(x, x_copy)


def test_check_jacobian_small_for_correct_and_large_for_wrong():
    x = np.array([0.3, -1.2, 2.0])
    assert check_jacobian(f_vec, jac_vec, x) < 1e-8
    assert check_jacobian(f_vec, jac_vec(x), x) < 1e-8
    wrong = jac_vec(x)
    wrong[1, 2] *= -1
    assert check_jacobian(f_vec, wrong, x) > 0.1


def test_bad_input_names_argument():
    with pytest.raises(InputError, match="step"):
        central_difference(f_vec, np.zeros(3), step=np.ones(2))
    with pytest.raises(InputError, match="step"):
        central_difference(f_vec, np.zeros(3), step=0.0)
    with pytest.raises(InputError, match="x"):
        central_difference(f_vec, np.zeros((3, 1)))
    with pytest.raises(InputError, match="jac"):
        check_jacobian(f_vec, np.zeros((3, 2)), np.zeros(3))
