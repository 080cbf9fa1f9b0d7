"""A mechanical model with some links heavier or lighter: the "true" plant of a model-mismatch simulation.

``feedback.mismatch_link_mass`` (a payload error on a robot's last link) simulates the closed loop
with a model whose named bodies have their mass and inertia scaled, the centre of mass kept: the
same chain rebuilt with those links' inertial data multiplied, compiled like the model itself
(:func:`planner.dynamics.compiled.compile_chain`) and taking the same parameter vector.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import replace

import casadi as ca
import numpy as np

from planner.dynamics.chain import Chain, Link
from planner.dynamics.compiled import compile_chain
from planner.errors import ModelError

_CACHE: OrderedDict[tuple, ca.Function] = OrderedDict()
_LOCK = threading.Lock()
CACHE_SIZE = 8


def scaled_link(link: Link, factor: float) -> Link:
    """``link`` with its mass and its inertia (about the centre of mass) multiplied by ``factor``."""
    inertia = tuple(tuple(v * factor for v in row) for row in link.inertia)
    return Link(mass=link.mass * factor, com=link.com, inertia=inertia)


def _symbolic_chain(model) -> tuple[Chain, tuple[int, ...], ca.SX]:
    """The model's chain with symbolic parameters, its actuated joints (from ``model.B``) and the
    parameter vector ``p`` the chain's data depend on."""
    actuated = tuple(int(np.argmax(np.abs(model.B[:, k]))) for k in range(model.nu))
    robot = model.robot
    if robot is not None and getattr(robot, "chain", None) is not None:
        from planner.dynamics.urdf import _symbolic_chain as urdf_chain

        p = ca.SX.sym("p", len(model.param_names))
        return urdf_chain(robot, p), actuated, p
    from planner.dynamics.models import _symbolic_params, family_of

    family = family_of(model.name)
    p, table = _symbolic_params(tuple(model.param_names))
    extra = (actuated,) if "actuated" in family.options else ()
    chain, built = family.build(table, extra)
    if not isinstance(chain, Chain):
        raise ModelError("model.name", f"model {model.name!r} has no chain of links to scale")
    return chain, tuple(built), p


def link_mass_ode(model, scales: tuple[tuple[int, float], ...], field: str = "feedback.mismatch_link_mass") -> ca.Function:
    """``xdot = f(x, u, p)`` of ``model`` with the body moved by joint ``k`` scaled by ``factor`` for
    every ``(k, factor)`` of ``scales`` (the same inputs as ``model.f_ode``).

    Raises:
        ModelError: naming ``field``: the model has no chain of links (an ODE, the seed's closed form).
    """
    if not model.mechanical or model.chain is None:
        raise ModelError(field, f"model {model.name!r} has no chain of links to scale")
    key = (id(model.functions), model.structure, tuple(scales))
    with _LOCK:
        hit = _CACHE.get(key)
        if hit is not None:
            _CACHE.move_to_end(key)
            return hit
    try:
        chain, actuated, p = _symbolic_chain(model)
    except ModelError as exc:
        raise ModelError(field, exc.reason) from None
    factors = dict(scales)
    links = tuple(scaled_link(link, factors[k]) if k in factors else link for k, link in enumerate(chain.links))
    fn, B = compile_chain(replace(chain, links=links), actuated, p)
    if B.shape != model.B.shape or not np.array_equal(B, np.asarray(model.B)):
        raise ModelError(field, f"model {model.name!r}: the rebuilt chain's actuation differs from the model's")
    ode = fn["ode"]
    with _LOCK:
        _CACHE[key] = ode
        while len(_CACHE) > CACHE_SIZE:
            _CACHE.popitem(last=False)
    return ode


__all__ = ["link_mass_ode", "scaled_link"]
