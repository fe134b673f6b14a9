"""Names of the phone channels, in one place.

The 19 IMU channels are the Vi-Fi dataset's IMU19 (dfv4 order: accelerometer, gyroscope,
magnetometer, gravity, linear acceleration, orientation quaternion); the Wi-Fi channels are
Vi-Fi's FTM2 (range, range std) and RSSI. Units (shared/specs/sequence-format.md): m/s^2 for
acc/grav/lin (phone frame), rad/s for gyr, microtesla for mag, unit quaternion (w, x, y, z),
metres for FTM, dBm for RSSI.
"""

from __future__ import annotations

IMU_CHANNELS: tuple[str, ...] = (
    "acc_x", "acc_y", "acc_z",
    "gyr_x", "gyr_y", "gyr_z",
    "mag_x", "mag_y", "mag_z",
    "grav_x", "grav_y", "grav_z",
    "lin_x", "lin_y", "lin_z",
    "quat_w", "quat_x", "quat_y", "quat_z",
)  # fmt: skip
FTM_CHANNELS: tuple[str, ...] = ("ftm_range_m", "ftm_std_m")
RSSI_CHANNEL: str = "rssi_dbm"
WIFI_CHANNELS: tuple[str, ...] = (*FTM_CHANNELS, RSSI_CHANNEL)

#: Every per-frame phone feature, in the order used by `PhoneFrame.features()` and the predictor.
PHONE_CHANNELS: tuple[str, ...] = (*IMU_CHANNELS, *FTM_CHANNELS, RSSI_CHANNEL)

#: The phone's calibrated direction of walking on the camera's ground plane (trackfuse.heading:
#: the compass heading minus the phone's estimated offset, degrees clockwise from the optical
#: axis), as sin / cos (x right, z forward); NaN where the phone is not calibrated. Appended
#: after PHONE_CHANNELS (`BEARING_PHONE_CHANNELS`) where a run or a corpus has a heading
#: calibration: what a model learns from it transfers between cameras, unlike the compass.
BEARING_CHANNELS: tuple[str, ...] = ("bearing_sin", "bearing_cos")
#: PHONE_CHANNELS then BEARING_CHANNELS: the 24 columns of a phone array with the bearing.
BEARING_PHONE_CHANNELS: tuple[str, ...] = (*PHONE_CHANNELS, *BEARING_CHANNELS)

N_IMU = len(IMU_CHANNELS)  # 19
N_FTM = len(FTM_CHANNELS)  # 2
N_PHONE = len(PHONE_CHANNELS)  # 22

# Column slices into an IMU19 row.
ACC = slice(0, 3)
GYR = slice(3, 6)
MAG = slice(6, 9)
GRAV = slice(9, 12)
LIN = slice(12, 15)
QUAT = slice(15, 19)

IMU_HEADER: tuple[str, ...] = ("t", "phone_id", *IMU_CHANNELS)
WIFI_HEADER: tuple[str, ...] = ("t", "phone_id", *WIFI_CHANNELS)
OWNERS_HEADER: tuple[str, ...] = ("phone_id", "gt_id")
