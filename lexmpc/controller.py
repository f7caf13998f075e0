"""What every controller returns at each control step, and the interface the simulator drives."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class StepResult:
    """One control step: the input, how it was obtained, and what it cost.

    ``status`` holds one entry per solved stage (per priority level for the MPC and the CLF-QP;
    a single ``"ok"`` for the closed-form laws). ``fallback`` names the documented fallback that
    produced ``u`` (``None`` when the controller's own answer was used). ``failures`` counts the
    stages that failed in this step; ``info`` keeps controller-specific figures (SQP iterations,
    CLF residuals, slacks, terminal margins).
    """

    u: np.ndarray
    status: list[str] = field(default_factory=lambda: ["ok"])
    fallback: str | None = None
    failures: int = 0
    solve_time: float = 0.0
    iterations: list[int] = field(default_factory=list)
    info: dict = field(default_factory=dict)


class Controller:
    """Base class: ``step(t, x, refs)`` returns a :class:`StepResult`; ``reset()`` clears warm starts.

    ``refs`` is a :class:`lexmpc.taskspace.References`, so horizon controllers can look ahead.
    """

    name = "controller"

    def reset(self) -> None:
        pass

    def step(self, t: float, x: np.ndarray, refs) -> StepResult:
        raise NotImplementedError
