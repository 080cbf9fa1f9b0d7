"""The compiled functions of a mechanical model, from a chain whose data may be symbolic.

One place for what every mechanical model (registered family or URDF robot) compiles: inverse
and forward dynamics, mass matrix, bias, gravity, Coriolis, ODE, energy and kinematics, each a
:class:`casadi.Function` whose last argument is the parameter vector ``p``.
"""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from planner.dynamics.chain import Chain


def compile_chain(chain: Chain, actuated: Sequence[int], p: ca.SX) -> tuple[dict, np.ndarray]:
    """Compile the functions of a mechanical model from a chain whose data may depend on ``p``.

    Args:
        chain: the chain (link and joint data floats or SX expressions of ``p``).
        actuated: indices of the actuated joints, in input order.
        p: the symbolic parameter vector, the last argument of every function.

    Returns:
        ``(functions, B)``: the :class:`Model` functions by key, and the actuation matrix,
        shape (n, nu).
    """
    fn: dict[str, ca.Function] = {}
    n = chain.n
    q, qd, qdd = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("qdd", n)
    nu = len(actuated)
    u = ca.SX.sym("u", nu)
    B = np.zeros((n, nu))
    for col, joint in enumerate(actuated):
        B[joint, col] = 1.0
    damp = chain.damping() * qd
    rigid = chain.rnea(q, qd, qdd)
    tau = rigid + damp
    zero = ca.SX.zeros(n, 1)
    bias = ca.substitute(tau, qdd, zero)
    # one recursion: with qdd = 0 it is c(q, qd) + g(q) (+ damping in bias; gravity enters as a
    # base acceleration, linearly), with qd = qdd = 0 it is g(q); two more passes of the recursion
    # cost a fresh process 10-20 ms of Python (tests/planner/dynamics/ checks both against pin)
    grav = ca.substitute(rigid, ca.vertcat(qd, qdd), ca.SX.zeros(2 * n, 1))
    cor = bias - damp - grav
    mass = ca.jacobian(tau, qdd)  # exact: the inverse dynamics are linear in qdd
    qdd_fd = ca.solve(mass, ca.DM(B) @ u - bias)
    kin = 0.5 * ca.dot(qd, mass @ qd)
    pot = chain.potential_energy(q)
    origins, coms = chain.kinematics(q)
    fn["inverse_dynamics"] = ca.Function("inverse_dynamics", [q, qd, qdd, p], [tau], ["q", "qd", "qdd", "p"], ["Q"])
    fn["mass_matrix"] = ca.Function("mass_matrix", [q, p], [mass], ["q", "p"], ["M"])
    fn["bias"] = ca.Function("bias", [q, qd, p], [bias], ["q", "qd", "p"], ["h"])
    fn["gravity"] = ca.Function("gravity", [q, p], [grav], ["q", "p"], ["g"])
    fn["coriolis"] = ca.Function("coriolis", [q, qd, p], [cor], ["q", "qd", "p"], ["c"])
    fn["forward_dynamics"] = ca.Function("forward_dynamics", [q, qd, u, p], [qdd_fd], ["q", "qd", "u", "p"], ["qdd"])
    x = ca.vertcat(q, qd)
    fn["ode"] = ca.Function("ode", [x, u, p], [ca.vertcat(qd, ca.substitute(qdd_fd, ca.vertcat(q, qd), x))],
                            ["x", "u", "p"], ["xdot"])
    fn["energy"] = ca.Function("energy", [q, qd, p], [kin, pot], ["q", "qd", "p"], ["kinetic", "potential"])
    fn["kinematics"] = ca.Function("kinematics", [q, p], [origins, coms], ["q", "p"], ["origins", "coms"])
    return fn, B
