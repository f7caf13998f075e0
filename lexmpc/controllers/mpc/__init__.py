"""The lexicographic CLF-MPC of Algorithm 1: the controller, its modes, and one home per level."""

from .controller import LexMPC
from .level import LevelData, LevelOutcome, MPCLevel, Plan
from .modes import MODES, SQPSettings

__all__ = ["MODES", "LevelData", "LevelOutcome", "LexMPC", "MPCLevel", "Plan", "SQPSettings"]
