"""trackfuse: tracking by detection fused with the phones people carry.

Camera tracks are matched to phones (IMU + Wi-Fi FTM) so that identities survive occlusions,
and hidden spans are filled by the LTrajDiff diffusion predictor.
"""

from trackfuse.types import Detections, PhoneFrame, Source, State, Track

__version__ = "0.1.0"

__all__ = [
    "Detections",
    "PhoneFrame",
    "Pipeline",
    "Source",
    "State",
    "Track",
    "Tracker",
    "TrackerConfig",
    "__version__",
]

_LAZY = {
    "Pipeline": "trackfuse.pipeline",
    "Tracker": "trackfuse.tracker",
    "TrackerConfig": "trackfuse.tracker",
}


def __getattr__(name: str) -> object:
    """`trackfuse.Pipeline`, `trackfuse.Tracker`: imported on first use (keeps import light)."""
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'trackfuse' has no attribute {name!r}")
