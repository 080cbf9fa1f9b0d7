"""Cost terms as named objects: one registry read by the schema, the NLP and the method checks.

A problem's objective is the weighted sum of named terms (crocoddyl's ``costs.addCost(name, cost,
weight)``).  Each :class:`CostTerm` knows its name, its documentation, which model kinds it
applies to, whether a retiming method can honour it, and how it enters the collocation NLP:

* a **running** term gives per-point *features* ``integrand(point) -> SX (k, 1)``; the NLP
  integrates them with the scheme's own quadrature;
* a **total** term gives whole-trajectory features ``total(totals) -> SX (k, 1)`` from the NLP's
  decision blocks (the final time, the final state, the efforts at the collocation points, ...).

A term's value is ``c . features`` where the coefficient vector ``c`` is computed from the
problem's ``[cost]`` entry by the term's ``coefficients(entry, model)``.  The coefficients, not
the entries, are the NLP's parameters, so a term with a target and a weight vector
(``sum w_i (x_i - r_i)^2 = sum w_i x_i^2 - 2 w_i r_i x_i + w_i r_i^2``) is linear in its
parameters and a new target or weight needs no recompilation.

The schema: a term without ``spec`` is a plain float weight (``effort = 1.0``); a term with a
``spec`` is a sub-table (``[cost.final_state] weight = 10, target = [...]``).  Weights may be
negative only for a ``linear`` term (``time``, ``final_value``).  Adding a term touches this
module only.

Custom terms of a Python-registered model (:func:`register_model_cost`) are CasADi expressions
of ``(t, x, u, p)`` (running) or ``(T, x(T), p)`` (terminal); they enter through the ``custom``
term, and ``cost.custom.<name>`` overrides their registered weight.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any, Callable

import casadi as ca
import numpy as np
from pydantic import AfterValidator, Field

from planner.terms.cost_specs import (FinalState, FinalValue, StateTracking, final_value_coefficients, nonnegative,
                                 quadratic_coefficients, state_component)
from planner.dynamics import Model
from planner.errors import ProblemError, listing
from planner.registry import Registry

MECHANICAL = frozenset({"mechanical"})
ANY_MODEL = frozenset({"mechanical", "ode"})

Number = Annotated[float, Field(allow_inf_nan=False)]


@dataclass(frozen=True)
class Point:
    """The symbols of one collocation point, as a running integrand sees them.

    Attributes:
        x: state, shape (nx, 1) (``[q; qd]`` for a mechanical model, the ODE state otherwise).
        u: actuator efforts, shape (nu, 1).
        q, qd, qdd: joint positions, velocities and accelerations (mechanical models only; for an
            ODE model ``q`` is the state and ``qd``/``qdd`` are empty).
    """

    x: ca.SX
    u: ca.SX
    q: ca.SX
    qd: ca.SX
    qdd: ca.SX


@dataclass(frozen=True)
class Totals:
    """The whole-trajectory quantities a total term (or a constraint block) is written in.

    Attributes:
        T: final time (SX scalar), s.
        U: efforts at the collocation points, shape (nu, Mf).
        f_times: the collocation points' times in units of the mean interval length ``T / N``, shape (Mf,).
        h: the mean interval length, T / N (SX scalar); on a refined mesh the intervals differ: use ``h_row``.
        h_row: each interval's length, shape (1, N) (all ``h`` on a uniform mesh).
        t_f: the collocation points' times, shape (1, Mf).
        X: states at every grid point, shape (nx, M) (the last column is x(T)).
        F: state derivatives at the collocation points, shape (nx, Mf).
        acc: joint accelerations at the collocation points, shape (nq, Mf) (0 rows for ODE models).
        p_model: the model parameters, shape (np, 1).
        fcol: per point j of the scheme, the columns (of the Mf) of that point in every interval.
        state_idx: grid column of each interval's state points, shape (N, ns) (column 0: its start).
        f_idx: index (of the Mf) of each interval's collocation points, shape (N, s).
        quadrature: ``quadrature(row) -> SX``: integral over [0, T] of a (1, Mf) row of values at
            the collocation points, by the scheme's quadrature.
        blocks: extra decision blocks by name (e.g. the L1 slacks ``S``, shape (nu, Mf)).
        model: the model; scheme: the collocation scheme.
    """

    T: ca.SX
    U: ca.SX
    f_times: np.ndarray
    h: ca.SX
    h_row: ca.SX | None = None
    t_f: ca.SX | None = None
    X: ca.SX | None = None
    F: ca.SX | None = None
    acc: ca.SX | None = None
    p_model: ca.SX | None = None
    fcol: tuple = ()
    state_idx: np.ndarray | None = None
    f_idx: np.ndarray | None = None
    quadrature: Callable[[ca.SX], ca.SX] | None = None
    blocks: dict = field(default_factory=dict)
    model: Model | None = None
    scheme: Any = None


@dataclass(frozen=True)
class CostTerm:
    """One named cost term.

    Attributes:
        name: the field name in ``[cost]``.
        doc: what it measures, with units (shown in the JSON Schema and ``collocate schema``).
        models: the model kinds it is defined for (``mechanical``, ``ode``).
        retiming: True when a time-optimal retiming method (toppra, ruckig) honours it.
        integrand: running term: ``integrand(point) -> SX (k, 1)`` features, integrated over [0, T].
        total: total term: ``total(totals) -> SX (k, 1)`` features.
        linear: the term is linear in the decision variables, so its weight may be negative.
        spec: the pydantic model of a structured entry (``None``: a float weight).
        size: ``size(model) -> k``, the number of features (default 1).
        coefficients: ``coefficients(entry, model) -> (k,)`` (default ``[weight]``).
        always: the term is in the compiled graph whatever its weight (so a zero weight can become
            nonzero without a rebuild); other terms are compiled only when weighted, and which of
            them are is part of the NLP's structure (:func:`compiled_terms`).
        structure: ``structure(entry, model) -> hashable``: the part of a weighted entry that shapes
            the graph (a task-space term's frame); it joins the NLP's key, and the term's callables
            receive it: ``integrand(point, model, structure)``, ``total(totals, structure)``.
    """

    name: str
    doc: str
    models: frozenset[str] = ANY_MODEL
    retiming: bool = False
    integrand: Callable[[Point], ca.SX] | None = None
    total: Callable[[Totals], ca.SX] | None = None
    linear: bool = False
    spec: type | None = None
    size: Callable[[Model], int] | None = None
    coefficients: Callable[[Any, Model], np.ndarray] | None = None
    always: bool = False
    structure: Callable[[Any, Model], Any] | None = None

    def __post_init__(self) -> None:
        if (self.integrand is None) == (self.total is None):
            raise ValueError(f"cost term {self.name!r}: give exactly one of integrand and total")

    def n_features(self, model: Model) -> int:
        """How many coefficients the term takes in the NLP's parameter vector."""
        return 1 if self.size is None else int(self.size(model))

    def coefficient_values(self, entry, model: Model) -> np.ndarray:
        """The term's coefficient vector for a problem's ``[cost]`` entry, shape (k,)."""
        if self.coefficients is None:
            return np.array([float(entry or 0.0)])
        if entry is None:
            return np.zeros(self.n_features(model))
        return np.asarray(self.coefficients(entry, model), dtype=float)

    def active(self, entry) -> bool:
        """True when the problem weights the term."""
        if self.spec is None:
            return bool(entry)
        return entry is not None and bool(entry)


# --- custom terms of registered models ---------------------------------------------------------

@dataclass(frozen=True)
class CustomCost:
    """A cost registered on one model from Python.

    Attributes:
        name: its key in ``cost.custom``.
        running: ``running(t, x, u, p) -> SX scalar``, integrated over [0, T].
        terminal: ``terminal(T, xT, p) -> SX scalar``.
        weight: the default weight (``cost.custom.<name>`` overrides it).
    """

    name: str
    running: Callable | None = None
    terminal: Callable | None = None
    weight: float = 1.0


_CUSTOM: dict[str, dict[str, CustomCost]] = {}


def register_model_cost(model_name: str, name: str, *, running: Callable | None = None,
                        terminal: Callable | None = None, weight: float = 1.0) -> CustomCost:
    """Add a cost term to a registered model's objective (weighted ``weight`` unless overridden).

    Args:
        model_name: the registered model (``model.name``).
        name: the term's name; ``cost.custom.<name>`` sets its weight for one problem.
        running: ``running(t, x, u, p) -> SX scalar`` with ``t`` SX scalar (s), ``x`` (nx, 1),
            ``u`` (nu, 1) and ``p`` the model parameters by name (dict of SX); integrated over [0, T].
        terminal: ``terminal(T, xT, p) -> SX scalar`` of the final time and state.
        weight: default weight (any sign: a custom term's convexity is the caller's business).
    """
    if (running is None) == (terminal is None):
        raise ValueError("give exactly one of running and terminal")
    terms = _CUSTOM.setdefault(model_name, {})
    if name in terms:
        raise ValueError(f"model {model_name!r} already has a custom cost named {name!r}")
    terms[name] = CustomCost(name, running, terminal, float(weight))
    return terms[name]


def model_costs(model_name: str) -> tuple[CustomCost, ...]:
    """The custom costs registered on a model, in registration order."""
    return tuple(_CUSTOM.get(model_name, {}).values())


def param_table(model: Model) -> tuple[ca.SX, dict]:
    """A symbolic parameter vector of a model and the same entries by name (lists for ``a[i]``)."""
    p = ca.SX.sym("p", len(model.param_names))
    table: dict = {}
    for k, name in enumerate(model.param_names):
        if "[" in name:
            table.setdefault(name.split("[")[0], []).append(p[k])
        else:
            table[name] = p[k]
    return p, table


def _custom_features(tot: Totals) -> ca.SX:
    """One feature per custom cost of the model: its integral or its terminal value."""
    model = tot.model
    terms = model_costs(model.name)
    if not terms:
        return type(tot.T)(0, 1)
    t, x, u = ca.SX.sym("t"), ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu)
    p, table = param_table(model)
    Mf = tot.U.shape[1]
    run = [c for c in terms if c.running is not None]
    values = {}
    if run:
        f = ca.Function("custom_running", [t, x, u, p], [ca.vertcat(*[c.running(t, x, u, table) for c in run])])
        rows = f.map(Mf)(tot.t_f, tot.X[:, _f_columns(tot)], tot.U, tot.p_model)
        values.update({c.name: tot.quadrature(rows[i, :]) for i, c in enumerate(run)})
    for c in terms:
        if c.terminal is not None:
            g = ca.Function("custom_terminal", [t, x, p], [c.terminal(t, x, table)])
            values[c.name] = g(tot.T, tot.X[:, -1], tot.p_model)
    out = [values[c.name] for c in terms]
    return ca.vertcat(*out)


