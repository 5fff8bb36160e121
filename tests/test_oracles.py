"""Independent oracles for code the other tests compare only with itself.

Each test checks a controller, the filter's rows, the nominal model's Jacobian derivatives or the
CAN codec against something computed here from first principles: finite differences of forward
kinematics (the nominal model's site poses), the task frame (4.10)–(4.12) written out again from
the thesis, grasp maps built with ``np.cross``, the contact coordinates of §6.5.1 written out
again, and the protocol facts of docs/can_protocol.md. None of them calls the function under
test to make its expected value.

The mutation each test catches is named in its docstring. Each one was applied by hand, one at a
time, and seen to fail the test named:

(a) robust_tracking.py with r, ṙ, r̈ frozen at r(0)           → test_robust_tracking_*
(b) gfo.py without Pᵀ in the equality of (5.27)                → test_gfo_*
(c) safety_filter.py's contact-location rows without −J̇_r q̇   → test_filter_contact_location_*
(d) protocol.py's position scale 333 instead of 333.3          → test_can_*
"""

import math
import struct

import mujoco
import numpy as np
import pytest

from blindgrasp_gym.agents.gfo import GraspForcePolicy
from blindgrasp_gym.agents.robust_tracking import RobustTrackingPolicy
from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from blindgrasp_gym.grasp.friction import contact_frame
from blindgrasp_gym.hardware.protocol import (Frame, decode, decode_position, decode_torque,
                                              encode_position, encode_torque)
from blindgrasp_gym.models.nominal import NominalHand
from blindgrasp_gym.wrappers.grasp_model import BlindObjectModel, grasp_dynamics
from blindgrasp_gym.wrappers.safety_filter import GraspConstraintFilter, _derivative


# ----------------------------------------------------------------------------- helpers
def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def _rotvec(w):
    """exp([w]×), Rodrigues."""
    th = float(np.linalg.norm(w))
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    if th < 1e-300:
        return np.eye(3) + K
    return np.eye(3) + math.sin(th) / th * K + (1 - math.cos(th)) / th ** 2 * K @ K


def _vee(W):
    """ω from a (nearly) skew matrix W = [ω]×."""
    return 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])


def _fk(nom, q):
    """Fingertip-centre positions (n, 3) and frames (n, 3, 3) from forward kinematics alone."""
    nom.update(np.asarray(q, dtype=float))
    return nom.tip_positions().copy(), nom.tip_rotations().copy()


def _frame(p, order):
    """(4.10), (4.11): centroid p_a and R_pa = [ρ_x, ρ_y, ρ_z] of the fingertips ``p`` (n, 3)."""
    p1, p2, p3 = (p[k] for k in order)
    ry = (p1 - p2) / np.linalg.norm(p1 - p2)
    uz = np.cross(p3 - p1, p2 - p1)
    rz = uz / np.linalg.norm(uz)
    return p.mean(axis=0), np.column_stack([np.cross(ry, rz), ry, rz])


def _x(p, order, R0):
    """(4.12) x = (p_a, γ_a) with R0ᵀ R_pa = R_x(γ1) R_y(γ2) R_z(γ3) (γ2 = asin ρ_z1; the thesis
    prints √(1 − ρ_z1²), see task_frame.euler_xyz)."""
    pa, R = _frame(p, order)
    M = R0.T @ R
    return np.concatenate([pa, [math.atan2(-M[1, 2], M[2, 2]), math.asin(M[0, 2]),
                                math.atan2(-M[0, 1], M[0, 0])]])


