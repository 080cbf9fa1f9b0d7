"""p-refinement (Radau): the degree of the next refinement round (:mod:`planner.collocation.refine`).

The collocation NLP has one degree for all intervals, so the choice is global: raise the degree,
re-mesh, or both.  On each interval the error is modelled as that of a degree-p approximation of
an analytic function, ``d_k(h, p) = A_k (h / rho_k)^p``: ``sigma_k = h_k / rho_k`` is how much one
more degree gains, estimated from the decay of the Legendre coefficients of the interval's state
polynomial (:func:`degree_decay`: fast on a smooth arc, slow at a kink).  For every degree from the
current one to ``transcription.max_degree`` (at most ``MAX_RAISE`` up a round) the mesh that meets
``SAFETY * tol`` is predicted by the same equidistribution (:func:`choose_degree`); the degree whose
mesh has the fewest collocation points (N p, which the NLP's variables are proportional to) wins,
a higher one only when it saves at least ``1 - P_GAIN`` of them.  Only a round whose defect
exceeds ``tol`` and whose efforts show no bang-bang switch raises the degree: a switch is a
non-smoothness the mesh must bracket (degree changes while the brackets shrank cost the bang-bang
arm of bench/bench_refine.py its convergence: 8 rounds ending at 1.7e-4 > tol 1e-4, against 4
rounds to 6.7e-5 with h only).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.polynomial import legendre
from numpy.polynomial import polynomial as P

from planner.collocation.mesh import MAX_COARSE, from_neighbours, holders, required_lengths
from planner.results.trajectory import TimeFunction

MAX_RAISE = 3      # a round raises the degree by at most this (the decay estimate is an extrapolation)
P_GAIN = 0.8       # ... and only when the predicted collocation points fall below P_GAIN of h-refinement's
SIGMA_MIN = 1e-3   # the decay estimate's range: [SIGMA_MIN, 1]
COEFF_FLOOR = 1e-13  # Legendre coefficients below this (relative to the component's scale) are round-off


def _legendre_of_monomials(degree: int) -> np.ndarray:
    """``L`` with ``L @ a`` the Legendre coefficients (on [-1, 1]) of the polynomial whose monomial
    coefficients in ``s = (x + 1) / 2`` are ``a``, shape (degree + 1, degree + 1)."""
    out = np.zeros((degree + 1, degree + 1))
    for j in range(degree + 1):
        leg = legendre.poly2leg(P.polypow([0.5, 0.5], j))
        out[: len(leg), j] = leg
    return out



def degree_decay(fn: TimeFunction) -> np.ndarray:
    """Per mesh interval, the factor one more polynomial degree would shrink its error by (0 to 1].

    The state polynomials of each interval (``q`` and ``qd``, or an ODE model's state) are written
    in Legendre polynomials on the interval; their coefficients' envelope over the components (each
    relative to its largest coefficient sum over the mesh) is fitted by ``exp(slope * j)``, j >= 1.
    A smooth (analytic) arc's coefficients fall geometrically, by about ``h / rho`` a degree
    (``rho``: how far the solution's singularities are); at a kink or switch they fall slowly.

    Returns:
        ``sigma``, shape (N,), clipped to ``[SIGMA_MIN, 1]`` (1 also for a degree below 2, where one
        coefficient cannot show a decay).
    """
    polys = [fn.q_poly.coeffs] + ([fn.qd_poly.coeffs] if fn.second_order else [])
    c = np.concatenate([np.asarray(p, dtype=float) for p in polys], axis=2)  # (N, d + 1, n)
    degree = c.shape[1] - 1
    if degree < 2:
        return np.ones(c.shape[0])
    a = np.abs(np.einsum("ij,kjc->kic", _legendre_of_monomials(degree), c))
    scale = np.maximum(a.sum(axis=1).max(axis=0), 1e-300)  # (n,)
    b = np.maximum(np.max(a / scale, axis=2)[:, 1:], COEFF_FLOOR)  # (N, d): the envelope, j = 1..d
    j = np.arange(1, degree + 1, dtype=float)
    jc = j - j.mean()
    slope = (np.log(b) - np.log(b).mean(axis=1, keepdims=True)) @ jc / float(jc @ jc)
    return np.clip(np.exp(slope), SIGMA_MIN, 1.0)



def choose_degree(breaks: np.ndarray, defects: np.ndarray, sigma: np.ndarray, tol: float, degree: int,
                  max_degree: int, N0: int, switches=()) -> tuple[int, np.ndarray]:
    """The Radau degree of the next round, and the defects predicted at it on this mesh.

    Under ``d_k(h, p) = d_k sigma_k^(p - degree) (h / h_k)^degree`` the mesh that meets
    ``SAFETY * tol`` at degree p needs ``n_p = sum_k h_k / h_req,k`` intervals (no fewer than now);
    the degree with the fewest collocation points ``n_p p`` is chosen, a higher one only below
    ``P_GAIN`` of the current degree's.  The h-rate is the current degree's, not p: an analytic arc
    would converge at rate p, a kink (``sigma`` near 1) would not, and the decision should not
    credit a higher degree with a rate the solution may not have.  Once p is chosen, the next mesh
    is equidistributed with rate p (the decay said the arc is smooth); the next round re-estimates.

    Args:
        breaks: mesh points as fractions of T, shape (N + 1,); defects: relative defect per
            interval, shape (N,); sigma: :func:`degree_decay`, shape (N,).
        tol: ``transcription.tol``; degree: the current degree; max_degree: the cap.
        N0: ``transcription.N``; switches: switching times (fractions of T), their intervals take
            their neighbours' decay.

    Returns:
        ``(p, predicted defects at p, shape (N,))``; ``p == degree`` means h-refinement only.
    """
    br = np.asarray(breaks, dtype=float)
    h = np.diff(br)
    d = np.asarray(defects, dtype=float)
    skip = np.zeros(len(h), dtype=bool)
    if len(switches):
        skip[holders(br, switches)] = True
    sig = from_neighbours(sigma, skip)
    floor = max(1, len(h) - 2 * len(switches))
    costs = {}
    for p in range(degree, min(max_degree, degree + MAX_RAISE) + 1):
        pred = d * sig ** (p - degree)
        need = float(np.sum(h / required_lengths(h, pred, tol, degree, MAX_COARSE / N0, skip, clip=False)))
        costs[p] = max(floor, int(math.ceil(need))) * p
    best = min(costs, key=lambda p: (costs[p], p))
    if costs[best] >= P_GAIN * costs[degree]:
        best = degree
    return best, d * sig ** (best - degree)


__all__ = ["degree_decay", "choose_degree"]