def _f_columns(tot: Totals) -> list[int]:
    """Grid columns of the collocation points (contiguous: all points, or all but the first)."""
    M = tot.X.shape[1]
    Mf = tot.U.shape[1]
    return list(range(M - Mf, M))


def _custom_coefficients(entry: dict, model: Model) -> np.ndarray:
    terms = model_costs(model.name)
    names = {c.name for c in terms}
    for key in entry:
        if key not in names:
            raise ProblemError(f"cost.custom.{key}", f"model {model.name} has no custom cost {key!r} "
                                                     f"(registered: {listing(names) or 'none'})")
    return np.array([float(entry.get(c.name, c.weight)) for c in terms])


# --- the built-in terms ------------------------------------------------------------------------

def _torque_rate(tot: Totals) -> ca.SX:
    """Integral of |dtau/dt|^2 from the efforts' divided differences between collocation points."""
    dU = tot.U[:, 1:] - tot.U[:, :-1]
    dt = tot.t_f[:, 1:] - tot.t_f[:, :-1]  # the time steps between consecutive points
    return ca.sum2(ca.sum1(dU ** 2) / dt)


def derivative_gram(basis: np.ndarray) -> np.ndarray:
    """``G[i, j] = integral_0^1 l_i'(s) l_j'(s) ds`` of a Lagrange basis (monomial rows), shape (s, s)."""
    d = basis[:, 1:] * np.arange(1, basis.shape[1])[None, :]
    s = basis.shape[0]
    G = np.zeros((s, s))
    for i in range(s):
        for j in range(s):
            prod = np.convolve(d[i], d[j])
            G[i, j] = float(np.sum(prod / np.arange(1, len(prod) + 1)))
    return G


