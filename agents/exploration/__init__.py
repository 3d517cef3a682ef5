"""Exploration algorithms (paper §5), pure: no I/O, no network, no clock.

* :mod:`~agents.exploration.occupancy` — occupancy mapping from line scans, patches, merge,
  explored area, ROS OccupancyGrid export, reachable-unknown policy.
* :mod:`~agents.exploration.local_worlds` — local-world size rule, tiling, neighbourhood
  graph, unexplored area and special-drive flags per local world.
* :mod:`~agents.exploration.astar` — grid A* (8-connected, octile, no corner cutting).
* :mod:`~agents.exploration.two_tier` — two-tier A* over local worlds.
* :mod:`~agents.exploration.assignment` — local-world assignment, eq 6 and eq 16.
* :mod:`~agents.exploration.coverage` — frontier-driven coverage of one local world.

Grid conventions are in :mod:`~agents.exploration.grid`.
"""

from agents.exploration.assignment import (
    NO_WORLD,
    Assignment,
    AssignmentConfig,
    ExplorerState,
    NoWorld,
    assign_local_worlds,
    estimated_completion,
    utility_factor,
)
from agents.exploration.astar import (
    GridPath,
    GridPlanner,
    NoPath,
    PathResult,
    astar,
    first_blocked_step,
    path_length,
    step_error,
)
from agents.exploration.coverage import CoverageDone, CoverageGoal, CoverageStep, next_goal
from agents.exploration.grid import Cell, cell_centre_m, cell_of_point, octile
from agents.exploration.local_worlds import (
    LocalWorld,
    LocalWorlds,
    WorkerCapabilities,
    local_world_side_cells,
)
from agents.exploration.occupancy import (
    CellState,
    MapPatch,
    OccupancyGridExport,
    OccupancyMap,
    reachable_unknown,
)
from agents.exploration.two_tier import TwoTierComparison, TwoTierPath, TwoTierPlanner

__all__ = [
    "NO_WORLD",
    "Assignment",
    "AssignmentConfig",
    "Cell",
    "CellState",
    "CoverageDone",
    "CoverageGoal",
    "CoverageStep",
    "ExplorerState",
    "GridPath",
    "GridPlanner",
    "LocalWorld",
    "LocalWorlds",
    "MapPatch",
    "NoPath",
    "NoWorld",
    "OccupancyGridExport",
    "OccupancyMap",
    "PathResult",
    "TwoTierComparison",
    "TwoTierPath",
    "TwoTierPlanner",
    "WorkerCapabilities",
    "assign_local_worlds",
    "astar",
    "cell_centre_m",
    "cell_of_point",
    "estimated_completion",
    "first_blocked_step",
    "local_world_side_cells",
    "next_goal",
    "octile",
    "path_length",
    "reachable_unknown",
    "step_error",
    "utility_factor",
]
