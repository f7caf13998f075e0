"""The declarative spec: task outputs, tasks with their RES-CLFs, the hierarchy, references, task kinds.

y_i = h_i(q) (20)   ->  :class:`Output` (or a task kind: :class:`Coordinate`, :class:`Posture`,
:class:`FramePosition`, :class:`FrameOrientation`, :class:`CentreOfMass`)
V_i(eta_i) (43)     ->  :class:`ResClf`, built by each :class:`Task`
L_1 > L_2 > ...     ->  :class:`Hierarchy` (levels numbered from 1)
y_d(t) per task     ->  :class:`References` of :class:`Constant`, :class:`Steps`, :class:`Trajectory`
"""

from .binding import check_output, check_outputs
from .clf import ResClf, min_norm
from .frames import CentreOfMass, FrameOrientation, FramePosition
from .hierarchy import Hierarchy
from .kinds import Coordinate, Posture
from .output import Output
from .references import Constant, References, Schedule, Steps, Trajectory
from .task import Task
from .taskspace import TaskRows, TaskSpace

__all__ = ["CentreOfMass", "Constant", "Coordinate", "FrameOrientation", "FramePosition", "Hierarchy", "Output",
           "Posture", "References", "ResClf", "Schedule", "Steps", "Task", "TaskRows", "TaskSpace", "Trajectory",
           "check_output", "check_outputs", "min_norm"]