def _jerk(tot: Totals) -> ca.SX:
    """Integral of |d qdd / dt|^2 of the scheme's acceleration polynomial, interval by interval.

    ``qdd(s) = sum_j l_j(s) a_j`` on interval k, so ``int jerk^2 dt = (1/h_k) sum a_i.a_j G_ij``
    (exact; Radau's jumps of qdd at mesh points are not counted).
    """
    G = derivative_gram(tot.scheme.basis)
    out = 0
    for i, ci in enumerate(tot.fcol):
        for j, cj in enumerate(tot.fcol):
            if abs(G[i, j]) > 1e-15:
                out = out + float(G[i, j]) * ca.sum1(tot.acc[:, ci] * tot.acc[:, cj])  # (1, N)
    return ca.sum2(out / tot.h_row) if not isinstance(out, int) else 0 * tot.T


def _l1_effort(tot: Totals) -> ca.SX:
    """Integral of sum |u_i| through slacks ``S >= |U|`` (the slack rows are planner.terms.constraints')."""
    if "S" not in tot.blocks:  # the term is not weighted, so the slacks were not made
        return 0 * tot.T
    return tot.quadrature(ca.sum1(tot.blocks["S"]))


def _squares(v: ca.SX) -> ca.SX:
    return ca.vertcat(v ** 2, v, 1)  # a plain 1: v may be SX or MX (the graph's own type)


