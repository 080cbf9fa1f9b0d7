"""Newton–Euler against the seed's closed form, against pin's RNEA, and against energy balance."""

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from planner.dynamics import build_model, list_models, register_ode_model, seed_arm_hvg, seed_arm_torque
from planner.errors import ModelError, UnknownModelError

RNG = np.random.default_rng(20261213)


def _random_arm_params(rng):
    return dict(m1=rng.uniform(0.1, 5), m2=rng.uniform(0.1, 5), a1=rng.uniform(0.1, 2),
                r01=rng.uniform(-1, 1), r12=rng.uniform(-1, 1), I1_33=rng.uniform(0, 1),
                I2_33=rng.uniform(0, 1), g=rng.uniform(0, 20))


def _close(a, b, tol=1e-10):
    scale = max(1.0, float(np.max(np.abs(b))))
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) <= tol * scale


def test_newton_euler_equals_seed_closed_form_on_200_random_states():
    worst = 0.0
    for _ in range(200):
        params = _random_arm_params(RNG)
        model = build_model("arm2", params)
        q, qd, qdd = RNG.uniform(-4, 4, size=(3, 2))
        tau_ne = model.inverse_dynamics(q, qd, qdd)
        tau_seed = seed_arm_torque(q, qd, qdd, **params)
        H, V, G = seed_arm_hvg(q, qd, **params)
        assert _close(tau_ne, tau_seed)
        assert _close(model.mass_matrix(q), H)
        assert _close(model.gravity(q), G)
        assert _close(model.coriolis(q, qd), V)
        worst = max(worst, float(np.max(np.abs(tau_ne - tau_seed))))
    assert worst < 1e-10 * 1e3


def test_seed_closed_form_symbolic_and_numeric_agree():
    import casadi as ca
    params = _random_arm_params(RNG)
    q, qd = ca.SX.sym("q", 2), ca.SX.sym("qd", 2)
    H, V, G = seed_arm_hvg(q, qd, **params)
    f = ca.Function("f", [q, qd], [H, V, G])
    qv, qdv = RNG.normal(size=(2, 2))
    Hn, Vn, Gn = seed_arm_hvg(qv, qdv, **params)
    Hs, Vs, Gs = (np.array(x) for x in f(qv, qdv))
    assert _close(Hs, Hn) and _close(Vs.ravel(), Vn) and _close(Gs.ravel(), Gn)


# --- pin (Pinocchio) as an independent oracle ---------------------------------------------------

def _pin_planar(masses, coms, inertias, lengths, g, first_prismatic_x=False):
    model = pin.Model()
    parent = 0
    for i, (m, c, i33) in enumerate(zip(masses, coms, inertias)):
        origin = np.zeros(3) if i == 0 else np.array([lengths[i - 1], 0.0, 0.0])
        if first_prismatic_x and i == 0:
            joint = pin.JointModelPX()
            origin = np.zeros(3)
        else:
            joint = pin.JointModelRZ()
        if first_prismatic_x and i == 1:
            origin = np.zeros(3)
        jid = model.addJoint(parent, joint, pin.SE3(np.eye(3), origin), f"j{i}")
        inertia = np.diag([0.0, 0.0, i33])
        model.appendBodyToJoint(jid, pin.Inertia(m, np.array([c, 0.0, 0.0]), inertia), pin.SE3.Identity())
        parent = jid
    model.gravity.linear = np.array([0.0, -g, 0.0])
    return model


def _pin_rnea(pm, q, qd, qdd):
    return pin.rnea(pm, pm.createData(), np.asarray(q, float), np.asarray(qd, float), np.asarray(qdd, float))


@pytest.mark.parametrize("trial", range(20))
def test_arm2_matches_pin_rnea(trial):
    p = _random_arm_params(RNG)
    model = build_model("arm2", p)
    pm = _pin_planar([p["m1"], p["m2"]], [p["r01"], p["r12"]], [p["I1_33"], p["I2_33"]], [p["a1"]], p["g"])
    for _ in range(5):
        q, qd, qdd = RNG.uniform(-4, 4, size=(3, 2))
        assert _close(model.inverse_dynamics(q, qd, qdd), _pin_rnea(pm, q, qd, qdd))
        assert _close(model.mass_matrix(q), pin.crba(pm, pm.createData(), q))


