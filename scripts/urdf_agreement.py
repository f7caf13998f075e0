"""The cart-arm's URDF through Pinocchio against the analytic cart-arm (docs/robots.md).

    python scripts/urdf_agreement.py [--states 1000]

On random states of a cart-arm with non-default parameters, prints the largest deviation of M, the
bias C dq + G, G, ddq, and of the end effector's value, Jacobian and Jdot dq (q_urdf = T q,
M = T^T M_urdf T, bias = T^T bias_urdf, J = J_urdf T); the energy offset against m0 g hc; the
deviation after 5 s of free motion; and the analytic RK4 Jacobians against central differences.
"""
from __future__ import annotations

import argparse

import numpy as np

from lexmpc import FramePosition
from lexmpc.model import jacobian, rk4_zoh, rk4_zoh_jacobians
from lexmpc.problems.cart_arm import CartArm
from lexmpc.problems.cart_arm_urdf import T_ABS_TO_URDF as T
from lexmpc.problems.cart_arm_urdf import urdf_system


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=1000)
    k = ap.parse_args(argv).states
    arm = CartArm(m0=2.5, m1=1.2, m2=0.8, L1=0.9, L2=1.1, l1=0.4, l2=0.6, I1=0.07, I2=0.09, hc=0.3)
    robot = urdf_system(arm)
    rng = np.random.default_rng(1)
    q, dq, u = rng.uniform(-2.5, 2.5, (k, 3)), rng.uniform(-3, 3, (k, 3)), rng.normal(size=(k, 3)) * 5
    qu, dqu, Tinv = q @ T.T, dq @ T.T, np.linalg.inv(T)
    ee, eeu = arm.end_effector(), FramePosition(robot, "ee", "xz")
    rows = {
        "M": np.abs(T.T @ robot.mass_matrix(qu) @ T - arm.mass_matrix(q)).max(),
        "C dq + G": np.abs(robot.bias(qu, dqu) @ T - arm.bias(q, dq)).max(),
        "G": np.abs(robot.gravity(qu) @ T - arm.gravity(q)).max(),
        "ddq": np.abs(robot.forward_dynamics(qu, dqu, u @ Tinv) @ Tinv.T - arm.forward_dynamics(q, dq, u)).max(),
        "ee y": np.abs(ee.value(q) - eeu.value(qu)).max(),
        "ee J": np.abs(ee.jacobian(q) - eeu.jacobian(qu) @ T).max(),
        "ee Jdot dq": np.abs(ee.jdot_dq(q, dq) - eeu.jdot_dq(qu, dqu)).max(),
        "energy - m0 g hc": np.abs(robot.energy(qu, dqu) - arm.energy(q, dq) - arm.m0 * arm.g * arm.hc).max(),
    }
    x = np.array([0.0, 0.7, 0.3, 0.5, 1.0, -1.0])
    xu = np.concatenate([T @ x[:3], T @ x[3:]])
    for _ in range(250):
        x, xu = rk4_zoh(arm, x, np.zeros(3), 0.02, 10), rk4_zoh(robot, xu, np.zeros(3), 0.02, 10)
    rows["state after 5 s free motion"] = np.abs(np.concatenate([T @ x[:3], T @ x[3:]]) - xu).max()
    xs, us = np.concatenate([qu[:20], dqu[:20]], -1), u[:20]
    _, A, B = rk4_zoh_jacobians(robot, xs, us, 0.02, 3)
    D = jacobian(lambda z: rk4_zoh(robot, z[..., :6], z[..., 6:], 0.02, 3), np.concatenate([xs, us], -1), False)
    rows["RK4 A, B vs central differences"] = max(np.abs(D[..., :6] - A).max(), np.abs(D[..., 6:] - B).max())
    print(f"cart-arm URDF (Pinocchio) vs analytic, {k} random states: largest deviation")
    for name, value in rows.items():
        print(f"  {name:34s} {value:.1e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