_TERMS: Registry[CostTerm] = Registry("cost term", "cost")


def register_term(term: CostTerm) -> CostTerm:
    """Add a term to the registry (names are unique); it becomes a ``[cost]`` field."""
    return _TERMS.register(term)


_QUAD = lambda model: 2 * model.nx + 1  # noqa: E731 - features [x^2, x, 1]

for _term in (
    CostTerm("effort", "weight of the integral of |tau|^2 (N^2 m^2 s)", integrand=lambda pt: ca.sumsqr(pt.u),
             always=True),
    CostTerm("time", "weight of the final time (s); linear, so a negative weight maximizes it", retiming=True,
             linear=True, total=lambda tot: tot.T, always=True),
    CostTerm("velocity", "weight of the integral of |qd|^2", models=MECHANICAL, integrand=lambda pt: ca.sumsqr(pt.qd),
             always=True),
    CostTerm("acceleration", "weight of the integral of |qdd|^2", models=MECHANICAL,
             integrand=lambda pt: ca.sumsqr(pt.qdd), always=True),
    CostTerm("torque_rate", "weight of the integral of |dtau/dt|^2", total=_torque_rate, always=True),
    CostTerm("jerk", "weight of the integral of |d qdd/dt|^2 of the scheme's acceleration polynomial",
             models=MECHANICAL, total=_jerk),
    CostTerm("effort_l1", "weight of the integral of sum |tau_i| (N m s), through slack variables",
             total=_l1_effort),
    CostTerm("state", "running state tracking: integral of sum_i w_i (x_i - r_i)^2", spec=StateTracking,
             integrand=lambda pt: _squares(pt.x), size=_QUAD, coefficients=quadratic_coefficients("state")),
    CostTerm("final_state", "terminal cost sum_i w_i (x_i(T) - r_i)^2", spec=FinalState,
             total=lambda tot: _squares(tot.X[:, -1]), size=_QUAD, coefficients=quadratic_coefficients("final_state")),
    CostTerm("final_value", "terminal objective: maximize or minimize a component of x(T) (or a sum)", spec=FinalValue,
             linear=True, total=lambda tot: tot.X[:, -1], size=lambda model: model.nx,
             coefficients=final_value_coefficients),
):
    register_term(_term)

