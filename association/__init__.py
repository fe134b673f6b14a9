"""Cost matrices, the one assignment solver, and camera-track <-> phone matching."""

from trackfuse.association.assignment import linear_assignment

__all__ = ["linear_assignment"]
