"""The main job: the seed arm's H, V, G at a sample state, and a 2 s forward simulation."""

import numpy as np
from scipy.integrate import solve_ivp

from planner.dynamics import build_model, seed_arm_hvg


def main() -> None:
    model = build_model("arm2")
    q, qd = np.array([0.3, -0.5]), np.array([0.2, 0.1])
    print(f"arm2 at q = {q}, qd = {qd}")
    print("H (Newton-Euler) =\n", model.mass_matrix(q))
    print("V (Coriolis)     =", model.coriolis(q, qd))
    print("G (gravity)      =", model.gravity(q))
    H, V, G = seed_arm_hvg(q, qd, **{k: model.params[k] for k in ("m1", "m2", "a1", "r01", "r12", "I1_33", "I2_33", "g")})
    print("seed closed form agrees to", max(np.abs(H - model.mass_matrix(q)).max(), np.abs(G - model.gravity(q)).max()))
    sim = solve_ivp(lambda t, x: model.ode(x, np.zeros(2)), (0, 2), np.r_[q, qd], method="DOP853", rtol=1e-10, atol=1e-10)
    print("state after 2 s with zero torque:", sim.y[:, -1])


if __name__ == "__main__":
    main()
