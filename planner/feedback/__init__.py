"""Feedback: the time-varying LQR gains along a returned trajectory (``[feedback]``).

- :mod:`~planner.feedback.linearize`: the model's CasADi Jacobians ``A = df/dx``, ``B = df/du`` and
  the trajectory's state and effort polynomials they are evaluated on;
- :mod:`~planner.feedback.tail`: the algebraic Riccati tail, the infinite-horizon LQR cost-to-go of
  the final state's equilibrium (``feedback.Qf = "lqr"``);
- :mod:`~planner.feedback.riccati`: the Riccati differential equation integrated backward over every
  interval (CVODES), and the gains fitted as polynomials per interval;
- :mod:`~planner.feedback.gains`: :func:`lqr_gains`, all of them together: the
  :class:`~planner.results.solution.Gains` of an answer.

The closed-loop simulation that checks the gains is verification's
(:mod:`planner.verify.closed_loop`), on verification's integrators.
"""

from planner.feedback.gains import lqr_gains
from planner.feedback.linearize import jacobians, state_pieces
from planner.feedback.riccati import backward_riccati
from planner.feedback.tail import equilibrium_input, lqr_tail

__all__ = ["lqr_gains", "jacobians", "state_pieces", "backward_riccati", "lqr_tail", "equilibrium_input"]
