"""The compiled servo arithmetic (scenes/_servo_kernel.py) against the numpy expressions
ArmServo used before, bit for bit, and the velocity limit still refusing a step."""

import numpy as np

from palpsim.scenes import _servo_kernel as sk


def test_rates_and_feedforward_bit_identical():
    g = np.random.default_rng(3)
    vadr = np.array([2, 3, 4, 5, 6, 7])
    act = np.array([1, 2, 3, 4, 5, 6])
    dt = 1e-3
    vmax = np.full(6, 10.0)
    for _ in range(200):
        q_prev, q = g.standard_normal(6), g.standard_normal(6)
        q = q_prev + 1e-3 * q
        qd_prev = g.standard_normal(6)
        kv, kp = g.uniform(1, 100, 6), g.uniform(100, 1e4, 6)
        # numpy reference (ArmServo.command / _apply before the kernel)
        qd_ref = (q - q_prev) / dt
        assert not np.any(np.abs(qd_ref) > vmax)
        acc_ref = np.zeros(9)
        acc_ref[vadr] = (qd_ref - qd_prev) / dt
        tau = g.standard_normal(9)
        u_ref = q.copy() + (tau[vadr] + kv * qd_ref) / kp
        qd, acc, ctrl = np.empty(6), np.zeros(9), np.zeros(8)
        assert sk.rates(q, q_prev, qd_prev, dt, vmax, qd, acc, vadr) == -1
        sk.ctrl_feedforward(q, tau, vadr, kv, qd, kp, ctrl, act)
        assert qd.tobytes() == qd_ref.tobytes()
        assert acc.tobytes() == acc_ref.tobytes()
        assert ctrl[act].tobytes() == u_ref.tobytes() and ctrl[0] == 0.0 and ctrl[7] == 0.0


def test_rates_refuses_a_step_over_the_limit():
    q_prev = np.zeros(6)
    q = np.zeros(6)
    q[4] = 0.02  # 20 rad/s at 1 ms
    acc = np.zeros(6)
    qd = np.empty(6)
    assert sk.rates(q, q_prev, np.zeros(6), 1e-3, np.full(6, 10.0), qd, acc, np.arange(6)) == 4
    assert not acc.any() and qd[4] == 20.0


def test_fused_ik_rates_equal_ik_then_rates():
    """ik_rates (the servo's per-step call) gives ArmKinematics.ik's joint angles and
    rates()' velocities and accelerations bit for bit, refuses the same steps, and asks
    for the reference path where the compiled IK does not converge or the target is not
    finite."""
    from palpsim.robots.arm import IK_POS_TOL, IK_ROT_TOL
    from palpsim.scenes.robotic_palpation import PROBE_DOWN, arm_kinematics

    kin = arm_kinematics()
    vadr = np.arange(2, 8)
    dt = 1e-3
    q_prev = np.array([0.0, 0.3, -0.3, 0.0, -1.2, 0.0])
    p0, _ = kin.fk(q_prev)
    qd_prev = np.zeros(6)
    refused = 0
    for k in range(400):
        amp = 1e-3 if k < 300 else 2e-2  # the last 100 steps are too fast for the joints
        p = p0 + np.array([amp * np.sin(2 * np.pi * 22.3 * k * 1e-3), 0.0, -1e-6 * k])
        q_ref = kin.ik(p, PROBE_DOWN, q_prev, max_iter=50).q
        qd_ref, acc_ref = np.empty(6), np.zeros(9)
        bad_ref = sk.rates(q_ref, q_prev, qd_prev, dt, kin.velocity_limit, qd_ref, acc_ref, vadr)
        q, qd, acc = np.empty(6), np.empty(6), np.zeros(9)
        bad = sk.ik_rates(*kin._chain, PROBE_DOWN, p, q_prev, qd_prev, IK_POS_TOL, IK_ROT_TOL, 50, dt,
                          kin.velocity_limit, vadr, q, qd, acc)
        assert bad == bad_ref
        assert q.tobytes() == q_ref.tobytes() and qd.tobytes() == qd_ref.tobytes()
        assert acc.tobytes() == acc_ref.tobytes()
        if bad == -1:
            q_prev, qd_prev = q_ref, qd_ref
        else:
            refused += 1
    assert refused > 0
    q = np.empty(6)
    args = (q_prev, qd_prev, IK_POS_TOL, IK_ROT_TOL, 50, dt, kin.velocity_limit, vadr, q, np.empty(6), np.zeros(9))
    assert sk.ik_rates(*kin._chain, PROBE_DOWN, np.array([np.nan, 0.0, 0.5]), *args) == sk.IK_FALLBACK
    assert sk.ik_rates(*kin._chain, PROBE_DOWN, np.array([5.0, 0.0, 0.5]), *args) == sk.IK_FALLBACK  # out of reach


def test_servo_fast_path_equals_the_reference_path():
    """ArmServo.command on its fused fast path drives the same joint targets, bit for bit,
    as through ArmKinematics.ik (the path of a first command, of an orientation given as a
    list, of the Pinocchio engine), and its refusals carry the same reasons."""
    from palpsim.scenes.arm_rig import ArmRig
    from palpsim.scenes.robotic_palpation import PROBE_DOWN, arm_kinematics, location_simulation

    out = []
    for rot in (PROBE_DOWN, PROBE_DOWN.tolist()):  # an ndarray takes the fast path, a list ArmKinematics.ik
        sim, _ = location_simulation("none", friction=0.0, viscoelastic=False)
        kin = arm_kinematics()
        servo = ArmRig(sim, kin).home()
        p0, _ = kin.fk(servo.measured())
        ctrl, why = [], []
        for k in range(60):
            amp = 2e-4 if k < 50 else 5e-2
            ok, reason = servo.command(p0 + np.array([amp * np.sin(0.3 * k), 0.0, -1e-6 * k]), rot)
            why.append(reason)
            ctrl.append(sim.data.ctrl.copy())
        out.append((np.array(ctrl), why))
    assert out[0][0].tobytes() == out[1][0].tobytes() and out[0][1] == out[1][1]
    assert any(w.startswith("joint_velocity") for w in out[0][1])
