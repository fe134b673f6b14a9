"""Phones for real pedestrian trajectories (e.g. MOT17 ground truth), with the simulator's
sensor models.

A MOTChallenge box is lifted to the ground plane with a pinhole camera and an assumed body
height: depth z = fy * person_height_m / box_height_px, lateral offset x = (u - cx) * z / fx
(u = the box's horizontal centre). The camera stands at the ground-plane origin looking along
+y (the simulator's convention), so a person's ground position is (x, z) and the Wi-Fi
receiver at the camera is (0, 0). Box-height noise turns into depth noise that grows with
distance (about 3 % of the depth per 3 % of box height), so the trajectory is smoothed before
it is differentiated (`SensorConfig.smooth_s`, default here 0.5 s; raising it trades turn
sharpness for less spurious gait and yaw rate).

Frames where a track is missing (occluded or unannotated) are bridged by linear interpolation
of the ground position: the person kept walking and the phone kept reporting.

    imu, wifi, owners, signals = phones_for_sequence(Sequence.open(path), n_phones=3, seed=0)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from trackfuse.io import datasets as ds
from trackfuse.sim.scene import phone_tables
from trackfuse.sim.sensors import PhoneSignals, SensorConfig, synthesize_phone

F64 = NDArray[np.float64]


def lift_boxes_to_ground(
    tlwh: ArrayLike, fx: float, fy: float, cx: float, person_height_m: float = 1.7
) -> tuple[F64, F64]:
    """Boxes (N, 4) tlwh pixels -> ground positions (N, 2) metres [lateral, forward] and depth (N,).

    Raises:
        ValueError: a box with non-positive height, or bad intrinsics.
    """
    b = np.asarray(tlwh, dtype=np.float64).reshape(-1, 4)
    if fx <= 0 or fy <= 0 or person_height_m <= 0:
        raise ValueError(f"need fx, fy, person_height_m > 0; got {fx}, {fy}, {person_height_m}")
    if (b[:, 3] <= 0).any() or not np.isfinite(b).all():
        raise ValueError("boxes must be finite with positive height to be lifted to the ground")
    depth = fy * person_height_m / b[:, 3]
    lateral = (b[:, 0] + b[:, 2] / 2 - cx) * depth / fx
    return np.stack([lateral, depth], -1), depth


def phones_for_tracks(
    frames: ArrayLike,
    ids: ArrayLike,
    tlwh: ArrayLike,
    frame_rate: float,
    camera: ds.CameraModel,
    phone_gt_ids: ArrayLike,
    rng: np.random.Generator,
    config: SensorConfig | None = None,
    *,
    person_height_m: float = 1.7,
) -> dict[int, PhoneSignals]:
    """Synthesise one phone per chosen track from MOT-style rows.

    Args:
        frames, ids: (N,) 1-based frames and track ids; tlwh: (N, 4) boxes, pixels.
        frame_rate: Hz (frame k at (k - 1) / frame_rate s).
        camera: intrinsics (and height_m, used as the receiver height when present).
        phone_gt_ids: ids that carry a phone; each needs at least 2 frames.
        config: the sensor model (default SensorConfig(smooth_s=0.5)).

    Returns:
        gt id -> PhoneSignals, spanning each track's first to last frame.
    """
    f = np.asarray(frames, dtype=np.int64).reshape(-1)
    i = np.asarray(ids, dtype=np.int64).reshape(-1)
    cfg = SensorConfig(smooth_s=0.5) if config is None else config
    h_recv = camera.height_m if camera.height_m is not None else cfg.receiver_height_m
    out: dict[int, PhoneSignals] = {}
    for gid in np.asarray(phone_gt_ids, dtype=np.int64).reshape(-1).tolist():
        rows = np.flatnonzero(i == gid)
        rows = rows[np.argsort(f[rows], kind="stable")]
        if len(np.unique(f[rows])) < 2:
            raise ValueError(f"track {gid} needs at least 2 frames for a phone, has {len(rows)}")
        rows = rows[np.concatenate([[True], np.diff(f[rows]) > 0])]  # one row per frame
        xy, _ = lift_boxes_to_ground(
            np.asarray(tlwh)[rows], camera.fx, camera.fy, camera.cx, person_height_m
        )
        t = (f[rows] - 1) / frame_rate
        out[gid] = synthesize_phone(t, xy, np.zeros(2), rng, cfg, receiver_height_m=h_recv)
    return out


def phones_for_sequence(
    seq: ds.Sequence,
    *,
    n_phones: int | None = 3,
    gt_ids: ArrayLike | None = None,
    seed: int = 0,
    config: SensorConfig | None = None,
    min_frames: int | None = None,
    person_height_m: float = 1.7,
) -> tuple[ds.ImuTable, ds.WifiTable, dict[str, int], dict[str, PhoneSignals]]:
    """Phones for a sequence folder's ground truth (evaluated pedestrian rows only).

    Args:
        n_phones: how many tracks carry a phone, drawn at random (seeded) among tracks of at
            least `min_frames` frames (default 5 s); ignored when gt_ids is given.
        gt_ids: explicit track ids.
        config: the sensor model (default SensorConfig(smooth_s=0.5)).

    Returns:
        imu, wifi tables (write them with trackfuse.io.datasets.write_imu / write_wifi), owners
        {phone_id: gt_id} and the PhoneSignals per phone id ("phone_<gt_id>").

    Raises:
        ValueError: no ground truth, or not enough long tracks.
    """
    if seq.gt is None:
        raise ValueError(f"{seq.path}: no gt/gt.txt to synthesise phones from")
    gt = seq.gt.subset(seq.gt.evaluated)
    camera = seq.camera
    if camera is None:
        camera = ds.CameraModel.default(*seq.image_size)
    rng = np.random.default_rng([seed, 5])
    if gt_ids is None:
        need = int(round(5 * seq.info.frame_rate)) if min_frames is None else int(min_frames)
        uniq, counts = np.unique(gt.ids, return_counts=True)
        long = uniq[counts >= max(need, 2)]
        k = 0 if n_phones is None else int(n_phones)
        if k > len(long):
            raise ValueError(
                f"{seq.path}: asked for {k} phones but only {len(long)} tracks have >= {need} frames"
            )
        chosen = np.sort(rng.choice(long, size=k, replace=False))
    else:
        chosen = np.asarray(gt_ids, dtype=np.int64).reshape(-1)
    sig = phones_for_tracks(
        gt.frames,
        gt.ids,
        gt.tlwh,
        seq.info.frame_rate,
        camera,
        chosen,
        rng,
        config,
        person_height_m=person_height_m,
    )
    signals = {f"phone_{gid}": s for gid, s in sig.items()}
    owners = {f"phone_{gid}": int(gid) for gid in sig}
    imu, wifi = phone_tables(signals)
    return imu, wifi, owners, signals