@pytest.mark.parametrize("trial", range(20))
def test_three_link_planar_chain_matches_pin_rnea(trial):
    masses = RNG.uniform(0.1, 3, 3)
    lengths = RNG.uniform(0.2, 2, 3)
    coms = RNG.uniform(-1, 1, 3)
    inertias = RNG.uniform(0, 1, 3)
    g = RNG.uniform(0, 20)
    model = build_model("planar_chain", {"masses": masses.tolist(), "lengths": lengths.tolist(),
                                         "coms": coms.tolist(), "inertias": inertias.tolist(), "g": g})
    pm = _pin_planar(masses, coms, inertias, lengths, g)
    for _ in range(5):
        q, qd, qdd = RNG.uniform(-4, 4, size=(3, 3))
        assert _close(model.inverse_dynamics(q, qd, qdd), _pin_rnea(pm, q, qd, qdd))
        assert _close(model.forward_dynamics(q, qd, model.inverse_dynamics(q, qd, qdd)), qdd, 1e-9)


@pytest.mark.parametrize("trial", range(20))
def test_cartpole_matches_pin_rnea(trial):
    p = dict(m_cart=RNG.uniform(0.1, 5), m_pole=RNG.uniform(0.1, 2), l=RNG.uniform(0.1, 2),
             I_pole=RNG.uniform(0, 0.5), g=RNG.uniform(0, 20))
    model = build_model("cartpole", p)
    pm = _pin_planar([p["m_cart"], p["m_pole"]], [0.0, p["l"]], [0.0, p["I_pole"]], [0.0], p["g"],
                     first_prismatic_x=True)
    for _ in range(5):
        q, qd, qdd = RNG.uniform(-4, 4, size=(3, 2))
        assert _close(model.inverse_dynamics(q, qd, qdd), _pin_rnea(pm, q, qd, qdd))


def test_damping_and_actuation():
    model = build_model("acrobot", {"b1": 0.2, "b2": 0.3})
    undamped = build_model("acrobot")
    q, qd, qdd = RNG.normal(size=(3, 2))
    assert _close(model.inverse_dynamics(q, qd, qdd) - undamped.inverse_dynamics(q, qd, qdd), [0.2 * qd[0], 0.3 * qd[1]])
    assert model.B.tolist() == [[0.0], [1.0]]
    assert build_model("pendubot").B.tolist() == [[1.0], [0.0]]
    assert build_model("cartpole").B.tolist() == [[1.0], [0.0]]
    # forward dynamics inverts inverse dynamics for the actuated part
    u = np.array([1.7])
    acc = model.forward_dynamics(q, qd, u)
    assert _close(model.inverse_dynamics(q, qd, acc), model.B @ u, 1e-9)


def test_spong_acrobot_defaults():
    p = build_model("acrobot").params
    assert (p["m1"], p["m2"], p["a1"], p["r01"], p["r12"], p["I1_33"], p["I2_33"]) == (1, 1, 1, 0.5, 1, 0.083, 0.33)
    c = build_model("cartpole").params
    assert (c["m_cart"], c["m_pole"], c["l"]) == (1.0, 0.3, 0.5)


def _simulate(model, x0, T, u_of_t):
    sol = solve_ivp(lambda t, x: model.ode(x, u_of_t(t)), (0, T), x0, method="DOP853", rtol=1e-12, atol=1e-12,
                    dense_output=True)
    assert sol.success
    return sol


@pytest.mark.parametrize("name", ["pendulum", "arm2", "acrobot", "cartpole", "planar_chain"])
def test_energy_is_conserved_without_torque_or_damping(name):
    model = build_model(name)
    n = model.nq
    x0 = np.concatenate([RNG.uniform(-1, 1, n), RNG.uniform(-1, 1, n)])
    sol = _simulate(model, x0, 5.0, lambda t: np.zeros(model.nu))
    energies = [sum(model.energy(x[:n], x[n:])) for x in sol.y.T]
    e0 = energies[0]
    scale = max(abs(e0), model.energy(x0[:n], x0[n:])[0], 1.0)
    assert max(abs(e - e0) for e in energies) / scale < 1e-8


