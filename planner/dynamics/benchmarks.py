"""Classic optimal-control benchmarks as explicit-ODE model families.

Each is a :class:`~planner.dynamics.models.Family` of kind ``ode`` registered by name (importing
:mod:`planner.dynamics` registers them), so their problems are data files like every other
(problems/vanderpol.toml, catalyst_mixing.toml, goddard.toml):

* ``vanderpol``: the Van der Pol oscillator driven by ``u``, as in CasADi's direct-collocation
  example: ``x1' = x2``, ``x2' = -x1 + mu (1 - x1^2) x2 + u``.
* ``catalyst_mixing``: COPS 3.0's catalyst mixing (Bell and Sargent): the mixing ``u`` in [0, 1]
  of two catalysts in a tubular reactor, ``x1' = u (k x2 - x1)``, ``x2' = u (x1 - k x2) - (1 - u) x2``.
* ``goddard``: COPS 3.0's Goddard rocket in nondimensional units: altitude, speed, mass;
  ``h' = v``, ``v' = (T - D) / m - g0 (h0 / h)^2``, ``m' = -T / c``, drag
  ``D = Dc v^2 exp(-hc (h - h0) / h0)``.
"""

from __future__ import annotations

import casadi as ca

from planner.dynamics.models import Family, Param, register


def _vanderpol(x, u, p):
    return ca.vertcat(x[1], -x[0] + p["mu"] * (1 - x[0] ** 2) * x[1] + u[0])


def _catalyst(x, u, p):
    k = p["k"]
    return ca.vertcat(u[0] * (k * x[1] - x[0]), u[0] * (x[0] - k * x[1]) - (1 - u[0]) * x[1])


def _goddard(x, u, p):
    h, v, m = x[0], x[1], x[2]
    drag = p["Dc"] * v ** 2 * ca.exp(-p["hc"] * (h - p["h0"]) / p["h0"])
    return ca.vertcat(v, (u[0] - drag) / m - p["g0"] * (p["h0"] / h) ** 2, -u[0] / p["c"])


# COPS 3.0's Goddard constants: vc = 620, m0 = 1, g0 = 1, so Dc = 0.5 vc m0 / g0; c = 0.5 sqrt(g0 h0)
_GODDARD_DC = 0.5 * 620.0

for _family in (
    Family(name="vanderpol", description="the Van der Pol oscillator driven by u (CasADi's collocation example)",
           params=(Param("mu", 1.0, "damping nonlinearity, 1/s", "nonnegative"),), kind="ode", build=_vanderpol,
           nx=2, nu=1, state_names=("x1", "x2"), input_names=("u",)),
    Family(name="catalyst_mixing", description="COPS 3.0 catalyst mixing in a tubular reactor (Bell and Sargent)",
           params=(Param("k", 10.0, "reaction-rate ratio of the two catalysts", "positive"),), kind="ode",
           build=_catalyst, nx=2, nu=1, state_names=("x1", "x2"), input_names=("mixing",)),
    Family(name="goddard", description="COPS 3.0 Goddard rocket, nondimensional (altitude, speed, mass)",
           params=(Param("Dc", _GODDARD_DC, "drag coefficient (0.5 vc m0 / g0)", "nonnegative"),
                   Param("hc", 500.0, "drag scale height factor", "nonnegative"),
                   Param("h0", 1.0, "initial altitude", "positive"),
                   Param("g0", 1.0, "gravity at h0", "positive"),
                   Param("c", 0.5, "exhaust speed (0.5 sqrt(g0 h0))", "positive")),
           kind="ode", build=_goddard, nx=3, nu=1, state_names=("h", "v", "m"), input_names=("thrust",)),
):
    register(_family)
