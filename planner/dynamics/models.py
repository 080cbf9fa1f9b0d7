"""Models: a chain (or an explicit ODE) with its parameters, actuation and compiled functions.

A *model family* (``acrobot``, ``cartpole``, ...) knows its parameter names, defaults and
bounds, and how to build a :class:`~planner.dynamics.chain.Chain` from parameter values.  The
chain is built once per structure with **symbolic** parameters, so every compiled CasADi
function takes the parameter vector ``p`` as its last argument: the NLP can keep model
parameters as NLP parameters and a new parameter set needs no new compilation.

Mechanical models obey ``M(q) qdd + c(q, qd) + g(q) + D qd = B u`` where ``u`` are the actuator
efforts (N m or N), ``B`` is the actuation selection matrix and ``D`` the viscous damping.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from planner.dynamics.chain import Chain
from planner.dynamics.compiled import compile_chain
from planner.dynamics.families import Family, ListParam, Param, check_value
from planner.errors import ModelError, UnknownModelError, listing
from planner.numeric import call

ROWS_CHUNK = 1024  # samples per call of the mapped inverse dynamics (Model.inverse_dynamics_rows)


_REGISTRY: dict[str, Family] = {}
MODELS_LISTED = 64  # an unknown model's message lists every registered one up to this many


@dataclass(frozen=True, eq=False)
class Model:
    """A model with validated parameter values and its compiled symbolic functions.

    Every ``f_*`` attribute is a :class:`casadi.Function` whose last argument is the parameter
    vector ``p`` (shape (np, 1)); the numeric methods bind ``p`` to :attr:`param_values`.

    Attributes:
        name: family name.
        kind: ``mechanical`` or ``ode``.
        nq: number of generalized coordinates (ode models: the state size).
        nu: number of actuator inputs.
        nx: state size (``2 nq`` for mechanical models).
        param_names: names of the entries of the parameter vector.
        param_values: the parameter vector, shape (np,).
        structure: hashable key of everything that changes the symbolic structure.
        B: actuation selection matrix, shape (nq, nu) (mechanical models).
        joint_types: ``revolute``/``prismatic`` per coordinate (mechanical models).
        state_names, input_names: labels for outputs.
        joint_names: one name per coordinate (ode models: the state names), as ROS ``joint_names``.
        actuator_names: one name per input: the joint it drives (ode models: the input names).
    """

    name: str
    kind: str
    nq: int
    nu: int
    nx: int
    param_names: tuple[str, ...]
    param_values: np.ndarray
    structure: tuple
    B: np.ndarray
    joint_types: tuple[str, ...]
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    functions: dict = field(repr=False)
    chain: Chain | None = field(default=None, repr=False)
    joint_names: tuple[str, ...] = ()
    actuator_names: tuple[str, ...] = ()
    robot: object = field(default=None, repr=False)  # a URDF model's planner.dynamics.urdf.Robot (frames, capsules)

    @property
    def mechanical(self) -> bool:
        """A rigid-body model (``M(q) qdd + c + g + D qd = B u``: positions, velocities, accelerations);
        ``False`` for an explicit ODE ``x' = f(x, u)`` whose ``q`` is its state."""
        return self.kind == "mechanical"

    @property
    def joint_units(self) -> tuple[str, ...]:
        """The SI unit of each coordinate: ``rad`` (revolute), ``m`` (prismatic), ``""`` (ODE states)."""
        if not self.mechanical:
            return ("",) * self.nq
        return tuple("m" if jt == "prismatic" else "rad" for jt in self.joint_types)

    @property
    def actuator_units(self) -> tuple[str, ...]:
        """The SI unit of each input: ``N m`` on a revolute joint, ``N`` on a prismatic one, ``""`` (ODE)."""
        if not self.mechanical:
            return ("",) * self.nu
        driven = np.argmax(np.abs(self.B), axis=0)
        return tuple("N" if self.joint_types[k] == "prismatic" else "N m" for k in driven)

    # --- compiled functions (symbolic in p) -------------------------------------------------
    @property
    def f_ode(self) -> ca.Function:
        """``xdot = f_ode(x, u, p)``; mechanical: ``x = [q, qd]``."""
        return self.functions["ode"]

    @property
    def f_inverse_dynamics(self) -> ca.Function:
        """``Q = f(q, qd, qdd, p)``: generalized force needed, damping included (= ``B u``)."""
        return self._mech("inverse_dynamics")

    @property
    def f_forward_dynamics(self) -> ca.Function:
        """``qdd = f(q, qd, u, p)``, by a linear solve with the mass matrix."""
        return self._mech("forward_dynamics")

    def _mech(self, key: str) -> ca.Function:
        if key not in self.functions:
            raise ModelError("model.name", f"model {self.name!r} is an explicit ODE; it has no {key}")
        return self.functions[key]

    # --- numeric helpers ---------------------------------------------------------------------
    def _call(self, key: str, *args) -> np.ndarray:
        out = self._mech(key)(*args, self.param_values)
        return np.array(out, dtype=float).squeeze(axis=-1) if out.shape[1] == 1 else np.array(out)

    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """Generalized forces ``M qdd + c + g + D qd``, shape (nq,)."""
        return self._call("inverse_dynamics", q, qd, qdd)

    def rows_function(self) -> ca.Function:
        """The inverse dynamics mapped over ``ROWS_CHUNK`` samples: ``(q, qd, qdd (nq, ROWS_CHUNK), p) -> (nq, ROWS_CHUNK)``,
        built once per model (building a map costs about half a call)."""
        mapped = self.functions.get("inverse_dynamics_rows")
        if mapped is None:
            mapped = self.functions["inverse_dynamics_rows"] = self._mech("inverse_dynamics").map(ROWS_CHUNK)
        return mapped

    def inverse_dynamics_rows(self, q, qd, qdd, mapped: ca.Function | None = None) -> np.ndarray:
        """:meth:`inverse_dynamics` for rows of samples, each array shape (m, nq) -> (m, nq).

        Evaluated in chunks of ``ROWS_CHUNK`` by :meth:`rows_function`, or by ``mapped``, a
        function of the same signature (e.g. its compiled copy).
        """
        q, qd, qdd = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (q, qd, qdd))
        m, nq = q.shape
        mapped = mapped if mapped is not None else self.rows_function()
        out = np.empty((m, nq))
        for start in range(0, m, ROWS_CHUNK):
            stop = min(m, start + ROWS_CHUNK)
            blocks = []
            for a in (q, qd, qdd):  # samples in rows: the column-major memory of (nq, ROWS_CHUNK)
                block = np.zeros((ROWS_CHUNK, nq))
                block[: stop - start] = a[start:stop]
                blocks.append(block.T)
            (res,) = call(mapped, *blocks, self.param_values)
            out[start:stop] = res[:, : stop - start].T
        return out

    def mass_matrix(self, q) -> np.ndarray:
        """Joint-space mass matrix ``M(q)``, shape (nq, nq)."""
        return np.array(self._mech("mass_matrix")(q, self.param_values), dtype=float)

    def bias(self, q, qd) -> np.ndarray:
        """``c(q, qd) + g(q) + D qd`` (the inverse dynamics at zero acceleration), shape (nq,)."""
        return self._call("bias", q, qd)

    def gravity(self, q) -> np.ndarray:
        """Gravity term ``g(q)``, shape (nq,)."""
        return self._call("gravity", q)

    def coriolis(self, q, qd) -> np.ndarray:
        """Coriolis and centrifugal term ``c(q, qd)`` (no gravity, no damping), shape (nq,)."""
        return self._call("coriolis", q, qd)

    def forward_dynamics(self, q, qd, u) -> np.ndarray:
        """Accelerations ``qdd`` for actuator inputs ``u``, shape (nq,)."""
        return self._call("forward_dynamics", q, qd, u)

    def ode(self, x, u) -> np.ndarray:
        """State derivative, shape (nx,)."""
        return np.array(self.functions["ode"](x, u, self.param_values), dtype=float).ravel()

    def energy(self, q, qd) -> tuple[float, float]:
        """``(kinetic, potential)`` energy, J."""
        kin, pot = self._mech("energy")(q, qd, self.param_values)
        return float(kin), float(pot)

    def kinematics(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Base-frame positions of joint origins and centres of mass, each shape (3, nq)."""
        o, c = self._mech("kinematics")(q, self.param_values)
        return np.array(o, dtype=float), np.array(c, dtype=float)

    @property
    def params(self) -> dict[str, float]:
        """Parameter values by name."""
        return dict(zip(self.param_names, self.param_values.tolist()))

    def actuated_force(self, u) -> np.ndarray:
        """``B u``, shape (nq,)."""
        return self.B @ np.asarray(u, dtype=float)


def _flatten(family: Family, params: Mapping) -> tuple[list[str], list[float], tuple]:
    """Validate user parameters; return flat names, values and the structural key."""
    if not isinstance(params, Mapping):
        raise ModelError("model.params", f"expected a table of parameters, got {type(params).__name__}")
    known = {p.name for p in family.params} | set(family.options)
    for key in params:
        if key not in known:
            raise ModelError(f"model.params.{key}",
                             f"unknown parameter for model {family.name!r} (known: {listing(known)})")
    names: list[str] = []
    values: list[float] = []
    lengths: dict[str, int] = {}
    for spec in family.params:
        fname = f"model.params.{spec.name}"
        if isinstance(spec, Param):
            names.append(spec.name)
            values.append(check_value(fname, params.get(spec.name, spec.default), spec.bound))
            continue
        if spec.name not in params and spec.optional:
            continue
        raw = params.get(spec.name, spec.default)
        if isinstance(raw, (str, bytes)) or not isinstance(raw, Sequence):
            raise ModelError(fname, f"expected a list of numbers, got {type(raw).__name__}")
        if len(raw) == 0:
            raise ModelError(fname, "expected at least one value")
        lengths[spec.name] = len(raw)
        for k, v in enumerate(raw):
            names.append(f"{spec.name}[{k}]")
            values.append(check_value(f"{fname}[{k}]", v, spec.bound))
    if lengths:
        first, n = next(iter(lengths.items()))
        for key, m in lengths.items():
            if m != n:
                raise ModelError(f"model.params.{key}",
                                 f"expected {n} values (as many as {first}), got {m}")
        # optional lists left out default to zeros of the chain's length
        for spec in family.params:
            if isinstance(spec, ListParam) and spec.optional and spec.name not in lengths:
                names.extend(f"{spec.name}[{k}]" for k in range(n))
                values.extend([0.0] * n)
        structure = (family.name, n)
    else:
        structure = (family.name,)
    return names, values, structure


MIN_JOINT_INERTIA = 1e-9  # kg m^2: below it the last link's mass matrix entry is numerically singular


def _table(names: Sequence[str], values: Sequence[float]) -> dict:
    """Flat parameter values back into a table (lists for ``name[k]`` entries)."""
    table: dict = {}
    for name, v in zip(names, values):
        if "[" in name:
            table.setdefault(name.split("[")[0], []).append(v)
        else:
            table[name] = v
    return table


def last_link_has_inertia(field: str, inertia: float, mass: float, com: float) -> None:
    """The last link must have inertia about its joint, or M(q) is singular."""
    about_joint = inertia + mass * com**2
    if about_joint < MIN_JOINT_INERTIA:
        raise ModelError(field, f"the last link has no inertia about its joint ({about_joint:.3g} kg m^2): "
                                "its centre of mass lies on the joint axis and its own inertia is zero, "
                                "so the mass matrix is singular")


def _symbolic_params(names: Sequence[str]) -> tuple[ca.SX, dict]:
    p = ca.SX.sym("p", len(names))
    table: dict = {}
    for k, name in enumerate(names):
        if "[" in name:
            base = name.split("[")[0]
            table.setdefault(base, []).append(p[k])
        else:
            table[name] = p[k]
    return p, table


@lru_cache(maxsize=64)
def _compile(family_name: str, names: tuple[str, ...], structure: tuple, extra: tuple) -> tuple:
    """Compile a family's functions once per structure (parameter values stay symbolic)."""
    family = _REGISTRY[family_name]
    p, table = _symbolic_params(names)
    fn: dict[str, ca.Function] = {}
    if family.kind == "ode":
        x = ca.SX.sym("x", family.nx)
        u = ca.SX.sym("u", family.nu)
        xdot = ca.vertcat(family.build(x, u, table))
        if xdot.shape != (family.nx, 1):
            raise ModelError("model.name", f"ODE of {family_name!r} returned shape {xdot.shape}, expected ({family.nx}, 1)")
        fn["ode"] = ca.Function("ode", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"])
        return fn, None, np.zeros((family.nx, family.nu)), ()
    chain, actuated = family.build(table, extra)
    fn, B = compile_chain(chain, actuated, p)
    return fn, chain, B, tuple(j.type for j in chain.joints)


def family_of(name: object) -> Family:
    """The registered family ``name``.

    Raises:
        UnknownModelError: field ``model.name``, listing the registered models.
    """
    if not isinstance(name, str) or name not in _REGISTRY:
        raise UnknownModelError("model.name", f"unknown model {name!r} (known: {listing(_REGISTRY, MODELS_LISTED)})")
    return _REGISTRY[name]


def build_model(name: str, params: Mapping | None = None) -> Model:
    """Build a registered model with validated parameters.

    Args:
        name: registry name (see :func:`list_models`).
        params: parameter overrides by name; the rest take their defaults.

    Returns:
        The :class:`Model`.

    Raises:
        UnknownModelError: ``name`` is not registered (field ``model.name``).
        ModelError: a parameter is unknown, of the wrong type or out of bounds
            (field ``model.params.<name>``).
    """
    family = family_of(name)
    names, values, structure = _flatten(family, params or {})
    if family.check is not None:
        family.check(_table(names, values))
    extra = _structure_extra(family, params or {}, len(names))
    fn, chain, B, joint_types = _compile(name, tuple(names), structure, extra)
    if family.kind == "ode":
        state_names = family.state_names or tuple(f"x{k}" for k in range(family.nx))
        input_names = family.input_names or tuple(f"u{k}" for k in range(family.nu))
        return Model(name=name, kind="ode", nq=family.nx, nu=family.nu, nx=family.nx,
                     param_names=tuple(names), param_values=np.array(values, dtype=float),
                     structure=structure + (tuple(names),), B=B, joint_types=(),
                     state_names=state_names, input_names=input_names, functions=fn,
                     joint_names=state_names, actuator_names=input_names)
    n, nu = B.shape
    joints = family.joint_names if len(family.joint_names) == n else tuple(f"joint{k + 1}" for k in range(n))
    return Model(name=name, kind="mechanical", nq=n, nu=nu, nx=2 * n,
                 param_names=tuple(names), param_values=np.array(values, dtype=float),
                 structure=structure + extra, B=B, joint_types=joint_types,
                 state_names=tuple(f"q{k + 1}" for k in range(n)),
                 input_names=tuple(f"u{k + 1}" for k in range(nu)), functions=fn, chain=chain,
                 joint_names=joints, actuator_names=tuple(joints[int(k)] for k in np.argmax(np.abs(B), axis=0)))


def model_dims(name: str, params: Mapping | None = None) -> tuple[int, int, bool]:
    """``(nq, nu, mechanical)`` of a registered model, its parameters checked, without compiling it.

    Cheap (the symbolic chain is built, not its Newton–Euler functions): a service sizes a request
    with it before any worker builds the model.

    Raises:
        UnknownModelError, ModelError: as :func:`build_model`.
    """
    family = family_of(name)
    names, values, _structure = _flatten(family, params or {})
    if family.check is not None:
        family.check(_table(names, values))
    if family.kind == "ode":
        return family.nx, family.nu, False
    extra = _structure_extra(family, params or {}, len(names))
    _, table = _symbolic_params(tuple(names))
    chain, actuated = family.build(table, extra)
    return len(chain.joints), len(actuated), True


def _structure_extra(family: Family, params: Mapping, _np: int) -> tuple:
    """Structural (non-numeric) options: the actuated joints of a ``planar_chain``."""
    if "actuated" not in family.options:
        return ()
    n = len(params.get("masses", family.params[0].default))
    act = params.get("actuated")
    if act is None:
        return (tuple(range(n)),)
    fname = "model.params.actuated"
    if isinstance(act, (str, bytes)) or not isinstance(act, Sequence) or len(act) == 0:
        raise ModelError(fname, "expected a non-empty list of joint indices (0-based)")
    for k in act:
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < n:
            raise ModelError(fname, f"joint index {k!r} is not an integer in [0, {n - 1}]")
    if len(set(act)) != len(act):
        raise ModelError(fname, "joint indices must be distinct")
    return (tuple(sorted(int(k) for k in act)),)


def list_models() -> dict[str, Family]:
    """The registered model families by name."""
    return dict(_REGISTRY)


def model_catalog() -> dict[str, dict]:
    """Every registered family as JSON-ready data, by name: description, kind, parameters, options.

    The one walk over the registry: ``collocate models`` renders it as tables and the service's
    ``models`` key sends it as it is.
    """
    out: dict[str, dict] = {}
    for name, family in sorted(_REGISTRY.items()):
        params = []
        for p in family.params:
            listed = isinstance(p, ListParam)
            entry = {"name": p.name, "default": list(p.default) if listed else p.default, "doc": p.doc,
                     "bound": p.bound}
            if listed:
                entry["list"] = True
                entry["optional"] = p.optional
            params.append(entry)
        item: dict = {"description": family.description, "kind": family.kind, "params": params}
        if family.options:
            item["options"] = list(family.options)
        if family.joint_names:
            item["joint_names"] = list(family.joint_names)
        if family.kind == "ode":
            item.update(nx=family.nx, nu=family.nu, state_names=list(family.state_names),
                        input_names=list(family.input_names))
        out[name] = item
    for source in _CATALOG_SOURCES:
        out.update(source())
    return out


_CATALOG_SOURCES: list[Callable[[], dict[str, dict]]] = []


def add_catalog_source(source: Callable[[], dict[str, dict]]) -> None:
    """Let a model source outside the registry (the URDF robots) list its entries in :func:`model_catalog`."""
    if source not in _CATALOG_SOURCES:
        _CATALOG_SOURCES.append(source)


def chain_model(family: Family, params: Mapping | None, compiled: tuple[dict, Chain, np.ndarray],
                structure: tuple, joint_names: Sequence[str], robot: object = None) -> Model:
    """A mechanical :class:`Model` from functions compiled outside the registry (URDF robots).

    Args:
        family: an unregistered family: its name labels the model, its ``params`` are the
            parameter specifications (validated here like a registered family's).
        params: parameter overrides by name.
        compiled: ``(functions, chain, B)`` from :func:`compile_chain`.
        structure: hashable key of the compiled structure.
        joint_names: one name per joint, base to tip; each actuator takes its joint's name.
        robot: what the model came from (a URDF :class:`~planner.dynamics.urdf.Robot`), kept as ``model.robot``.
    """
    names, values, _ = _flatten(family, params or {})
    fn, chain, B = compiled
    n, nu = B.shape
    joints = tuple(joint_names)
    return Model(name=family.name, kind="mechanical", nq=n, nu=nu, nx=2 * n,
                 param_names=tuple(names), param_values=np.array(values, dtype=float),
                 structure=structure, B=B, joint_types=tuple(j.type for j in chain.joints),
                 state_names=tuple(f"q{k + 1}" for k in range(n)), input_names=tuple(f"u{k + 1}" for k in range(nu)),
                 functions=fn, chain=chain, joint_names=joints, robot=robot,
                 actuator_names=tuple(joints[int(k)] for k in np.argmax(np.abs(B), axis=0)))


def register(family: Family) -> Family:
    """Add a family to the registry (names are unique)."""
    if family.name in _REGISTRY:
        raise ModelError("model.name", f"a model named {family.name!r} is already registered")
    _REGISTRY[family.name] = family
    return family


def register_ode_model(name: str, f: Callable, nx: int, nu: int, params: Mapping[str, float] | None = None,
                       description: str = "custom explicit ODE model",
                       state_names: Sequence[str] = (), input_names: Sequence[str] = ()) -> Family:
    """Register a custom model given as an explicit ODE ``xdot = f(x, u, p)``.

    Args:
        name: registry name, used as ``model.name`` in problems.
        f: ``f(x, u, p) -> xdot`` on CasADi SX: ``x`` shape (nx, 1), ``u`` shape (nu, 1), ``p`` a
            dict of scalar SX by parameter name.
        nx, nu: state and input sizes.
        params: parameter names and default values.
        description: one line for listings.
        state_names, input_names: optional labels.

    Returns:
        The registered :class:`Family`.  In solutions of an ODE model, ``q`` holds the state
        ``x``, ``qd`` its time derivative and ``tau`` the input ``u``.
    """
    specs = tuple(Param(k, float(v), "custom parameter") for k, v in (params or {}).items())
    return register(Family(name=name, description=description, params=specs, kind="ode", build=f,
                           nx=int(nx), nu=int(nu), state_names=tuple(state_names), input_names=tuple(input_names)))
