"""Cost matrices, the assignment solver, and camera-track <-> phone matching.

The learned X-Translator cost (torch) lives in `trackfuse.association.xtranslator` and the
experiment suite in `trackfuse.experiments.association`; neither is imported here.
"""

from trackfuse.association.assignment import linear_assignment
from trackfuse.association.costs import (
    CombinedCost,
    TermCost,
    combine_costs,
    motion_cost,
    range_cost,
    rssi_cost,
    turn_cost,
)
from trackfuse.association.geometry import PinholeCamera, ground_positions, track_range
from trackfuse.association.matcher import (
    LearnedCost,
    MatcherConfig,
    PhoneMatcher,
    phone_frame_from_arrays,
)

__all__ = [
    "CombinedCost",
    "LearnedCost",
    "MatcherConfig",
    "PhoneMatcher",
    "PinholeCamera",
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