def test_power_balance_with_torque_and_damping():
    model = build_model("arm2", {"b1": 0.1, "b2": 0.05})
    u_of_t = lambda t: np.array([np.sin(3 * t), 0.5 * np.cos(2 * t)])
    x0 = np.array([0.3, -0.2, 0.1, 0.4])
    sol = _simulate(model, x0, 2.0, u_of_t)
    ts = np.linspace(0.1, 1.9, 40)
    h = 1e-4
    for t in ts:
        e = lambda s: sum(model.energy(sol.sol(s)[:2], sol.sol(s)[2:]))
        dedt = (e(t + h) - e(t - h)) / (2 * h)
        qd = sol.sol(t)[2:]
        power = model.actuated_force(u_of_t(t)) @ qd - (0.1 * qd[0] ** 2 + 0.05 * qd[1] ** 2)
        assert abs(dedt - power) < 1e-6 * max(1.0, abs(power))


def test_kinematics_of_the_arm():
    model = build_model("arm2", {"a1": 2.0, "r12": 0.5})
    origins, coms = model.kinematics([np.pi / 2, -np.pi / 2])
    assert np.allclose(origins[:, 1], [0.0, 2.0, 0.0])
    assert np.allclose(coms[:, 1], [0.5, 2.0, 0.0])


@pytest.mark.parametrize("name, params, field", [
    ("arm2", {"m1": -1.0}, "model.params.m1"),
    ("arm2", {"m1": 0.0}, "model.params.m1"),
    ("arm2", {"I1_33": -0.1}, "model.params.I1_33"),
    ("arm2", {"a1": float("nan")}, "model.params.a1"),
    ("arm2", {"g": float("inf")}, "model.params.g"),
    ("arm2", {"m1": "heavy"}, "model.params.m1"),
    ("arm2", {"mass": 1.0}, "model.params.mass"),
    ("cartpole", {"l": -0.5}, "model.params.l"),
    ("planar_chain", {"masses": [1, 1], "lengths": [1, 1, 1], "coms": [0.5, 0.5], "inertias": [0.1, 0.1]},
     "model.params.lengths"),
    ("planar_chain", {"masses": [1, -1, 1]}, "model.params.masses[1]"),
    ("planar_chain", {"masses": 3.0}, "model.params.masses"),
    ("planar_chain", {"actuated": [5]}, "model.params.actuated"),
    ("planar_chain", {"actuated": [0, 0]}, "model.params.actuated"),
])
def test_bad_parameters_raise_one_typed_error_naming_the_field(name, params, field):
    with pytest.raises(ModelError) as err:
        build_model(name, params)
    assert err.value.field == field
    assert field in str(err.value)


def test_unknown_model_name():
    with pytest.raises(UnknownModelError) as err:
        build_model("quadrotor")
    assert err.value.field == "model.name" and err.value.code == "UNKNOWN_MODEL"
    assert "acrobot" in str(err.value)


def test_registry_lists_every_family_with_documented_defaults():
    fams = list_models()
    for name in ("pendulum", "arm2", "acrobot", "pendubot", "cartpole", "planar_chain", "point_mass"):
        assert name in fams and fams[name].description
        assert all(p.doc for p in fams[name].params)


def test_custom_ode_model():
    if "test_decay" not in list_models():  # the registry is per process; a second run must not re-register
        register_ode_model("test_decay", lambda x, u, p: -p["k"] * x + u, nx=1, nu=1, params={"k": 2.0})
    model = build_model("test_decay", {"k": 3.0})
    assert not model.mechanical and model.nx == 1
    assert np.allclose(model.ode([1.0], [0.5]), [-2.5])
    with pytest.raises(ModelError):
        model.mass_matrix([0.0])


def test_compiled_functions_are_shared_across_parameter_values():
    a = build_model("acrobot", {"m1": 2.0})
    b = build_model("acrobot", {"m1": 3.0})
    assert a.functions is b.functions and a.structure == b.structure


def test_a_last_link_without_inertia_about_its_joint_is_refused():
    with pytest.raises(ModelError) as err:
        build_model("arm2", {"r12": 0.0, "I2_33": 0.0})
    assert err.value.field == "model.params.I2_33" and "singular" in str(err.value)