def _fd_maps(nom, q, order, R0, h=1e-6):
    """Finite differences in q of forward kinematics: the fingertip Jacobians J (n, 3, m), ∂x/∂q
    (6, m) and ∂(p_a, θ_a)/∂q (6, m) (θ_a: R_pa's rotation, ω_a = Σ_j column_j q̇_j), and from
    them P = diag(I, R0 S(γ)) of (4.14) as the map with (ṗ_a, ω_a) = P ẋ for every q̇."""
    m = len(q)
    p0, _ = _fk(nom, q)
    _, R_a = _frame(p0, order)
    J = np.zeros((p0.shape[0], 3, m))
    Jx, Jw = np.zeros((6, m)), np.zeros((6, m))
    for j in range(m):
        dq = np.zeros(m)
        dq[j] = h
        pp, _ = _fk(nom, q + dq)
        pm, _ = _fk(nom, q - dq)
        J[:, :, j] = (pp - pm) / (2 * h)
        Jx[:, j] = (_x(pp, order, R0) - _x(pm, order, R0)) / (2 * h)
        (ap, Rp), (am, Rm) = _frame(pp, order), _frame(pm, order)
        Jw[:3, j] = (ap - am) / (2 * h)
        Jw[3:, j] = _vee((Rp - Rm) / (2 * h) @ R_a.T)
    P = Jw @ np.linalg.pinv(Jx)
    return J, Jx, P


def _grasp_map(points, ref):
    """[I … I; (p_i − p)× …] (3.3)/(4.19)/(5.11), column by column with np.cross."""
    n = len(points)
    G = np.zeros((6, 3 * n))
    for i in range(n):
        for k in range(3):
            e = np.eye(3)[k]
            G[:3, 3 * i + k] = e
            G[3:, 3 * i + k] = np.cross(points[i] - ref, e)
    return G


# ----------------------------------------------------------------------------- (a) tracking
def test_robust_tracking_output_follows_r_and_its_rates():
    """(4.47)–(4.50) against a moving reference (§4.6's rose curve), probed one input at a time.

    Catches mutation (a): ``act`` reading ``self.reference(0.0)`` (r, ṙ, r̈ frozen at r(0)) —
    seen failing with "step-1 torque does not depend on r(t): ‖Δu‖ = 0".

    Two policies see the same observations and references that agree at t = 0 and differ at
    t = T_s in one of r, ṙ, r̈ only. At step 0 the torques must agree; at step 1 the law gives
    Δu_m = M̂ K1 Δr (4.48), Δu_m = M̂ Δr̈ (4.48) and, for ṙ, Δu_m = M̂ (K2 + 1/(ε + T_s)) Δṙ:
    K2 ė of (4.48) plus the observer η̂ = (w + ė)/ε (4.49) with w from the backward-Euler step of
    (4.50) documented in the module, Δw = a Δṙ/(1 + a), a = T_s/ε. The torque difference is
    mapped back to fingertip forces with the finite-difference Jacobian and must be
    (Pᵀ Ĝ)† Δu_m (4.47) with P from finite differences of x(q) (4.10)–(4.14) and Ĝ the grasp
    map of the fingertip centres about p_a (4.19)."""
    env = BlindGraspEnv(hand="HandModel1", task="trajectory")
    obs, _ = env.reset(seed=0)
    obs = obs.astype(float)
    lay = env.obs_layout
    rng = np.random.default_rng(3)
    obs[lay["qdot"]] = rng.normal(0.0, 0.3, env.n_joints)      # a moving hand: ė ≠ 0
    M_hat, K1, K2, eps = 0.01, 1.0, 2.5, 0.001
    Ts = env.control_dt
    # A tilted reference rotation: γ ≠ 0, so S(γ) ≠ I in P (4.14).
    R0 = env.R0 @ _rx(0.3) @ _ry(-0.25)
    base = env.task.reference                                   # the rose curve, r(t) moving
    assert np.linalg.norm(base(Ts)[1]) > 0.01

    def torques(ref):
        pol = RobustTrackingPolicy(env, M_hat=M_hat, K1=K1, K2=K2, eps=eps, reference=ref)
        pol.R0 = R0
        return pol.act(obs), pol.act(obs)

    u0, u1 = torques(base)
    q = obs[lay["q"]]
    nom = NominalHand(env.hand)
    order = list(env.hand.frame_order)
    J, _, P = _fd_maps(nom, q, order, R0)
    p_t, _ = _fk(nom, q)
    G = _grasp_map(p_t, p_t.mean(axis=0))                       # (4.19)
    Jh = J.reshape(-1, env.n_joints)                            # (3n, m), square for HM1
    PtG_pinv = np.linalg.pinv(P.T @ G)
    D = np.array([0.01, -0.02, 0.015, 0.1, -0.05, 0.08])
    probes = {
        "r": (lambda t: (base(t)[0] + D * (t / Ts), base(t)[1], base(t)[2]), M_hat * K1 * D),
        "dr": (lambda t: (base(t)[0], base(t)[1] + D * (t / Ts), base(t)[2]),
               M_hat * (K2 + 1.0 / (eps + Ts)) * D),
        "ddr": (lambda t: (base(t)[0], base(t)[1], base(t)[2] + D * (t / Ts)), M_hat * D),
    }
    for name, (ref, du_m) in probes.items():
        v0, v1 = torques(ref)
        np.testing.assert_allclose(v0, u0, rtol=0, atol=1e-12,
                                   err_msg=f"{name}: step-0 torque changed (t = 0 is the same)")
        du = v1 - u1
        size, want = float(np.linalg.norm(du)), float(np.linalg.norm(Jh.T @ PtG_pinv @ du_m))
        assert size > 0.5 * want, f"step-1 torque does not depend on {name}(t): ‖Δu‖ = {size:.3g}"
        df = np.linalg.solve(Jh.T, du)                          # u = Ĵ_hᵀ f (4.47)
        np.testing.assert_allclose(df, PtG_pinv @ du_m, rtol=0,
                                   atol=1e-6 * np.linalg.norm(PtG_pinv @ du_m),
                                   err_msg=f"{name}: Δf ≠ (PᵀĜ)† Δu_m")
        np.testing.assert_allclose(P.T @ G @ df, du_m, rtol=0, atol=1e-6 * np.linalg.norm(du_m))


