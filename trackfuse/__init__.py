"""trackfuse: tracking by detection fused with the phones people carry.

Camera tracks are matched to phones (IMU + Wi-Fi FTM) so that identities survive occlusions,
and hidden spans are filled by the LTrajDiff diffusion predictor.
"""

from trackfuse.types import Detections, PhoneFrame, Source, State, Track

__version__ = "0.1.0"

__all__ = ["Detections", "PhoneFrame", "Source", "State", "Track", "__version__"]
