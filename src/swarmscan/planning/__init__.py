"""The paper's method parameters (formulas 1-9), work division, snake trajectories, mission I/O and exports.

Entry points: :func:`plan_mission` (a :class:`PlanRequest` in, a checked :class:`Mission` out) and
:func:`load_mission` / :func:`save_mission` for ``mission.json``.
"""

from swarmscan.planning.mission import DronePlan, Mission, PlanParameters, Waypoint, load_mission, save_mission
from swarmscan.planning.planner import PlanRequest, plan_mission

__all__ = ["DronePlan", "Mission", "PlanParameters", "PlanRequest", "Waypoint", "load_mission", "plan_mission",
           "save_mission"]
