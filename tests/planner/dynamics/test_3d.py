"""Spatial (3-D) serial chains against pin: the terms that vanish in the plane must be right.

Every planar model has parallel joint axes, so the gyroscopic term ``omega x I omega``, the
axis-velocity term ``omega_parent x z qd``, off-diagonal inertia products and the Coriolis
term of a prismatic joint carried by a rotating link all vanish there.  These tests build
random chains with non-parallel axes, offsets, fixed joint rotations, full inertia tensors and
revolute and prismatic joints mixed, once as our :class:`Chain` and once as a pin model, and
require inverse dynamics, mass matrix, bias, gravity and kinetic energy to agree to 1e-10.
"""

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from planner.dynamics import Chain, Joint, Link

# Joint-type patterns: prismatic joints after rotating links (Coriolis 2 omega x v), revolute
# joints after prismatic ones, and a prismatic base.
PATTERNS = ("RRRRRR", "RPRRPR", "PRPRR", "RRPPR")


def _unit(rng) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def _inertia(rng) -> np.ndarray:
    """A full, physically valid inertia tensor about the centre of mass (triangle inequality holds)."""
    a, b, c = rng.uniform(0.02, 0.5, size=3)  # second moments of a mass distribution along its axes
    principal = np.array([b + c, a + c, a + b])
    rot = _rotation(rng)
    return rot @ np.diag(principal) @ rot.T


def random_spatial_chain(rng, pattern: str) -> tuple[Chain, pin.Model]:
    """The same random chain as our Chain and as a pin model (gravity in a random direction)."""
    gravity = rng.normal(size=3) * 4.0
    joints, links = [], []
    pm = pin.Model()
    pm.gravity.linear = gravity
    parent = 0
    for k, kind in enumerate(pattern):
        origin = rng.uniform(-0.6, 0.6, size=3)
        rot = _rotation(rng)
        axis = _unit(rng)
        mass = rng.uniform(0.2, 3.0)
        com = rng.uniform(-0.4, 0.4, size=3)
        inertia = _inertia(rng)
        jtype = "revolute" if kind == "R" else "prismatic"
        joints.append(Joint(jtype, origin=tuple(origin), axis=tuple(axis), rotation=tuple(map(tuple, rot))))
        links.append(Link(mass, tuple(com), tuple(map(tuple, inertia))))
        pj = pin.JointModelRevoluteUnaligned(*axis) if kind == "R" else pin.JointModelPrismaticUnaligned(*axis)
        parent = pm.addJoint(parent, pj, pin.SE3(rot, origin), f"j{k}")
        pm.appendBodyToJoint(parent, pin.Inertia(mass, com, inertia), pin.SE3.Identity())
    return Chain(tuple(joints), tuple(links), tuple(gravity)), pm


def _compile(chain: Chain) -> ca.Function:
    n = chain.n
    q, qd, qdd = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("qdd", n)
    zero = ca.SX.zeros(n, 1)
    tau = chain.rnea(q, qd, qdd)
    mass = ca.jacobian(tau, qdd)
    return ca.Function("dyn", [q, qd, qdd],
                       [tau, mass, chain.rnea(q, qd, zero), chain.rnea(q, zero, zero),
                        chain.rnea(q, qd, zero, gravity=False), 0.5 * ca.dot(qd, mass @ qd),
                        chain.potential_energy(q)])


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


def _pin_mass(pm, data, q) -> np.ndarray:
    m = pin.crba(pm, data, q)
    return np.triu(m) + np.triu(m, 1).T  # crba fills the upper triangle


@pytest.mark.parametrize("pattern", PATTERNS)
def test_spatial_chain_dynamics_equal_pin_to_1e_10(pattern):
    """Rules out a wrong sign or a missing term in any of the 3-D-only parts of the recursion."""
    rng = np.random.default_rng(1000 + PATTERNS.index(pattern))
    chain, pm = random_spatial_chain(rng, pattern)
    data = pm.createData()
    f = _compile(chain)
    n = chain.n
    for _ in range(4):
        q, qd, qdd = rng.uniform(-2.5, 2.5, size=(3, n))
        tau, mass, bias, grav, cor, kin, pot = (np.array(v, dtype=float) for v in f(q, qd, qdd))
        assert _rel(tau.ravel(), pin.rnea(pm, data, q, qd, qdd)) < 1e-10
        assert _rel(mass, _pin_mass(pm, data, q)) < 1e-10
        assert _rel(bias.ravel(), pin.nonLinearEffects(pm, data, q, qd)) < 1e-10
        assert _rel(grav.ravel(), pin.computeGeneralizedGravity(pm, data, q)) < 1e-10
        assert _rel(cor.ravel(), pin.nonLinearEffects(pm, data, q, qd) - pin.computeGeneralizedGravity(pm, data, q)) \
            < 1e-10
        assert _rel(kin.item(), pin.computeKineticEnergy(pm, data, q, qd)) < 1e-10
        assert _rel(pot.item(), pin.computePotentialEnergy(pm, data, q)) < 1e-10


def test_spatial_chain_kinematics_equal_pin_placements():
    """Joint origins and centres of mass in the base frame, from the same chain data."""
    rng = np.random.default_rng(77)
    chain, pm = random_spatial_chain(rng, "RPRRPR")
    data = pm.createData()
    q = ca.SX.sym("q", chain.n)
    f = ca.Function("kin", [q], list(chain.kinematics(q)))
    for _ in range(3):
        qv = rng.uniform(-2.5, 2.5, size=chain.n)
        origins, coms = (np.array(v, dtype=float) for v in f(qv))
        pin.forwardKinematics(pm, data, qv)
        for i in range(chain.n):
            placement = data.oMi[i + 1]
            assert _rel(origins[:, i], placement.translation) < 1e-10
            assert _rel(coms[:, i], placement.act(pm.inertias[i + 1].lever)) < 1e-10


def test_spatial_mass_matrix_is_symmetric_positive_definite():
    """Independent of pin: M = d tau / d qdd of a physical chain is symmetric positive definite."""
    rng = np.random.default_rng(5)
    chain, _ = random_spatial_chain(rng, "RPRRPR")
    f = _compile(chain)
    q = rng.uniform(-2.5, 2.5, size=chain.n)
    mass = np.array(f(q, np.zeros(chain.n), np.zeros(chain.n))[1], dtype=float)
    assert np.max(np.abs(mass - mass.T)) < 1e-12 * np.max(np.abs(mass))
    assert np.min(np.linalg.eigvalsh(mass)) > 0