def test_inverse_dynamics_rows_equals_the_pointwise_call_across_chunks():
    from planner.dynamics.models import ROWS_CHUNK
    model = build_model("planar_chain", {"damping": [0.1, 0.2, 0.3]})
    m = ROWS_CHUNK + 37  # more rows than one chunk
    q, qd, qdd = RNG.uniform(-3, 3, size=(3, m, 3))
    rows = model.inverse_dynamics_rows(q, qd, qdd)
    assert rows.shape == (m, 3)
    for k in (0, ROWS_CHUNK - 1, ROWS_CHUNK, m - 1):
        assert _close(rows[k], model.inverse_dynamics(q[k], qd[k], qdd[k]))


# --- spatial chains against pin: the terms that vanish in the plane ------------------------------

def _random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def _random_spatial_chain(rng):
    """1-5 joints, revolute or prismatic about random unit axes, random fixed rotations and offsets,
    full (non-diagonal) inertia tensors, gravity in a random direction."""
    from planner.dynamics.chain import Chain, Joint, Link
    n = int(rng.integers(1, 6))
    joints, links = [], []
    pm = pin.Model()
    parent = 0
    for i in range(n):
        kind = "prismatic" if rng.uniform() < 0.3 else "revolute"
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        rot = _random_rotation(rng)
        origin = rng.uniform(-1, 1, 3)
        mass = rng.uniform(0.1, 3)
        com = rng.uniform(-0.5, 0.5, 3)
        a = rng.normal(size=(3, 3))
        inertia = a @ a.T + 0.05 * np.eye(3)
        joints.append(Joint(kind, origin=tuple(origin), axis=tuple(axis), rotation=tuple(map(tuple, rot))))
        links.append(Link(mass, tuple(com), tuple(map(tuple, inertia))))
        jm = pin.JointModelRevoluteUnaligned(*axis) if kind == "revolute" else pin.JointModelPrismaticUnaligned(*axis)
        jid = pm.addJoint(parent, jm, pin.SE3(rot, origin), f"j{i}")
        pm.appendBodyToJoint(jid, pin.Inertia(mass, com, inertia), pin.SE3.Identity())
        parent = jid
    gravity = rng.normal(size=3) * 5
    pm.gravity.linear = gravity
    return Chain(tuple(joints), tuple(links), tuple(gravity)), pm


@pytest.mark.parametrize("trial", range(15))
def test_spatial_chain_rnea_mass_matrix_and_bias_match_pin(trial):
    """Non-parallel axes, offsets, fixed rotations, full inertia tensors, prismatic joints: rules out
    errors in the terms a planar chain never exercises (gyroscopic omega x I omega, the
    omega_parent x z qd acceleration term, Coriolis of prismatic joints, off-diagonal inertia)."""
    import casadi as ca
    rng = np.random.default_rng(1000 + trial)
    chain, pm = _random_spatial_chain(rng)
    n = chain.n
    q, qd, qdd = (ca.SX.sym(s, n) for s in ("q", "qd", "qdd"))
    rnea = ca.Function("rnea", [q, qd, qdd], [chain.rnea(q, qd, qdd)])
    bias = ca.Function("bias", [q, qd], [chain.rnea(q, qd, ca.SX.zeros(n), gravity=False)])
    data = pm.createData()
    for _ in range(3):
        qv, qdv, qddv = rng.uniform(-2, 2, size=(3, n))
        expected = pin.rnea(pm, data, qv, qdv, qddv)
        assert _close(np.array(rnea(qv, qdv, qddv)).ravel(), expected)
        M = np.column_stack([np.array(rnea(qv, np.zeros(n), e)).ravel() - np.array(rnea(qv, np.zeros(n), np.zeros(n))).ravel()
                             for e in np.eye(n)])
        assert _close(M, pin.crba(pm, data, qv) if n == 1 else _sym(pin.crba(pm, data, qv)))
        g = pin.computeGeneralizedGravity(pm, data, qv)
        assert _close(np.array(bias(qv, qdv)).ravel(), pin.nonLinearEffects(pm, data, qv, qdv) - g)


def _sym(M):
    """pin's crba fills the upper triangle only."""
    return np.triu(M) + np.triu(M, 1).T