register_term(CostTerm(
    "custom", "weights of the model's custom cost terms by name (registered from Python; default: their own)",
    spec=dict, total=_custom_features, size=lambda model: len(model_costs(model.name)),
    coefficients=_custom_coefficients))


def cost_terms() -> tuple[CostTerm, ...]:
    """Every registered term, in the order of the NLP's coefficient parameters."""
    return tuple(_TERMS)


def term_names() -> tuple[str, ...]:
    """The registered terms' names, in parameter order."""
    return _TERMS.names()


def cost_fields() -> dict:
    """The ``Cost`` schema's fields: ``{name: (type, FieldInfo)}`` (see :mod:`planner.problem`)."""
    out = {}
    for term in _TERMS:
        if term.spec is dict:
            out[term.name] = (dict[str, Number], Field(default_factory=dict, description=term.doc))
        elif term.spec is not None:
            out[term.name] = (term.spec | None, Field(default=None, description=term.doc))
        elif term.linear:
            out[term.name] = (Number, Field(default=0.0, description=term.doc))
        else:
            out[term.name] = (Annotated[Number, AfterValidator(nonnegative)],
                              Field(default=0.0, description=term.doc + "; >= 0"))
    return out


def parameter_slices(model: Model) -> dict[str, slice]:
    """Where each term's coefficients sit in the NLP's cost-parameter vector."""
    out, start = {}, 0
    for term in _TERMS:
        n = term.n_features(model)
        out[term.name] = slice(start, start + n)
        start += n
    return out


def weights(cost, model: Model) -> np.ndarray:
    """The NLP's cost parameters of a problem's ``cost`` table, every term's coefficients in
    registry order, shape (n_params,)."""
    parts = [term.coefficient_values(getattr(cost, term.name), model) for term in _TERMS]
    return np.concatenate(parts) if parts else np.zeros(0)


def compiled_terms(cost, model: Model) -> tuple:
    """The terms a problem's NLP contains: the ``always`` ones and the weighted others, by name, or
    ``(name, structure)`` for a term with a ``structure``."""
    weighted = weights(cost, model)
    out = []
    for name, sl in parameter_slices(model).items():
        term = _TERMS.get(name)
        if term.always or np.any(weighted[sl] != 0):
            out.append(name if term.structure is None else (name, term.structure(getattr(cost, name), model)))
    return tuple(out)


def _compiled(names: tuple) -> dict:
    """``{term name: its structure (None for a plain term)}`` of :func:`compiled_terms`' tuple."""
    return dict((n, None) if isinstance(n, str) else n for n in names)


def running_features(pt: Point, kind: str, model: Model, names: tuple[str, ...]) -> ca.SX:
    """The running features of the compiled terms ``names`` at one point, stacked in registry
    order (zeros where the term is not defined for the model kind; its weight is refused)."""
    parts = []
    compiled = _compiled(names)
    for term in _TERMS:
        if term.integrand is not None and term.name in compiled:
            n = term.n_features(model)
            if kind not in term.models:
                parts.append(ca.SX.zeros(n, 1))
            elif term.structure is not None:
                parts.append(term.integrand(pt, model, compiled[term.name]))
            else:
                parts.append(term.integrand(pt))
    return ca.vertcat(*parts)


def running_row(p_cost, model: Model, names: tuple[str, ...], running):
    """The coefficient-weighted sum of the running features, one value per column of ``running``
    (shape (n_running, m) -> (1, m)); 0 when no running term is compiled."""
    slices = parameter_slices(model)
    compiled = _compiled(names)
    row, r = 0, 0
    for term in _TERMS:
        sl = slices[term.name]
        n = sl.stop - sl.start
        if n == 0 or term.name not in compiled or term.integrand is None:
            continue
        row = row + p_cost[sl].T @ running[r:r + n, :]
        r += n
    return row


def running_integrand(model: Model, names: tuple[str, ...]) -> ca.Function | None:
    """``(x, u, qdd, p_cost) -> L``: the weighted running integrand of the compiled terms ``names``
    at one point, the function the NLP's quadrature integrates (``None`` without running terms).

    Shapes: x (nx,), u (nu,), qdd (nq,) for a mechanical model (empty for an ODE model), p_cost
    as :func:`weights`.  The collocation's objective error estimate integrates it exactly.
    Built once per model and term names (the build costs more than an evaluation).
    """
    cached = f"running_integrand{names!r}"
    if cached not in model.functions:
        model.functions[cached] = _running_integrand(model, names)
    return model.functions[cached]


