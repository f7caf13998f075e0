"""A cart with an n-link arm: the paper's system generalized (n = 2 is the cart-arm).

Cart position above end-effector position above elbow position above posture, so that with n links
the tasks ask for 1 + 2 + 2 + n dimensions of n + 1 degrees of freedom.
"""

from __future__ import annotations

from lexmpc import ProblemPlugin
from lexmpc.problem.parameters import smoothing_defaults

from .planar_arm import ARM_RULES, arm_defaults, arm_problem

PLUGIN = ProblemPlugin(name="cart-chain",
                       summary="a cart with an n-link arm (the paper's system generalized): "
                               "cart > ee > elbow > posture",
                       defaults=arm_defaults(3, cart=True), build=lambda p: arm_problem("cart-chain", p, cart=True),
                       rules=ARM_RULES,
                       docs={"n": "number of links", "m": "mass of each link [kg]", "L": "length of each link [m]",
                             "m0": "cart mass [kg]", **smoothing_defaults()[1]})
