"""A task: an output with its RES-CLF (43)-(46) and the weights the controllers give it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..exceptions import SpecError
from ..validation import positive
from .clf import ResClf
from .output import Output


@dataclass
class Task:
    """One task: an output y = h(q), its RES-CLF and its weights.

    Args:
        name: a unique name without spaces, commas, dots or '=' (set-points and parameters use it).
        output: the task output.
        clf_epsilon: the RES-CLF rate eps of (43)-(46); smaller is faster convergence.
        clf_state_weight: Q of the CARE (45), a (2m x 2m) SPD matrix (default I).
        cost_weight: lambda_i of the MPC cost (62) on |eta_i|^2.
        slack_weight: nu_j of (14)-(18): the penalty nu_j delta_j^2 on the slack of this task's CLF
            row when it is the next level's (soft) row.

    Attributes:
        clf: the task's :class:`ResClf`.
    """

    name: str
    output: Output
    clf_epsilon: float = 4.0
    clf_state_weight: Any = None
    cost_weight: float = 50.0
    slack_weight: float = 1e3
    clf: ResClf = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or any(c in self.name for c in " ,.="):
            raise SpecError("task.name", f"must be a non-empty string without spaces, commas, dots or '=', "
                                         f"got {self.name!r}")
        if not isinstance(self.output, Output):
            raise SpecError(f"{self.name}.output", "must be an lexmpc.Output")
        self.cost_weight = positive(f"{self.name}.cost_weight", self.cost_weight)
        self.slack_weight = positive(f"{self.name}.slack_weight", self.slack_weight)
        self.clf = ResClf(self.output.dim, self.clf_epsilon, self.clf_state_weight, field=self.name,
                          epsilon_field="clf_epsilon", weight_field="clf_state_weight")
        self.clf_epsilon = self.clf.eps

    @property
    def dim(self) -> int:
        """The dimension m of the task's output."""
        return self.output.dim