def _running_integrand(model: Model, names: tuple[str, ...]) -> ca.Function | None:
    mech = model.mechanical
    nq = model.nq
    x, u = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu)
    a = ca.SX.sym("qdd", nq if mech else 0)
    empty = ca.SX.zeros(0, 1)
    pt = Point(x=x, u=u, q=x[:nq], qd=x[nq:] if mech else empty, qdd=a if mech else empty)
    p_cost = ca.SX.sym("p_cost", max(sl.stop for sl in parameter_slices(model).values()))
    row = running_row(p_cost, model, names, running_features(pt, model.kind, model, names))
    if isinstance(row, int):
        return None
    return ca.Function("running_integrand", [x, u, a, p_cost], [row])


def objective(p_cost: ca.SX, model: Model, names: tuple[str, ...], running: ca.SX,
              totals: Totals) -> tuple[ca.SX, ca.SX]:
    """``(running row (1, Mf), total value)``: the coefficient-weighted running features (to be
    integrated by the caller) and the sum of the total terms.

    Args:
        p_cost: the cost parameters, shape (n_params, 1) (see :func:`weights`).
        model: the model.
        names: the compiled terms (:func:`compiled_terms`).
        running: the running features at the collocation points, shape (n_running, Mf).
        totals: the whole-trajectory quantities.
    """
    slices = parameter_slices(model)
    compiled = _compiled(names)
    total = 0
    for term in _TERMS:
        sl = slices[term.name]
        if sl.stop == sl.start or term.name not in compiled or term.integrand is not None:
            continue
        if model.kind in term.models:
            features = term.total(totals) if term.structure is None else term.total(totals, compiled[term.name])
            total = total + p_cost[sl].T @ features
    return running_row(p_cost, model, names, running), total


def check_cost_table(model: Model, cost) -> None:
    """Check the structured entries against the model (vector lengths, component names).

    Raises:
        ProblemError: ``cost.<name>.<field>``.
    """
    for term in _TERMS:
        entry = getattr(cost, term.name)
        if term.spec is not None and entry is not None:
            term.coefficient_values(entry, model)
            if term.structure is not None and model.kind in term.models:
                term.structure(entry, model)


def check_terms(model: Model, cost, retiming_method: str | None = None) -> None:
    """Refuse a weighted term the model (or the retiming method) cannot honour, naming its field.

    Args:
        model: the problem's model.
        cost: the problem's ``cost`` table.
        retiming_method: the method's name when it is a time-optimal retiming method.

    Raises:
        ProblemError: ``cost.<name>``.
    """
    check_cost_table(model, cost)
    for term in _TERMS:
        entry = getattr(cost, term.name)
        if not term.active(entry):
            continue
        if model.kind not in term.models:
            raise ProblemError(f"cost.{term.name}", f"not defined for the explicit-ODE model {model.name}")
        if retiming_method is not None and not term.retiming:
            raise ProblemError(f"cost.{term.name}", f"{retiming_method} computes the time-optimal (or fixed-duration) "
                                                    "motion and takes no other cost terms; use method = \"collocation\"")
    if retiming_method is not None and np.any(weights(cost, model)[parameter_slices(model)["custom"]] != 0):
        raise ProblemError("cost.custom", f"model {model.name} has custom cost terms, which {retiming_method} cannot "
                                          "honour; set their weights to 0 or use method = \"collocation\"")


__all__ = ["CostTerm", "Point", "Totals", "running_row", "running_integrand", "StateTracking", "FinalState", "FinalValue", "CustomCost",
           "register_term", "register_model_cost", "model_costs", "cost_terms", "term_names", "cost_fields",
           "parameter_slices", "weights", "compiled_terms", "running_features", "objective", "check_terms",
           "check_cost_table", "state_component", "param_table", "derivative_gram"]
