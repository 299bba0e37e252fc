"""Frontier task allocation: the paper's greedy Algorithm 1, its cost function, and baselines.

Pure: numpy, scipy and OpenCV (its dilation) only, plain data in and out, usable on real
robots' maps. Grids follow ROS values (-1 unknown, 0 free, 100 occupied; `trinary` makes them
of a map in percent); row index = y, column index = x.
"""

from allocation.api import STRATEGIES, Allocation, allocate
from allocation.cost import CostWeights, RobotState
from allocation.errors import AllocationError
from allocation.frontiers import Frontier, find_frontiers, trinary
from allocation.geometry import points_in_polygon, polygon_mask
from allocation.planning import GridGraph

__all__ = ["STRATEGIES", "Allocation", "AllocationError", "CostWeights", "Frontier",
           "GridGraph", "RobotState", "allocate", "find_frontiers", "points_in_polygon",
           "polygon_mask", "trinary"]
