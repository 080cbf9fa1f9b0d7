"""The seed's closed-form dynamics of the planar two-link arm, kept as its own function.

``tau = H(theta) theta_dd + V(theta, theta_d) + G(theta)`` with the seed's final matrices::

    H11 = I1 + I2 + m2 a1^2 + 2 a1 r12 m2 c2      H12 = H21 = I2 + a1 r12 m2 c2      H22 = I2
    h   = a1 r12 m2 s2
    V   = [-2 h th1d th2d - h th2d^2,  h th1d^2]
    G1  = (r01 m1 + a1 m2) g c1 + r12 m2 g c12    G2 = r12 m2 g c12

where ``I1 = I1_33 + m1 r01^2`` and ``I2 = I2_33 + m2 r12^2`` are the link inertias about their
joints (parallel-axis theorem).  Angles are measured from the previous link's X axis, gravity
points along -Y0.  Works on floats/NumPy and on CasADi symbols alike.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def _trig(x):
    if isinstance(x, (ca.SX, ca.MX, ca.DM)):
        return ca.sin, ca.cos
    return np.sin, np.cos


def seed_arm_hvg(theta, theta_d, *, m1, m2, a1, r01, r12, I1_33, I2_33, g=9.81):
    """The seed's ``H``, ``V``, ``G`` of the planar two-link arm.

    Args:
        theta: joint angles (theta1, theta2), rad.
        theta_d: joint rates, rad/s.
        m1, m2: link masses, kg.  a1: link-1 length, m.
        r01, r12: distance of each link's centre of mass from its joint, m.
        I1_33, I2_33: inertia of each link about its centre of mass (z axis), kg m^2.
        g: gravity, m/s^2.

    Returns:
        ``(H, V, G)``: 2x2, 2 and 2 (NumPy arrays, or CasADi matrices for symbolic input).
    """
    sin, cos = _trig(theta[0])
    th1, th2 = theta[0], theta[1]
    th1d, th2d = theta_d[0], theta_d[1]
    c1, c2, s2, c12 = cos(th1), cos(th2), sin(th2), cos(th1 + th2)
    I1 = I1_33 + m1 * r01**2
    I2 = I2_33 + m2 * r12**2
    H11 = I1 + I2 + m2 * a1**2 + 2 * a1 * r12 * m2 * c2
    H12 = I2 + a1 * r12 * m2 * c2
    H22 = I2
    h = a1 * r12 * m2 * s2
    V1 = -2 * h * th1d * th2d - h * th2d**2
    V2 = h * th1d**2
    G1 = (r01 * m1 + a1 * m2) * g * c1 + r12 * m2 * g * c12
    G2 = r12 * m2 * g * c12
    if isinstance(th1, (ca.SX, ca.MX, ca.DM)):
        return (ca.vertcat(ca.horzcat(H11, H12), ca.horzcat(H12, H22)),
                ca.vertcat(V1, V2), ca.vertcat(G1, G2))
    return (np.array([[H11, H12], [H12, H22]], dtype=float),
            np.array([V1, V2], dtype=float), np.array([G1, G2], dtype=float))


def seed_arm_torque(theta, theta_d, theta_dd, **params):
    """``tau = H theta_dd + V + G`` from :func:`seed_arm_hvg` (same arguments, plus theta_dd)."""
    H, V, G = seed_arm_hvg(theta, theta_d, **params)
    if isinstance(H, np.ndarray):
        return H @ np.asarray(theta_dd, dtype=float) + V + G
    return H @ ca.vertcat(*[theta_dd[0], theta_dd[1]]) + V + G
