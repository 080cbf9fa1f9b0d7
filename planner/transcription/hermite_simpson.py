"""Hermite–Simpson collocation, separated form (Lobatto IIIA, 3 points): fourth order.

The midpoint state and control are decision variables (the *separated* form).  The compressed
form eliminates the midpoint state; with CasADi's sparse exact Hessians the separated form keeps
every constraint local and sparse, which IPOPT factorizes faster (see bench/bench_planner.py).
Interpolation: cubic state, quadratic control.
"""

from planner.transcription.base import Scheme

HERMITE_SIMPSON = Scheme("hermite_simpson", (0.0, 0.5, 1.0), includes_start=True, order=4,
                         interpolation="hermite_simpson: cubic state, quadratic control (Kelly 2017)")