# ----------------------------------------------------------------------------- (b) GFO
def test_gfo_planned_forces_make_the_commanded_task_force():
    """(5.26)–(5.27) against the contact forces the GFO plans.

    Catches mutation (b): ``A = G @ R_pc`` (no Pᵀ in the equality of (5.27)) — seen failing
    with "Pᵀ Ĝ f ≠ u_m (5.27)", the moment rows off by up to 0.38 N·m. (The closed-loop GFO
    tests hold the grasp either way.)

    f_i = R_pc,i z_i (R_pc,i orthonormal with the unit touch normal as third column); the net
    force Σ f_i and moment Σ (p_c,i − p_a) × f_i (np.cross, contact points p_t + R_pf ℓ) mapped
    by Pᵀ — P from finite differences of the task state x(q) (4.10)–(4.14) — must equal
    u_m = −K_p e − K_i T_s e − K_d ẋ (5.14) with e and ẋ from the independent x(q); and
    u = Ĵ_hᵀ R_pc z + ĝ (5.26) with the finite-difference Jacobian (ĝ = 0: hand gravity off)."""
    env = BlindGraspEnv(hand="HandModel1")
    obs, _ = env.reset(seed=0)
    obs = obs.astype(float)
    lay, m, n = env.obs_layout, env.n_joints, len(env.fingers)
    rng = np.random.default_rng(1)
    qd = rng.normal(0.0, 0.3, m)
    obs[lay["qdot"]] = qd
    R0 = env.R0 @ _rx(0.3) @ _ry(-0.25)                         # γ ≠ 0: S(γ) ≠ I
    nom = NominalHand(env.hand)
    order = list(env.hand.frame_order)
    q = obs[lay["q"]]
    J, Jx, P = _fd_maps(nom, q, order, R0)
    p_t, R_pf = _fk(nom, q)
    x = _x(p_t, order, R0)
    assert np.abs(x[3:5]).min() > 0.1
    r = x + np.array([-0.002, 0.001, -0.003, -0.02, 0.015, -0.01])
    obs[lay["r"]] = r
    Kp, Ki, Kd = 10.02, 4.0, 4.05                               # table 5.1
    pol = GraspForcePolicy(env, K_p=Kp, K_i=Ki, K_d=Kd)
    pol.R0 = R0
    u = pol.act(obs)
    assert pol.last.solved, pol.last.status
    e = x - r
    u_m = -Kp * e - Ki * env.control_dt * e - Kd * (Jx @ qd)    # (5.14), first step
    z = pol.z_prev.reshape(n, 3)
    f = np.zeros((n, 3))
    p_c = p_t.copy()
    for i, fi in enumerate(env.fingers):
        assert obs[lay[f"{fi}/contact"].start] > 0.5
        nrm = obs[lay[f"{fi}/normal"]]
        Rc = contact_frame(nrm)
        np.testing.assert_allclose(Rc.T @ Rc, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(Rc[:, 2], nrm / np.linalg.norm(nrm), atol=1e-12)
        f[i] = Rc @ z[i]
        p_c[i] = p_t[i] + R_pf[i] @ obs[lay[f"{fi}/location"]]
    p_a = p_t.mean(axis=0)
    wrench = np.concatenate([f.sum(axis=0), sum(np.cross(p_c[i] - p_a, f[i]) for i in range(n))])
    np.testing.assert_allclose(P.T @ wrench, u_m, rtol=0, atol=1e-6 * np.linalg.norm(u_m),
                               err_msg="Pᵀ Ĝ f ≠ u_m (5.27)")
    np.testing.assert_allclose(u, np.einsum("nim,ni->m", J, f), rtol=0,
                               atol=1e-6 * np.linalg.norm(u), err_msg="u ≠ Ĵ_hᵀ R_pc z (5.26)")
    # and the planned forces stay in the pyramid with margin ε (5.24), f_n = n̂·f
    assert np.all(z[:, 2] >= pol.margin - 1e-6)


def test_gfo_adds_the_hand_gravity_torque_of_5_26():
    """(5.26) u = Ĵ_hᵀ R_pc z* + ĝ: with hand gravity on, ĝ = τ̂_g(q) (the module docstring:
    'ĝ = 0: the simulated hand links are gravity-compensated unless hand_gravity=True')."""
    env = BlindGraspEnv(hand="HandModel1", hand_gravity=True)
    obs, _ = env.reset(seed=0)
    obs = obs.astype(float)
    pol = GraspForcePolicy(env)
    u = pol.act(obs)
    assert pol.last.solved
    q = obs[env.obs_layout["q"]]
    nom = NominalHand(env.hand, options=env.options)
    J, _, _ = _fd_maps(nom, q, list(env.hand.frame_order), env.R0)
    z = pol.z_prev.reshape(pol.n, 3)
    f = np.stack([contact_frame(obs[pol.nrm[i]]) @ z[i] for i in range(pol.n)])
    nom.update(q, np.zeros(env.n_joints))
    g = nom.gravity_torque()
    assert np.linalg.norm(g) > 1e-3
    np.testing.assert_allclose(u, np.einsum("nim,ni->m", J, f) + g,
                               atol=1e-3 * np.linalg.norm(g))


# ----------------------------------------------------------------------------- J̇, dJ_r
def _material_point_jacobians(nom, q, body, local):
    """(J_p, J_r) (3, m) at the point fixed in ``body`` at ``local`` (body frame), at q."""
    nom.update(q)
    d, mdl = nom.data, nom.model
    p = d.xpos[body] + d.xmat[body].reshape(3, 3) @ local
    jp, jr = np.zeros((3, nom.nv)), np.zeros((3, nom.nv))
    mujoco.mj_jac(mdl, d, jp, jr, p, body)
    return jp, jr


@pytest.mark.parametrize("hand", ["HandModel1", "Allegro"])
def test_jacobian_rates_match_finite_differences_along_a_trajectory(hand):
    """J̇_p, J̇_r of :meth:`NominalHand.site_jacobians_and_rates` (the compiled rows' input),
    J̇_h q̇, J̇_r q̇ of :meth:`NominalHand.contact_jacobians_and_rates` at touched points and
    ``grasp_dynamics(...).dJr_qd`` (the reference rows' −J̇_r q̇ term of (6.94)) against
    d/dt J(q(t)) by central differences along q(t) = q0 + v t + ½ a t² with fast joints; and
    J_p, J_r against finite differences of the fingertip poses (forward kinematics)."""
    env = BlindGraspEnv(hand=hand)
    obs, _ = env.reset(seed=0)
    lay, m, n = env.obs_layout, env.n_joints, len(env.fingers)
    nom = NominalHand(env.hand, options=env.options)
    rng = np.random.default_rng(2)
    q0 = obs[lay["q"]].astype(float)
    v, acc = rng.normal(0.0, 3.0, m), rng.normal(0.0, 20.0, m)
    local = rng.normal(0.0, 0.5, (n, 3)) * env.radii[:, None]   # points fixed in the tips
    bodies = [int(nom.model.site_bodyid[s]) for s in nom.site_ids]
    dt = 1e-6
    for t in (0.0, 0.02, 0.05):
        q, qd = q0 + v * t + 0.5 * acc * t * t, v + acc * t
        qp, qm = q + qd * dt + 0.5 * acc * dt * dt, q - qd * dt + 0.5 * acc * dt * dt
        nom.update(q, qd)
        Jp, Jr, dJp, dJr = (a.copy() for a in nom.site_jacobians_and_rates())
        p_t, R_pf = nom.tip_positions(), nom.tip_rotations()
        # J_p, J_r from the poses
        for j in range(m):
            e = np.zeros(m)
            e[j] = 1e-6
            (pp, Rp), (pm, Rm) = _fk(nom, q + e), _fk(nom, q - e)
            np.testing.assert_allclose(Jp[:, :, j], (pp - pm) / 2e-6, atol=1e-7)
            for i in range(n):
                np.testing.assert_allclose(Jr[i, :, j], _vee((Rp[i] - Rm[i]) / 2e-6 @ R_pf[i].T),
                                           atol=1e-7)
        # J̇ of the sites: d/dt of J(q(t)) at the site (a material point of the tip body)
        for i in range(n):
            nom.update(q)
            xb, Rb = nom.data.xpos[bodies[i]].copy(), nom.data.xmat[bodies[i]].reshape(3, 3).copy()
            loc_site = Rb.T @ (p_t[i] - xb)
            jpp, jrp = _material_point_jacobians(nom, qp, bodies[i], loc_site)
            jpm, jrm = _material_point_jacobians(nom, qm, bodies[i], loc_site)
            scale = 1.0 + np.abs((jpp - jpm) / (2 * dt)).max()
            np.testing.assert_allclose(dJp[i], (jpp - jpm) / (2 * dt), atol=1e-7 * scale,
                                       err_msg=f"J̇_p of tip {i} at t={t}")
            np.testing.assert_allclose(dJr[i], (jrp - jrm) / (2 * dt), atol=1e-7 * scale,
                                       err_msg=f"J̇_r of tip {i} at t={t}")
        # touched points p_c = p_t + R_pf ℓ: the drift terms J̇ q̇
        p_c = p_t + np.einsum("nij,nj->ni", R_pf, local)
        nom.update(q, qd)
        _, _, dJh_qd, dJr_qd = nom.contact_jacobians_and_rates(p_c)
        nom.update(q, qd)
        dyn = grasp_dynamics(nom, q, qd, p_c, BlindObjectModel(), np.zeros(3),
                             list(env.hand.frame_order))
        for i in range(n):
            nom.update(q)
            xb, Rb = nom.data.xpos[bodies[i]].copy(), nom.data.xmat[bodies[i]].reshape(3, 3).copy()
            loc = Rb.T @ (p_c[i] - xb)
            jpp, jrp = _material_point_jacobians(nom, qp, bodies[i], loc)
            jpm, jrm = _material_point_jacobians(nom, qm, bodies[i], loc)
            want_p, want_r = (jpp - jpm) / (2 * dt) @ qd, (jrp - jrm) / (2 * dt) @ qd
            sc = 1.0 + np.linalg.norm(want_r) + np.linalg.norm(want_p)
            np.testing.assert_allclose(dJh_qd[3 * i:3 * i + 3], want_p, atol=1e-7 * sc)
            np.testing.assert_allclose(dJr_qd[i], want_r, atol=1e-7 * sc)
            np.testing.assert_allclose(dyn.dJr_qd[i], want_r, atol=1e-7 * sc)
        assert np.linalg.norm(dyn.dJr_qd) > 1.0          # fast joints: the term is large


# ----------------------------------------------------------------------------- (c) filter
def _phi(v):
    """§6.5.1: the plane with outward normal v touches c_f(a, b) = R(−cos a cos b, sin a,
    −cos a sin b) at c_f = −R v/‖v‖, so a = asin(−v_y/‖v‖), b = atan2(v_z, v_x)."""
    v = v / np.linalg.norm(v)
    return np.array([math.asin(-v[1]), math.atan2(v[2], v[0])])


def _fast_state(hand, seed, speed):
    env = BlindGraspEnv(hand=hand)
    obs, _ = env.reset(seed=0)
    obs = obs.astype(float)
    rng = np.random.default_rng(seed)
    obs[env.obs_layout["qdot"]] = rng.normal(0.0, speed, env.n_joints)
    return env, obs


@pytest.mark.parametrize("path", ["reference", pytest.param("compiled", marks=pytest.mark.compiled)])
def test_filter_contact_location_rows_at_a_fast_state(path):
    """(6.89)–(6.98), flat-object case (6.106), at a fast-moving state (‖q̇‖ ~ 2 rad/s per joint,
    so the −J̇_r q̇ term of (6.94) is large) against finite differences in time of
    ξ(t) = φ(R_pf(q(t))ᵀ n_o(t)): q(t) = q + q̇ t + ½ q̈ t² with the model's q̈ = Q u + q0
    (6.86), the object normal turning with the virtual frame's ω_o (6.105, here by finite
    differences of R_pa(q) of (4.11)) and the model's ω̇_o = X u + x0 (3.5); R_pf from forward
    kinematics, φ written out again from §6.5.1. The row's ḣ = B − α₁(h) + β_r (6.91) and
    ḧ = Â u − b̂ + ν̂ − α₁′(h) ḣ − α₂(B) (6.97) must match s ξ̇_k and s ξ̈_k for several u.

    Catches mutation (c) on the ``reference`` path: ``w0`` in ``constraints_reference``
    without ``- dyn.dJr_qd`` — seen failing with "ḧ of the contact-location rows: relative
    error 3.32e-01" (the compiled case still passes). The
    ``compiled`` case runs the same oracle on ``_cbf_rows.c`` (which is also compared with the
    reference in test_safety_filter.py::test_compiled_rows_match_the_numpy_reference)."""
    env, obs = _fast_state("HandModel1", 4, 2.0)
    flt = GraspConstraintFilter(env, config="thesis")
    s = flt.settings
    if path == "compiled":
        assert flt.backend == "compiled", flt.backend_reason
        rows_of = flt.constraints
    else:
        rows_of = flt.constraints_reference
    lay, m, n = env.obs_layout, env.n_joints, len(env.fingers)
    q, qd = obs[lay["q"]], obs[lay["qdot"]]
    A, b, bar = rows_of(obs)
    assert all(obs[lay[f"{f}/contact"].start] > 0.5 for f in env.fingers)
    # the blind model's accelerations (inputs to the oracle, not what it checks)
    nom = NominalHand(env.hand, options=env.options)
    nom.update(q, qd)
    p_t, R_pf = nom.tip_positions().copy(), nom.tip_rotations().copy()
    p_c = p_t + np.einsum("nij,nj->ni", R_pf, obs[flt._ilocation])
    dyn = grasp_dynamics(nom, q, qd, p_c, flt.object, flt.gravity, flt.order, flt.damping)
    order = list(env.hand.frame_order)
    # ω_o of the virtual frame (6.105) by finite differences of (4.11) along q̇
    hq = 1e-7
    (_, Rap), (_, Ram), (_, Ra0) = (_frame(_fk(nom, q + c * hq * qd)[0], order)
                                    for c in (1.0, -1.0, 0.0))
    w_o = _vee((Rap - Ram) / (2 * hq) @ Ra0.T)
    n_o0 = -obs[flt._inormal]                          # object's outward normal (n, 3)
    n_o0 /= np.linalg.norm(n_o0, axis=1, keepdims=True)
    r0 = flt.n_slip + 2 * m
    sign = np.array([1.0, -1.0, 1.0, -1.0])
    comp = np.array([0, 0, 1, 1])
    rng = np.random.default_rng(5)
    worst_dh, worst_ddh = 0.0, 0.0
    for _ in range(4):
        u = rng.uniform(-0.3, 0.3, m) * flt.u_max
        qdd = dyn.Q @ u + dyn.q0
        wdo = dyn.X[3:] @ u + dyn.x0[3:]

        def xi(t, qdd=qdd, wdo=wdo):
            R_f = _fk(nom, q + qd * t + 0.5 * qdd * t * t)[1]
            R_o = _rotvec(w_o * t + 0.5 * wdo * t * t)          # second order in t
            return np.array([_phi(R_f[i].T @ (R_o @ n_o0[i])) for i in range(n)])

        dt = 1e-4
        xp, x0, xm = xi(dt), xi(0.0), xi(-dt)
        xpp, xmm = xi(2 * dt), xi(-2 * dt)
        dxi = (8 * (xp - xm) - (xpp - xmm)) / (12 * dt)
        ddxi = (-xpp + 16 * xp - 30 * x0 + 16 * xm - xmm) / (12 * dt * dt)
        for i, fi in enumerate(env.fingers):
            for k, name in enumerate(("a_min", "a_max", "b_min", "b_max")):
                r = r0 + 4 * i + k
                assert flt.names[r] == f"{name}/{fi}"
                h, B = bar[flt.names[r]]
                dh = B - s.alpha1(h) + s.tip_rate_margin
                ddh = A[r] @ u - b[r] + s.nu - _derivative(s.alpha1, h) * dh - s.alpha2(B)
                want_dh, want_ddh = sign[k] * dxi[i, comp[k]], sign[k] * ddxi[i, comp[k]]
                worst_dh = max(worst_dh, abs(dh - want_dh) / (1 + abs(want_dh)))
                worst_ddh = max(worst_ddh, abs(ddh - want_ddh) / (1 + abs(want_ddh)))
    assert worst_dh < 1e-7, f"ḣ of the contact-location rows: relative error {worst_dh:.2e}"
    assert worst_ddh < 1e-6, f"ḧ of the contact-location rows: relative error {worst_ddh:.2e}"


# ----------------------------------------------------------------------------- (d) CAN
def test_can_position_and_torque_scales_against_the_protocol_facts():
    """docs/can_protocol.md, 'Scaling': rad = count · (333.3/65536) · π/180 and
    PWM = τ [N·m] · 1200 (v4), to a relative 1e-5, through the codec's defaults.

    Catches mutation (d): the position scale 333 instead of 333.3 (a 0.09 % error) — seen
    failing in decode_position: "Not equal to tolerance rtol=1e-05 … Max relative difference
    0.00090009" (a torque constant of 1199 fails decode_torque the same way)."""
    per_count = 333.3 / 65536.0 * math.pi / 180.0
    counts = (20000, -12345, 1, 32767)
    frame = Frame(0x080 | 0, struct.pack("<4h", *counts))              # position, finger 0
    finger, q = decode_position(frame)
    assert finger == 0
    np.testing.assert_allclose(q, np.array(counts) * per_count, rtol=1e-5)
    kind, finger, q2 = decode(frame)
    assert kind == "position" and finger == 0
    np.testing.assert_allclose(q2, np.array(counts) * per_count, rtol=1e-5)
    # encoding 1 rad: the nearest count of 1/per_count (11266; 333 gives 11276)
    f = encode_position(2, [1.0, -1.0, 0.5, 2.0])
    assert f.arbitration_id == 0x088
    np.testing.assert_array_equal(struct.unpack("<4h", f.data),
                                  [round(v / per_count) for v in (1.0, -1.0, 0.5, 2.0)])
    # torque: 1200 PWM per N·m, within the per-joint limits (index 375, 675, 450, 285 PWM)
    tau = np.array([0.25, -0.5, 0.3, 0.2])
    frame, clamped = encode_torque(0, tau)
    assert not clamped and frame.arbitration_id == 0x180
    np.testing.assert_array_equal(struct.unpack("<4h", frame.data), [300, -600, 360, 240])
    finger, pwm, nm = decode_torque(Frame(0x184, struct.pack("<4h", 300, -600, 360, 240)))
    assert finger == 1
    np.testing.assert_allclose(nm, np.array([300, -600, 360, 240]) / 1200.0, rtol=1e-5)
