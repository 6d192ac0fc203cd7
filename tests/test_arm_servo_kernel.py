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
