"""The ``[feedback]`` section checked against its model: weights, perturbations and the mismatch, as arrays.

:func:`bind_feedback` turns a validated :class:`~planner.problem.schema.Feedback` into a
:class:`FeedbackBound` of the model's sizes (``nx`` states, ``nu`` actuators), or refuses it with
a :class:`~planner.errors.ProblemError` naming the field: a weight list of the wrong length, a
mismatch naming a parameter or a link the model does not have.  Signs and ranges (no negative
weight, ``R > 0``, factors > 0) are the schema's own checks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.dynamics import Model
from planner.errors import ProblemError, listing
from planner.problem.schema import DEFAULT_Q_POSITION, DEFAULT_Q_VELOCITY, Feedback


@dataclass(frozen=True)
class FeedbackBound:
    """A problem's ``[feedback]`` as arrays of its model's sizes.

    Attributes:
        spec: the section as given.
        Q: state weights, shape (nx,), >= 0.
        R: effort weights, shape (nu,), > 0.
        Qf: final-state weights, shape (nx,), or ``"auto"``, ``"lqr"``, ``"Q"``.
        perturbation: initial-state perturbation sizes, shape (nx,), state units.
        starts: ``each``, ``positions`` or ``nominal`` (see :class:`~planner.problem.schema.Feedback`).
        mismatch: the mismatched model's parameter vector, shape (np,), or ``None`` (no parameter mismatch).
        link_scales: ``((body index, factor), ...)``: the mismatched model's scaled link masses, by
            the index of the joint that moves the body (empty: none).
        tol: the largest final-state error a closed-loop run may end with.
        check: simulate the closed loop during verification.
    """

    spec: Feedback
    Q: np.ndarray
    R: np.ndarray
    Qf: np.ndarray | str
    perturbation: np.ndarray
    starts: str
    mismatch: np.ndarray | None
    link_scales: tuple[tuple[int, float], ...]
    tol: float
    check: bool

    @property
    def mismatched(self) -> bool:
        """True when a mismatched model is simulated too."""
        return self.mismatch is not None or bool(self.link_scales)


def _weights(field: str, value, n: int, what: str, model: Model) -> np.ndarray:
    """A scalar or a list of ``n`` as an array of ``n``."""
    if isinstance(value, list):
        if len(value) != n:
            raise ProblemError(field, f"expected one number or {n} value{'s' if n != 1 else ''} for model "
                                      f"{model.name} ({n} {what}), got {len(value)}")
        return np.array(value, dtype=float)
    return np.full(n, float(value))


def _states(model: Model) -> str:
    return "states: positions then velocities" if model.mechanical else "states"


def default_Q(model: Model) -> np.ndarray:
    """The state weight when ``feedback.Q`` is left out: 10 per position and 1 per velocity (ODE: 1 per state)."""
    if not model.mechanical:
        return np.full(model.nx, DEFAULT_Q_VELOCITY)
    return np.concatenate([np.full(model.nq, DEFAULT_Q_POSITION), np.full(model.nq, DEFAULT_Q_VELOCITY)])


def body_of(model: Model, name: str, field: str) -> int:
    """The index of the joint that moves the rigid body a link name (or a joint name) denotes.

    A URDF robot's links are named by the URDF (every link riding on the chain: the body it is
    fixed to); every mechanical model's joints by ``model.joint_names`` (the body each moves).

    Raises:
        ProblemError: naming ``field``: an ODE model, a name that is neither, or a link on the base.
    """
    if not model.mechanical:
        raise ProblemError(field, f"model {model.name} is an explicit ODE: it has no links (use feedback.mismatch "
                                  "with its parameters)")
    robot = model.robot
    frames = getattr(robot, "frames", None) or {}
    if name in frames:
        joint = int(frames[name].joint)
        if joint < 0:
            raise ProblemError(field, f"link {name!r} is fixed to the base: no joint moves it")
        return joint
    if name in model.joint_names:
        return model.joint_names.index(name)
    known = list(model.joint_names) + [k for k, v in frames.items() if v.joint >= 0]
    raise ProblemError(field, f"model {model.name} has no link or joint {name!r} (known: {listing(known)})")


def bind_feedback(feedback: Feedback | None, model: Model) -> FeedbackBound | None:
    """``[feedback]`` checked against ``model``; ``None`` when the problem has none.

    Raises:
        ProblemError: naming the field (``feedback.Q``, ``feedback.mismatch.<name>``...) and the reason.
    """
    if feedback is None:
        return None
    nx, nu = model.nx, model.nu
    states = _states(model)
    acts = "actuator" + ("s" if nu != 1 else "")
    if nu == 0:
        raise ProblemError("feedback", f"model {model.name} has no inputs to feed back to")
    Q = default_Q(model) if feedback.Q is None else _weights("feedback.Q", feedback.Q, nx, states, model)
    R = _weights("feedback.R", feedback.R, nu, acts, model)
    Qf = feedback.Qf if isinstance(feedback.Qf, str) else _weights("feedback.Qf", feedback.Qf, nx, states, model)
    perturbation = _weights("feedback.perturbation", feedback.perturbation, nx, states, model)
    mismatch = None
    if feedback.mismatch:
        mismatch = np.asarray(model.param_values, dtype=float).copy()
        names = list(model.param_names)
        for key, factor in feedback.mismatch.items():
            if key not in names:
                raise ProblemError(f"feedback.mismatch.{key}", f"model {model.name} has no parameter {key!r} "
                                                               f"(known: {listing(names)})")
            mismatch[names.index(key)] *= factor
    scales: dict[int, float] = {}
    for key, factor in feedback.mismatch_link_mass.items():
        field = f"feedback.mismatch_link_mass.{key}"
        body = body_of(model, key, field)
        if body in scales:
            raise ProblemError(field, f"names the same rigid body as another entry (the one moved by joint "
                                      f"{model.joint_names[body]!r})")
        scales[body] = float(factor)
    return FeedbackBound(spec=feedback, Q=Q, R=R, Qf=Qf, perturbation=perturbation, starts=feedback.starts,
                         mismatch=mismatch, link_scales=tuple(sorted(scales.items())), tol=float(feedback.tol),
                         check=bool(feedback.check))


__all__ = ["FeedbackBound", "bind_feedback", "default_Q", "body_of"]
