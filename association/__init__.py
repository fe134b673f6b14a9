"""Cost matrices, the assignment solver, and camera-track <-> phone matching.

The learned X-Translator cost (torch) lives in `trackfuse.association.xtranslator` and the
experiment suite in `trackfuse.experiments.association`; neither is imported here.
"""

from trackfuse.association.assignment import linear_assignment
from trackfuse.association.costs import (
    CombinedCost,
    RangeCostConfig,
    TermCost,
    combine_costs,
    motion_cost,
    range_cost,
    rssi_cost,
    turn_cost,
)
from trackfuse.association.matcher import (
    LearnedCost,
    MatcherConfig,
    PhoneMatcher,
    phone_frame_from_arrays,
)
from trackfuse.geometry import CameraModel, ground_positions, track_range

__all__ = [
    "CombinedCost",
    "LearnedCost",
    "MatcherConfig",
    "PhoneMatcher",
    "CameraModel",
    "RangeCostConfig",
    "TermCost",
    "combine_costs",
    "ground_positions",
    "linear_assignment",
    "motion_cost",
    "phone_frame_from_arrays",
    "range_cost",
    "rssi_cost",
    "track_range",
    "turn_cost",
]
