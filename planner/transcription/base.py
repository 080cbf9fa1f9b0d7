"""The one interface of every collocation scheme.

All three schemes are collocation on each mesh interval ``[t_k, t_k + h]`` with local time
``s in [0, 1]``: the state derivative is the Lagrange polynomial through the dynamics values
``f_j`` at the scheme's points ``c_j``, so the state is

    x(s) = x_k + h * sum_j f_j * integral_0^s l_j(r) dr

and the collocation conditions are that this holds at every point.  Trapezoidal (points 0, 1)
and Hermite–Simpson (0, 1/2, 1: the separated form) are the Lobatto IIIA methods with 2 and 3
points; Legendre–Gauss–Radau (``degree`` points ending at 1) is Radau IIA.  The same polynomials
give the interpolation of the result (quadratic state / linear control for trapezoidal, cubic
state / quadratic control for Hermite–Simpson, as in Kelly 2017), so what is returned is the
scheme's own trajectory and not a generic spline.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from math import comb

import numpy as np
from numpy.polynomial import polynomial as P


def lagrange_basis(points: np.ndarray) -> np.ndarray:
    """Monomial coefficients of the Lagrange basis through ``points``.

    Returns:
        Shape (n, n): row j holds the coefficients (lowest power first) of l_j.
    """
    n = len(points)
    out = np.zeros((n, n))
    for j, cj in enumerate(points):
        poly = np.array([1.0])
        for m, cm in enumerate(points):
            if m != j:
                poly = P.polymul(poly, np.array([-cm, 1.0]) / (cj - cm))
        out[j, : len(poly)] = poly
    return out


def bernstein_from_monomial(degree: int) -> np.ndarray:
    """Matrix mapping monomial coefficients (on [0, 1]) to Bernstein coefficients.

    A polynomial whose Bernstein coefficients lie in ``[lo, hi]`` lies in ``[lo, hi]`` on all of
    ``[0, 1]`` (convex-hull property): imposing bounds on them holds limits between the points.
    """
    n = degree
    out = np.zeros((n + 1, n + 1))
    for i in range(n + 1):
        for k in range(i + 1):
            out[i, k] = comb(i, k) / comb(n, k)
    return out


@dataclass(frozen=True)
class Scheme:
    """A collocation scheme on the unit interval.

    Attributes:
        name: ``trapezoidal``, ``hermite_simpson`` or ``radauD``.
        points: collocation points in (0, 1] or [0, 1], increasing, the last one 1.
        includes_start: True when 0 is a point (Lobatto): the point at 0 is shared with the
            previous interval's last point, so controls are continuous at mesh points.
        order: the scheme's theoretical order of state accuracy.
        interpolation: readable description of the interpolation rule.
    """

    name: str
    points: tuple[float, ...]
    includes_start: bool
    order: int
    interpolation: str
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_points(self) -> int:
        """Points per interval where dynamics, controls and path constraints live."""
        return len(self.points)

    @property
    def state_points(self) -> np.ndarray:
        """Local times where the state is a decision variable: 0 and every point after it."""
        c = np.asarray(self.points)
        return c if self.includes_start else np.concatenate([[0.0], c])

    @property
    def new_points_per_interval(self) -> int:
        """Grid points an interval adds to the global time grid (its start is the previous end)."""
        return len(self.state_points) - 1

    def _get(self, key, make):
        if key not in self._cache:
            self._cache[key] = make()
        return self._cache[key]

    @property
    def basis(self) -> np.ndarray:
        """Lagrange basis through the points, monomial coefficients, shape (s, s)."""
        return self._get("basis", lambda: lagrange_basis(np.asarray(self.points)))

    @property
    def integrated_basis(self) -> np.ndarray:
        """Coefficients of ``integral_0^s l_j``, shape (s, s + 1)."""
        def make():
            b = self.basis
            out = np.zeros((b.shape[0], b.shape[1] + 1))
            for j in range(b.shape[0]):
                out[j] = P.polyint(b[j])
            return out
        return self._get("ibasis", make)

    @property
    def integration_matrix(self) -> np.ndarray:
        """``A[i, j] = integral_0^{sigma_i} l_j`` for each state point after 0, shape (ns - 1, s)."""
        return self._get("A", lambda: np.array([[P.polyval(si, row) for row in self.integrated_basis]
                                                 for si in self.state_points[1:]]))

    @property
    def quadrature_weights(self) -> np.ndarray:
        """``w_j = integral_0^1 l_j``: the scheme's quadrature on one interval, shape (s,)."""
        return self._get("w", lambda: np.array([P.polyval(1.0, row) for row in self.integrated_basis]))

    def bernstein_of_values(self) -> np.ndarray:
        """Map from values at the points to Bernstein coefficients of their Lagrange polynomial.

        Shape (s, s).  Used to keep controls (and accelerations) within limits between points.
        """
        def make():
            s = self.n_points
            return bernstein_from_monomial(s - 1) @ self.basis.T
        return self._get("bern_vals", make)

    def bernstein_of_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Bernstein coefficients of the state polynomial as ``e * x0 + h * (D @ f)``.

        Returns:
            ``(e, D)``: e shape (s + 1,) (all ones), D shape (s + 1, s).
        """
        def make():
            s = self.n_points
            bern = bernstein_from_monomial(s)
            D = bern @ self.integrated_basis.T  # monomial coefficients of the integrated basis
            e = bern @ np.eye(s + 1)[:, 0]
            return e, D
        return self._get("bern_state", make)
