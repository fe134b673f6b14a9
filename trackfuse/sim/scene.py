"""One simulated scene end to end: world -> ground truth -> detections -> phones -> folder.

    scene = simulate_scene("campus", seed=1)          # arrays in memory, no pixels yet
    write_scene(scene, "out/campus-1", video=True)      # a sequence folder (sequence-format.md)

Written files (all through trackfuse.io.datasets' atomic writers):
- seqinfo.ini (video=video.mp4 when frames are rendered), camera.json (intrinsics, camera
  height and pitch; for the street preset's moving camera these hold at every frame: the car
  drives on flat ground at constant height and pitch, and only its ground position changes,
  which sim.json lists per frame).
- gt/gt.txt: one row per person and frame where the person's box overlaps the image (boxes
  partly outside are kept unclipped, as MOTChallenge does); consider 1, class 1 (pedestrian),
  visibility as in trackfuse.sim.visibility (occlusion and image truncation). gt ids are
  person index + 1. gt/depth.txt: the same rows, with the camera-frame depth of the body
  centre, also for fully hidden people.
- det/det.txt with the 11th (depth) column, from trackfuse.sim.detections.
- phones/imu.csv, wifi.csv, owners.csv from trackfuse.sim.sensors (timestamps shifted by
  each phone's clock error; sim.json records the corrections). The FTM readings come from
  `config.sensors.ftm_model` (default "correlated", the error model fitted to real phones;
  "legacy" for the simulator's older iid model), with NLOS driven by the ray-cast line of
  sight camera -> phone (`GroundTruthFrames.los_blocked`); sim.json's config records it.
- sim.json: the simulator's metadata (not part of the sequence format): preset, seed, camera
  trajectory, occluders, people, per-phone clock_offset_s (camera time = file t +
  clock_offset_s, trackfuse.io.phones' convention), holding pose and step frequency, and the
  scene statistics (`scene_statistics`).

Same preset, seed and frames give byte-identical text files (the video is deterministic too,
but its bytes depend on the OpenCV build).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from trackfuse.config import Config, bounded
from trackfuse.io import datasets as ds
from trackfuse.io.atomic import atomic_write_text
from trackfuse.sim.detections import DetectorConfig, SimDetections, simulate_detections
from trackfuse.sim.sensors import PhoneSignals, SensorConfig, synthesize_phone
from trackfuse.sim.visibility import GroundTruthFrames, ground_truth_frames
from trackfuse.sim.world import PRESETS, World, build_world

if TYPE_CHECKING:
    from trackfuse.sim.render import Renderer

F64 = NDArray[np.float64]
DEFAULT_FRAMES = 600  # 60 s at 10 Hz
SIM_VERSION = 1


@dataclass(frozen=True, kw_only=True)
class SimConfig(Config):
    """Scene-level settings: frame rate (Hz), image size (pixels), detector and sensor models."""

    frame_rate: float = bounded(10.0, 0.0, 1e6, "frames per second, > 0")
    width: int = bounded(1280, 16, 1_000_000, "image width, pixels", integer=True)
    height: int = bounded(720, 16, 1_000_000, "image height, pixels", integer=True)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)

    def __post_init__(self) -> None:
        super().__post_init__()  # the bounded fields
        if not self.frame_rate > 0:
            raise ValueError(f"SimConfig.frame_rate={self.frame_rate} must be > 0")


@dataclass(eq=False)
class SimScene:
    """A simulated scene in memory.

    Attributes:
        world: camera, occluders, people trajectories.
        gt: per-frame, per-person boxes, depth, visibility, in-view flags (F, N).
        detections: the detector model's output.
        phones: phone id -> PhoneSignals (ids "phone_1", ...).
        owners: phone id -> gt id (person index + 1).
        config: the SimConfig used.
        render: whether frames can be rendered (write_scene writes video.mp4 only then).
    """

    world: World
    gt: GroundTruthFrames
    detections: SimDetections
    phones: dict[str, PhoneSignals]
    owners: dict[str, int]
    config: SimConfig
    render: bool = True
    _renderer: Renderer | None = None

    @property
    def name(self) -> str:
        return f"{self.world.preset}-{self.world.seed}"

    @property
    def n_frames(self) -> int:
        return self.world.n_frames

    def renderer(self) -> Renderer:
        """The frame renderer (built on first use; it precomputes the ground texture)."""
        if not self.render:
            raise ValueError(f"scene {self.name} was simulated with render=False")
        if self._renderer is None:
            from trackfuse.sim.render import Renderer

            self._renderer = Renderer(self.world)
        return self._renderer

    # -- tables for the writers -------------------------------------------------------------
    def ground_truth(self) -> tuple[ds.GroundTruth, ds.DepthTable]:
        fi, ni = np.nonzero(self.gt.in_view)
        frames, ids = fi + 1, ni + 1
        tlwh = np.round(self.gt.tlwh[fi, ni], 2)
        n = len(fi)
        gt = ds.GroundTruth(
            frames,
            ids,
            tlwh,
            np.ones(n, bool),
            np.ones(n, np.int64),
            np.round(self.gt.visibility[fi, ni], 4),
        )
        return gt, ds.DepthTable(frames, ids, np.round(self.gt.depth[fi, ni], 3))

    def detection_table(self) -> ds.DetectionTable:
        d = self.detections
        return ds.DetectionTable(d.frames, d.tlwh, d.scores, d.depth)

    def phone_tables(self) -> tuple[ds.ImuTable, ds.WifiTable]:
        return phone_tables(self.phones)


def phone_tables(phones: dict[str, PhoneSignals]) -> tuple[ds.ImuTable, ds.WifiTable]:
    """PhoneSignals per phone id -> the datasets' ImuTable and WifiTable, sorted by (t, phone);
    IMU values rounded to 1e-5, rows with t < 0 (clock error before the first frame) dropped."""
    ids = sorted(phones)
    if not ids:
        empty = np.zeros(0)
        return (
            ds.ImuTable(empty, np.zeros(0, str), np.zeros((0, 19))),
            ds.WifiTable(empty, np.zeros(0, str), empty, empty, empty),
        )
    sig = [phones[p] for p in ids]
    t = np.concatenate([s.imu_t for s in sig])
    pid = np.concatenate([np.full(len(s.imu_t), p) for p, s in zip(ids, sig)])
    vals = np.round(np.concatenate([s.imu for s in sig]), 5)
    keep = t >= 0
    o = np.lexsort((pid[keep], t[keep]))
    imu = ds.ImuTable(t[keep][o], pid[keep][o], vals[keep][o])
    wt = np.concatenate([s.wifi_t for s in sig])
    wid = np.concatenate([np.full(len(s.wifi_t), p) for p, s in zip(ids, sig)])
    cols = [np.concatenate([getattr(s, c) for s in sig]) for c in ("ftm_range", "ftm_std", "rssi")]
    keep = wt >= 0
    o = np.lexsort((wid[keep], wt[keep]))
    wifi = ds.WifiTable(wt[keep][o], wid[keep][o], *(c[keep][o] for c in cols))
    return imu, wifi


def frames_for_seconds(seconds: float, frame_rate: float) -> tuple[int, float]:
    """(frames, duration_s) of a scene `seconds` long at `frame_rate` Hz, for
    `simulate_scene(frames=..., duration_s=...)`.

    frames = round(seconds * frame_rate) (at least 1); duration_s is the motion a 10 Hz scene
    of that length simulates (round(seconds * 10) frames, + 0.5 s), so one seed gives the same
    people at the same places and speeds at every frame rate, and at 10 Hz exactly the scene
    of `frames=round(seconds * 10)` (seconds are taken to 0.1 s for the motion).
    """
    if not (np.isfinite(seconds) and seconds > 0 and np.isfinite(frame_rate) and frame_rate > 0):
        raise ValueError(f"need seconds > 0 and frame_rate > 0, got {seconds}, {frame_rate}")
    n = max(1, int(round(seconds * frame_rate)))
    ref = max(1, int(round(seconds * 10.0)))
    duration = (ref - 1) / 10.0 + 0.5
    return n, max(duration, (n - 1) / frame_rate)


def simulate_scene(
    preset: str,
    seed: int,
    frames: int | None = None,
    render: bool = True,
    *,
    config: SimConfig | None = None,
    duration_s: float | None = None,
) -> SimScene:
    """Simulate one scene (no pixels are drawn here; see write_scene / SimScene.renderer).

    The world moves in seconds (trackfuse.sim.world) and the frames sample it at
    `config.frame_rate`; phones log IMU and Wi-Fi at their own rates whatever the frame rate.

    Args:
        preset: "campus" | "street" | "crowd".
        seed: any non-negative int; the same (preset, seed, frames, config, duration_s) gives
            the same scene.
        frames: number of frames (default 600 = 60 s at 10 Hz).
        render: whether the scene may render frames later.
        config: frame rate, image size, detector and sensor models.
        duration_s: seconds of motion simulated (default: the frames' span + 0.5 s). One
            seed and duration give the same people at any frame rate (`frames_for_seconds`).

    Raises:
        ValueError: unknown preset, negative seed, frames < 1, a duration shorter than the
            frames.
    """
    cfg = SimConfig() if config is None else config
    n_frames = DEFAULT_FRAMES if frames is None else int(frames)
    if int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    world = build_world(
        preset, seed, n_frames, frame_rate=cfg.frame_rate, width=cfg.width, height=cfg.height,
        duration_s=duration_s,
    )  # fmt: skip
    gt = ground_truth_frames(world, phone_height_m=cfg.sensors.phone_height_m)
    key = PRESETS.index(preset)
    det = simulate_detections(gt, world.camera, np.random.default_rng([seed, key, 1]), cfg.detector)

    # Phones go preferably to people the camera sees at some point.
    rng = np.random.default_rng([seed, key, 2])
    seen = np.flatnonzero(gt.in_view.any(axis=0))
    unseen = np.setdiff1d(np.arange(world.people.n), seen)
    pool = np.concatenate([rng.permutation(seen), rng.permutation(unseen)])
    owners_idx = np.sort(pool[: min(world.n_phones, world.people.n)])
    ppl, cam = world.people, world.camera
    cam_xy = np.stack(
        [np.interp(ppl.times, world.frame_times(), cam.position[:, j]) for j in range(2)], -1
    )
    frame_of_sample = np.clip(np.rint(ppl.times * cfg.frame_rate).astype(int), 0, n_frames - 1)
    phones: dict[str, PhoneSignals] = {}
    owners: dict[str, int] = {}
    for j, person in enumerate(owners_idx.tolist()):
        pid = f"phone_{j + 1}"
        phones[pid] = synthesize_phone(
            ppl.times,
            ppl.positions[:, person],
            cam_xy,
            np.random.default_rng([seed, key, 3, j]),
            cfg.sensors,
            los_blocked=gt.los_blocked[frame_of_sample, person],
            receiver_height_m=float(cam.position[0, 2]),
        )
        owners[pid] = person + 1
    return SimScene(world, gt, det, phones, owners, cfg, render)


# -- statistics ---------------------------------------------------------------------------------
def _runs(mask: NDArray[np.bool_]) -> NDArray[np.int64]:
    """Lengths of the runs of True in a 1-D bool array."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return np.flatnonzero(d == -1) - np.flatnonzero(d == 1)


def _inner_runs(mask: NDArray[np.bool_], inside: NDArray[np.bool_]) -> list[int]:
    """Runs of `mask` that lie strictly between the first and last True of `inside`."""
    idx = np.flatnonzero(inside)
    if len(idx) < 2:
        return []
    return _runs(mask[idx[0] : idx[-1] + 1]).tolist()


def scene_statistics(scene: SimScene) -> dict[str, float]:
    """Occlusion, detection and sensor statistics of a scene (numbers documented in the README).

    - vis_below_0_5: fraction of gt rows with visibility < 0.5; vis_zero: fully hidden rows.
    - occlusion_gap_mean_frames: mean length of runs of in-view frames with visibility < 0.5
      (between frames with visibility >= 0.5); out_of_view_gap_mean_frames: runs out of view
      between in-view frames; detection_gap_mean_frames: runs without a detection between
      two detections of one person (what a tracker must bridge).
    - det_recall, det_precision (detections of a real person over all), fp_per_frame.
    - ftm_err_std_los_m: std of FTM range error on readings without NLOS bias;
      ftm_err_robust_std_m: 1.4826 * MAD over all readings; ftm_nlos_fraction;
      ftm_std_reported_mean_m; wifi_rate_hz per phone; rssi_path_loss_exp fitted.
    """
    g = scene.gt
    rows = g.in_view
    vis = g.visibility[rows]
    stats: dict[str, float] = {
        "frames": float(scene.n_frames),
        "people": float(scene.world.people.n),
        "phones": float(len(scene.phones)),
        "gt_rows": float(rows.sum()),
        "vis_below_0_5": float((vis < 0.5).mean()) if len(vis) else float("nan"),
        "vis_zero": float((vis == 0).mean()) if len(vis) else float("nan"),
    }
    occl, oov, detgap = [], [], []
    det = scene.detections
    detected = np.zeros_like(rows)
    real = det.person >= 0
    detected[det.frames[real] - 1, det.person[real]] = True
    for j in range(rows.shape[1]):
        good = rows[:, j] & (g.visibility[:, j] >= 0.5)
        occl += _inner_runs(rows[:, j] & (g.visibility[:, j] < 0.5), good)
        oov += _inner_runs(~rows[:, j], rows[:, j])
        detgap += _inner_runs(~detected[:, j], detected[:, j])
    stats["occlusion_gaps"] = float(len(occl))
    stats["occlusion_gap_mean_frames"] = float(np.mean(occl)) if occl else 0.0
    stats["out_of_view_gap_mean_frames"] = float(np.mean(oov)) if oov else 0.0
    stats["detection_gap_mean_frames"] = float(np.mean(detgap)) if detgap else 0.0
    stats["det_recall"] = float(detected[rows].mean()) if rows.any() else float("nan")
    stats["det_precision"] = float(real.mean()) if len(real) else float("nan")
    stats["fp_per_frame"] = float((~real).sum() / scene.n_frames)
    if scene.phones:
        sig = list(scene.phones.values())
        err = np.concatenate([s.ftm_range - s.true_range for s in sig])
        nlos = np.concatenate([s.nlos for s in sig])
        rng_true = np.concatenate([s.true_range for s in sig])
        rssi = np.concatenate([s.rssi for s in sig])
        duration = scene.world.people.times[-1]
        stats["ftm_err_std_los_m"] = float(err[~nlos].std()) if (~nlos).any() else float("nan")
        stats["ftm_err_robust_std_m"] = float(1.4826 * np.median(np.abs(err - np.median(err))))
        stats["ftm_nlos_fraction"] = float(nlos.mean())
        stats["ftm_std_reported_mean_m"] = float(np.concatenate([s.ftm_std for s in sig]).mean())
        stats["wifi_rate_hz"] = float(len(err) / len(sig) / duration)
        stats["imu_rate_hz"] = float(np.mean([len(s.imu_t) for s in sig]) / duration)
        x = -10 * np.log10(np.maximum(rng_true, 0.5))
        stats["rssi_path_loss_exp"] = (
            float(np.polyfit(x, rssi, 1)[0]) if len(x) > 2 else float("nan")
        )
    return {k: round(v, 4) for k, v in stats.items()}


# -- writing ----------------------------------------------------------------------------------
def _metadata(scene: SimScene) -> dict:
    w = scene.world
    cam = w.camera
    occ = w.occluders
    ppl = w.people
    pose = {
        "x": np.round(cam.position[:, 0], 4).tolist(),
        "y": np.round(cam.position[:, 1], 4).tolist(),
        "z": np.round(cam.position[:, 2], 4).tolist(),
        "yaw_deg": np.round(np.degrees(cam.yaw), 4).tolist(),
        "pitch_deg": np.round(np.degrees(cam.pitch), 4).tolist(),
    }
    if cam.is_static:
        pose = {k: v[:1] for k, v in pose.items()}
    return {
        "simulator": "trackfuse.sim",
        "version": SIM_VERSION,
        "preset": w.preset,
        "seed": w.seed,
        "frames": w.n_frames,
        "frame_rate": w.frame_rate,
        "world_frame": "ground plane x, y metres (x east, y north), z up; camera yaw from +x",
        "camera": {
            "intrinsics": {"fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy},
            "static": cam.is_static,
            "pose_per_frame": pose,
        },
        "occluders": [
            {
                "kind": occ.kind[i],
                "center_xy": np.round(occ.center[i], 4).tolist(),
                "size_lwh": np.round(occ.size[i], 4).tolist(),
                "yaw_deg": round(float(np.degrees(occ.yaw[i])), 4),
            }
            for i in range(len(occ))
        ],
        "people": [
            {
                "gt_id": j + 1,
                "height_m": round(float(ppl.height[j]), 4),
                "radius_m": round(float(ppl.radius[j]), 4),
                "walks_beside_gt_id": int(ppl.leader[j]) + 1 if ppl.leader[j] >= 0 else None,
            }
            for j in range(ppl.n)
        ],
        "phones": {
            pid: {
                "gt_id": scene.owners[pid],
                "clock_offset_s": round(s.clock_offset_s, 6),
                "holding": s.holding,
                "step_freq_hz": round(s.step_freq_hz, 4),
            }
            for pid, s in sorted(scene.phones.items())
        },
        "clock_offset_convention": "camera time = t in phones/*.csv + clock_offset_s",
        "config": json.loads(json.dumps(asdict(scene.config))),
        "statistics": scene_statistics(scene),
    }


def write_scene(
    scene: SimScene, out: str | Path, video: bool = True, *, progress: bool = False
) -> Path:
    """Write the scene as a sequence folder at `out` (created); returns the folder.

    Args:
        video: render the frames into out/video.mp4 (needs scene.render); False writes no
            frames (seqinfo.ini then names no video).
        progress: show a tqdm bar while rendering.
    """
    out = Path(out)
    if video and not scene.render:
        raise ValueError(f"scene {scene.name} was simulated with render=False; pass video=False")
    w = scene.world
    info = ds.SeqInfo(
        name=out.name or scene.name,
        frame_rate=w.frame_rate,
        seq_length=w.n_frames,
        im_width=w.camera.width,
        im_height=w.camera.height,
        video="video.mp4" if video else None,
    )
    gt, depth = scene.ground_truth()
    imu, wifi = scene.phone_tables()
    cam = ds.CameraModel(**w.camera.json_dict())
    if video:  # frames first, so a folder whose seqinfo names video.mp4 always has it
        from tqdm import tqdm

        renderer = scene.renderer()
        out.mkdir(parents=True, exist_ok=True)
        with ds.VideoWriter(
            out / "video.mp4", w.frame_rate, (w.camera.width, w.camera.height)
        ) as vw:
            for k in tqdm(
                range(w.n_frames), desc=f"render {out.name}", disable=not progress, leave=False
            ):
                vw.write(renderer.frame(k))
    ds.write_sequence(
        out,
        info,
        camera=cam,
        gt=gt,
        gt_depth=depth,
        det=scene.detection_table(),
        imu=imu,
        wifi=wifi,
        owners=scene.owners,
    )
    atomic_write_text(
        out / "sim.json", json.dumps(_metadata(scene), indent=1, sort_keys=True) + "\n"
    )
    return out
