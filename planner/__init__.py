"""Planners over the lattice of DESIGN §3: A* over stable rotations and the stable-grasp baseline.

>>> from planner import StableRotationPlanner, StableGraspPlanner, Plan
"""

from .graph import StableRotationGraph
from .grasps import StableGraspPlanner
from .plan import Plan, QueryBounds
from .rotations import StableRotationPlanner

__all__ = ["Plan", "QueryBounds", "StableGraspPlanner", "StableRotationGraph", "StableRotationPlanner"]
