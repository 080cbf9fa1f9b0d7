"""The collocation schemes as data, against their textbook values (Lobatto IIIA, Radau IIA)."""

from __future__ import annotations

from math import comb, sqrt

import numpy as np
import pytest
from numpy.polynomial import polynomial as P

from planner.transcription import HERMITE_SIMPSON, TRAPEZOIDAL, get_scheme, radau
from planner.transcription.base import bernstein_from_monomial, lagrange_basis

SCHEMES = [TRAPEZOIDAL, HERMITE_SIMPSON, radau(1), radau(2), radau(3), radau(5)]


def test_scheme_names_resolve_and_bad_ones_are_refused():
    assert get_scheme("trapezoidal") is TRAPEZOIDAL and get_scheme("hermite_simpson") is HERMITE_SIMPSON
    assert get_scheme("radau", 4).name == "radau4" and get_scheme("radau7").name == "radau7"
    assert get_scheme("radau").points == radau(3).points  # the default degree is 3
    for bad in ("euler", "radau", "radaux"):
        if bad != "radau":
            with pytest.raises(ValueError):
                get_scheme(bad)
    for degree in (0, 10):
        with pytest.raises(ValueError):
            radau(degree)



def test_an_unknown_method_is_refused_by_its_name():
    """"euler", "radaux" and "gauss5" (six characters ending in a digit, like "radau5") are refused
    as unknown transcriptions, naming the method.  Rules out a name that merely ends in digits
    taken for a Radau degree, a crash on a non-numeric degree, and a refusal that does not say
    which name it refuses."""
    for bad in ("euler", "radaux", "gauss5"):
        with pytest.raises(ValueError, match=f"^unknown transcription '{bad}'$"):
            get_scheme(bad)

def test_radau_points_are_the_radau_iia_nodes():
    assert np.allclose(radau(1).points, [1.0])
    assert np.allclose(radau(2).points, [1 / 3, 1.0])
    assert np.allclose(radau(3).points, [(4 - sqrt(6)) / 10, (4 + sqrt(6)) / 10, 1.0])
    assert [radau(d).order for d in (1, 2, 3)] == [1, 3, 5] and not radau(2).includes_start
    assert TRAPEZOIDAL.order == 2 and HERMITE_SIMPSON.order == 4 and HERMITE_SIMPSON.includes_start


@pytest.mark.parametrize("scheme", SCHEMES, ids=lambda s: s.name)
def test_lagrange_basis_is_one_at_its_point_and_zero_at_the_others(scheme):
    c = np.asarray(scheme.points)
    values = np.array([[P.polyval(ci, row) for ci in c] for row in scheme.basis])
    assert np.allclose(values, np.eye(len(c)), atol=1e-12)
    assert scheme.basis.shape == (len(c), len(c))


def test_quadrature_weights_are_trapezoid_simpson_and_radau():
    assert np.allclose(TRAPEZOIDAL.quadrature_weights, [0.5, 0.5])
    assert np.allclose(HERMITE_SIMPSON.quadrature_weights, [1 / 6, 2 / 3, 1 / 6])
    assert np.allclose(radau(2).quadrature_weights, [3 / 4, 1 / 4])
    assert np.allclose(radau(3).quadrature_weights, [(16 - sqrt(6)) / 36, (16 + sqrt(6)) / 36, 1 / 9])


def test_integration_matrices_are_the_butcher_tables():
    """Lobatto IIIA (trapezoidal, Hermite–Simpson) and Radau IIA-2: A[i, j] = int_0^c_i l_j."""
    assert np.allclose(TRAPEZOIDAL.integration_matrix, [[0.5, 0.5]])
    assert np.allclose(HERMITE_SIMPSON.integration_matrix, [[5 / 24, 1 / 3, -1 / 24], [1 / 6, 2 / 3, 1 / 6]])
    assert np.allclose(radau(2).integration_matrix, [[5 / 12, -1 / 12], [3 / 4, 1 / 4]])
    assert np.allclose(TRAPEZOIDAL.state_points, [0, 1]) and np.allclose(radau(2).state_points, [0, 1 / 3, 1])
    assert HERMITE_SIMPSON.new_points_per_interval == 2 and radau(3).new_points_per_interval == 3


@pytest.mark.parametrize("scheme", SCHEMES, ids=lambda s: s.name)
def test_quadrature_is_exact_to_the_schemes_degree(scheme):
    """Trapezoid: degree 1; Simpson: 3; Radau with d points: 2d - 2."""
    exact_to = {"trapezoidal": 1, "hermite_simpson": 3}.get(scheme.name, 2 * scheme.n_points - 2)
    c = np.asarray(scheme.points)
    for k in range(exact_to + 1):
        assert scheme.quadrature_weights @ c**k == pytest.approx(1 / (k + 1), abs=1e-12), k
    assert scheme.quadrature_weights @ c ** (exact_to + 1) != pytest.approx(1 / (exact_to + 2), abs=1e-9)


def test_bernstein_matrix_has_the_binomial_entries():
    """b_i = sum_{k <= i} C(i, k) / C(n, k) a_k (monomial a to Bernstein b on [0, 1])."""
    for n in (1, 2, 3, 5):
        B = bernstein_from_monomial(n)
        assert B.shape == (n + 1, n + 1)
        for i in range(n + 1):
            for k in range(n + 1):
                assert B[i, k] == pytest.approx(comb(i, k) / comb(n, k) if k <= i else 0.0)


def _bernstein_eval(b, s):
    n = len(b) - 1
    return sum(b[i] * comb(n, i) * s**i * (1 - s) ** (n - i) for i in range(n + 1))


@pytest.mark.parametrize("scheme", SCHEMES, ids=lambda s: s.name)
def test_bernstein_coefficients_reproduce_the_control_and_state_polynomials(scheme):
    rng = np.random.default_rng(len(scheme.name))
    vals = rng.normal(size=scheme.n_points)
    b = scheme.bernstein_of_values() @ vals
    coef = scheme.basis.T @ vals  # the Lagrange polynomial through the values, monomial
    e, D = scheme.bernstein_of_state()
    x0, h = 0.7, 0.3
    bx = e * x0 + h * (D @ vals)
    for s in np.linspace(0, 1, 7):
        assert _bernstein_eval(b, s) == pytest.approx(P.polyval(s, coef), abs=1e-12)
        state = x0 + h * sum(vals[j] * P.polyval(s, scheme.integrated_basis[j]) for j in range(scheme.n_points))
        assert _bernstein_eval(bx, s) == pytest.approx(state, abs=1e-12)
    assert np.allclose(e, 1.0)


def test_hermite_simpsons_middle_bernstein_coefficient_bounds_the_overshoot():
    """Values (1, 1, -1) at 0, 1/2, 1: the quadratic peaks at 1.25; its Bernstein coefficients are
    (1, 2, -1), so bounding them by 1 forbids it, and (1, 0, -1) (a straight line) is allowed."""
    B = HERMITE_SIMPSON.bernstein_of_values()
    assert np.allclose(B @ [1.0, 1.0, -1.0], [1.0, 2.0, -1.0])
    assert np.allclose(B @ [1.0, 0.0, -1.0], [1.0, 0.0, -1.0])


def test_lagrange_basis_of_two_points_is_linear_interpolation():
    assert np.allclose(lagrange_basis(np.array([0.0, 1.0])), [[1.0, -1.0], [0.0, 1.0]])
    assert np.allclose(lagrange_basis(np.array([0.25, 0.75])), [[1.5, -2.0], [-0.5, 2.0]])
