"""Training and evaluation windows for the predictor.

A window is T consecutive frames (default 50 = 5 s at 10 Hz) of one person:

- layouts (T, 5) [cx, cy, w, h, depth] (pixels x4, metres), the ground truth;
- camera (T,) bool, True where the camera saw the person (gt visibility >= a threshold);
- phone (T, C) the phone signal of the person's own phone on the frame times (the channel set
  is `WindowConfig.channels`, a subset of trackfuse.channels.BEARING_PHONE_CHANNELS), NaN where
  missing;
- times (T,) seconds.

Decisions (see the report / README):
- Windows are cut only where the ground truth has a box for all T frames (gt.txt has no rows
  for people outside the image, so an out-of-view frame has no target to learn or score). A
  hidden (occluded) frame keeps its gt box: it is a target. The mask used for training is the
  RMS mask drawn per iteration; `camera` (the true visibility) is kept for evaluation on real
  occlusions.
- Frame rate: windows are cut at `WindowConfig.frame_rate_hz`. A sequence at an integer multiple
  of it is subsampled (30 Hz -> every 3rd frame for 10 Hz); any other rate (MOT17's 14 and 25
  Hz, 2.5 Hz pedestrian benchmarks) is resampled onto the model's grid (`resample_track`:
  layouts linear in time, phone samples from the nearest frame) with a warning naming the
  folder, so the model's time step never changes silently.
- A sequence shorter than T yields no window (not an error): `windows_from_sequence` returns an
  empty `Windows`; `load_windows` raises when a whole data set yields none.
- The bearing channels (trackfuse.channels.BEARING_CHANNELS: the phone's calibrated direction
  of walking relative to the camera) are computed per sequence when `channels` names them: the
  heading calibration (`trackfuse.heading.calibrate_tracks`, camera.json's north_deg when
  given) of every owner's phone, from the owner's ground-truth boxes on the frames the camera
  saw them (visibility >= `min_visibility`; the hidden frames are never read, as the tracker
  never sees them) over the whole sequence, as `trackfuse track` writes heading.json after a
  run; the bearing of each frame is the phone's heading minus that offset. NaN where the phone
  was never calibrated (no walking seen) or the scene has no camera model.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from trackfuse.channels import BEARING_CHANNELS, BEARING_PHONE_CHANNELS, PHONE_CHANNELS
from trackfuse.config import Config, bounded

F64 = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class WindowConfig(Config):
    """How windows are cut.

    Attributes:
        length: frames per window T (2..1000).
        stride: frames between window starts (1..length); smaller gives more, more correlated
            windows.
        frame_rate_hz: the model's frame rate; sequences at an integer multiple are subsampled,
            others resampled onto its grid (`resample_track`).
        channels: phone channels kept, in this order (subset of BEARING_PHONE_CHANNELS: the
            22 PHONE_CHANNELS and the two bearing channels, module docs).
        min_visibility: gt visibility at or above which a frame counts as seen by the camera.
    """

    length: int = bounded(50, 2, 1000, integer=True)
    stride: int = bounded(10, 1, 1000, integer=True)
    frame_rate_hz: float = bounded(10.0, 0.1, 1000.0)
    channels: tuple[str, ...] = PHONE_CHANNELS
    min_visibility: float = bounded(0.25, 0.0, 1.0)

    def __post_init__(self) -> None:
        super().__post_init__()  # the bounded fields
        if self.stride > self.length:
            raise ValueError(
                f"WindowConfig.stride ({self.stride}) must be <= length ({self.length})"
            )
        unknown = [c for c in self.channels if c not in BEARING_PHONE_CHANNELS]
        if unknown:
            raise ValueError(
                f"WindowConfig.channels: unknown channels {unknown}; known: {BEARING_PHONE_CHANNELS}"
            )
        if len(set(self.channels)) != len(self.channels):
            raise ValueError(f"WindowConfig.channels has duplicates: {self.channels}")
        object.__setattr__(self, "channels", tuple(self.channels))


@dataclass(frozen=True, eq=False)
class Windows:
    """N windows of T frames, as aligned arrays.

    Attributes:
        layouts: (N, T, 5) float64 ground-truth layouts.
        camera: (N, T) bool, True where the camera saw the person.
        phone: (N, T, C) float64 phone features (NaN where missing).
        times: (N, T) float64 seconds.
        scene: (N,) int index into `scenes` (the sequence each window came from).
        person: (N,) int gt id.
        start: (N,) int first frame number of the window (frames of the source sequence).
        scenes: names of the source sequences.
        channels: the phone channel names of the C columns.
        image_size: (N, 2) float64 image (width, height) pixels of each window's sequence.
        cameras: one camera model per entry of `scenes` (the scene's camera.json, read by
            `trackfuse.io.datasets.Sequence.open(...).camera`), None where the scene has none or
            the windows were made without one; the PDR residual base of LTrajDiff
            (`base_kind="pdr"`) needs it. Default: None for every scene.
    """

    layouts: F64
    camera: NDArray[np.bool_]
    phone: F64
    times: F64
    scene: NDArray[np.int64]
    person: NDArray[np.int64]
    start: NDArray[np.int64]
    scenes: tuple[str, ...] = ()
    channels: tuple[str, ...] = PHONE_CHANNELS
    image_size: F64 | None = None
    cameras: tuple | None = None

    def __post_init__(self) -> None:
        lay = np.asarray(self.layouts, dtype=np.float64)
        if lay.ndim != 3 or lay.shape[2] != 5:
            raise ValueError(f"Windows.layouts must be (N, T, 5), got {lay.shape}")
        n, t, _ = lay.shape
        phone = np.asarray(self.phone, dtype=np.float64)
        if phone.shape[:2] != (n, t) or phone.ndim != 3 or phone.shape[2] != len(self.channels):
            raise ValueError(
                f"Windows.phone must be ({n}, {t}, {len(self.channels)}), got {phone.shape}"
            )
        for name in ("camera", "times"):
            if np.shape(getattr(self, name)) != (n, t):
                raise ValueError(
                    f"Windows.{name} must be ({n}, {t}), got {np.shape(getattr(self, name))}"
                )
        for name in ("scene", "person", "start"):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(
                    f"Windows.{name} must be ({n},), got {np.shape(getattr(self, name))}"
                )
        if n and not np.isfinite(lay).all():
            raise ValueError(
                "Windows.layouts must be finite (windows need a gt box on every frame)"
            )
        size = (
            np.full((n, 2), np.nan)
            if self.image_size is None
            else np.asarray(self.image_size, float)
        )
        if size.shape != (n, 2):
            raise ValueError(f"Windows.image_size must be ({n}, 2), got {size.shape}")
        object.__setattr__(self, "layouts", lay)
        object.__setattr__(self, "phone", phone)
        object.__setattr__(self, "camera", np.asarray(self.camera, dtype=bool))
        object.__setattr__(self, "times", np.asarray(self.times, dtype=np.float64))
        for name in ("scene", "person", "start"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=np.int64))
        object.__setattr__(self, "image_size", size)
        cams = (None,) * len(self.scenes) if self.cameras is None else tuple(self.cameras)
        if len(cams) != len(self.scenes):
            raise ValueError(
                f"Windows.cameras must have one entry per scene ({len(self.scenes)}), got {len(cams)}"
            )
        object.__setattr__(self, "cameras", cams)

    def row_cameras(self) -> list:
        """(N,) the camera of each window's scene (None where unknown)."""
        cams = self.cameras
        return [cams[s] if 0 <= s < len(cams) else None for s in self.scene.tolist()]

    def __len__(self) -> int:
        return self.layouts.shape[0]

    @property
    def length(self) -> int:
        return self.layouts.shape[1]

    @property
    def group(self) -> NDArray[np.int64]:
        """(N,) id shared by the windows of one scene over the same frames (people seen
        together); HiVT-lite attends across a group."""
        keys = self.scene * 10_000_000 + self.start
        _, inverse = np.unique(keys, return_inverse=True)
        return inverse.astype(np.int64)

    def __getitem__(self, index: NDArray | slice | Sequence[int]) -> Windows:
        return Windows(
            self.layouts[index], self.camera[index], self.phone[index], self.times[index],
            self.scene[index], self.person[index], self.start[index], self.scenes,
            self.channels, self.image_size[index], self.cameras,
        )  # fmt: skip

    def select_channels(self, channels: Sequence[str]) -> Windows:
        """The same windows with phone columns `channels` (KeyError naming a missing one)."""
        missing = [c for c in channels if c not in self.channels]
        if missing:
            raise KeyError(f"phone channels {missing} not in these windows (have {self.channels})")
        cols = [self.channels.index(c) for c in channels]
        return Windows(
            self.layouts, self.camera, self.phone[:, :, cols], self.times, self.scene,
            self.person, self.start, self.scenes, tuple(channels), self.image_size, self.cameras,
        )  # fmt: skip

    @classmethod
    def concatenate(cls, parts: Iterable[Windows]) -> Windows:
        """Join window sets; scene indices are renumbered into one `scenes` tuple."""
        parts = [p for p in parts]
        if not parts:
            raise ValueError("Windows.concatenate needs at least one part")
        channels = parts[0].channels
        lengths = {p.length for p in parts if len(p)}
        if len(lengths) > 1:
            raise ValueError(f"cannot concatenate windows of different lengths {sorted(lengths)}")
        if any(p.channels != channels for p in parts):
            raise ValueError("cannot concatenate windows with different phone channels")
        scenes: list[str] = []
        cameras: list = []
        scene_idx = []
        for p in parts:
            offset = len(scenes)
            scenes.extend(p.scenes)
            cameras.extend(p.cameras)
            scene_idx.append(p.scene + offset)
        t = next(iter(lengths)) if lengths else parts[0].length
        keep = [p for p in parts if len(p)] or parts[:1]
        return cls(
            np.concatenate([p.layouts.reshape(-1, t, 5) for p in keep]),
            np.concatenate([p.camera.reshape(-1, t) for p in keep]),
            np.concatenate([p.phone.reshape(-1, t, len(channels)) for p in keep]),
            np.concatenate([p.times.reshape(-1, t) for p in keep]),
            np.concatenate([s for p, s in zip(parts, scene_idx) if len(p)] or [np.zeros(0, int)]),
            np.concatenate([p.person for p in keep]),
            np.concatenate([p.start for p in keep]),
            tuple(scenes),
            channels,
            np.concatenate([p.image_size.reshape(-1, 2) for p in keep]),
            tuple(cameras),
        )

    @classmethod
    def empty(cls, length: int = 50, channels: tuple[str, ...] = PHONE_CHANNELS) -> Windows:
        z = np.zeros(0, dtype=np.int64)
        return cls(
            np.zeros((0, length, 5)), np.zeros((0, length), bool),
            np.zeros((0, length, len(channels))), np.zeros((0, length)), z, z, z, (), channels,
        )  # fmt: skip


def subsample_step(frame_rate_hz: float, target_hz: float) -> int:
    """Integer frame step that brings `frame_rate_hz` to `target_hz` (ValueError otherwise)."""
    if not (math.isfinite(frame_rate_hz) and frame_rate_hz > 0):
        raise ValueError(f"frame rate must be a positive number, got {frame_rate_hz}")
    step = round(frame_rate_hz / target_hz)
    if step < 1 or abs(frame_rate_hz / step - target_hz) > 0.02 * target_hz:
        raise ValueError(
            f"sequence frame rate {frame_rate_hz:g} Hz is not an integer multiple of the model's "
            f"{target_hz:g} Hz; resample the sequence or train with WindowConfig(frame_rate_hz=...)"
        )
    return step


def is_rate_multiple(frame_rate_hz: float, target_hz: float) -> bool:
    """True when `subsample_step` can bring `frame_rate_hz` to `target_hz` by a frame step."""
    try:
        subsample_step(frame_rate_hz, target_hz)
    except ValueError:
        return False
    return True


def resample_track(
    frames: NDArray[np.int64],
    times: F64,
    layouts: F64,
    seen: NDArray[np.bool_],
    rate_hz: float,
) -> tuple[NDArray[np.int64], F64, F64, NDArray[np.bool_], NDArray[np.int64]]:
    """One person's rows at any frame rate, put on a `rate_hz` time grid.

    For sequences whose rate is not an integer multiple of the model's (MOT17's 14 and 25 Hz,
    2.5 Hz pedestrian benchmarks): grid times k / rate_hz (seconds on the sequence's clock)
    from the first to the last row; each grid frame lies between two rows (or on one) and
    takes their layouts linearly in time. A grid frame between two rows that are not
    consecutive frames (the person was out of view) is dropped, so windows still never
    straddle a gap. A grid frame counts as seen only when both rows around it were seen.

    Args:
        frames: (F,) the person's frame numbers, increasing; times: (F,) their seconds,
            increasing; layouts: (F, 5); seen: (F,) bool.
        rate_hz: the model's frame rate.

    Returns:
        (grid numbers k (G,), consecutive where the grid is unbroken; times (G,); layouts
        (G, 5); seen (G,); index of the nearest row (G,), for the phone sample and the
        frame number to report).
    """
    f = np.asarray(frames, np.int64)
    tm = np.asarray(times, float)
    if len(f) == 0:
        e = np.zeros(0, np.int64)
        return e, np.zeros(0), np.zeros((0, 5)), np.zeros(0, bool), e
    eps = 1e-6
    k = np.arange(math.ceil(tm[0] * rate_hz - eps), math.floor(tm[-1] * rate_hz + eps) + 1)
    tg = k / rate_hz
    i = np.clip(np.searchsorted(tm, tg + eps / rate_hz, side="right") - 1, 0, len(f) - 1)
    j = np.minimum(i + 1, len(f) - 1)
    span = tm[j] - tm[i]
    w = np.where(span > 0, np.clip((tg - tm[i]) / np.where(span > 0, span, 1.0), 0.0, 1.0), 0.0)
    on_row = w <= eps
    ok = on_row | (f[j] - f[i] == 1)
    lay = (1 - w)[:, None] * layouts[i] + w[:, None] * layouts[j]
    sn = np.where(on_row, seen[i], seen[i] & seen[j])
    near = np.where(w < 0.5, i, j)
    return k[ok], tg[ok], lay[ok], sn[ok], near[ok]


def cut_windows(
    frames: NDArray[np.int64],
    layouts: F64,
    camera: NDArray[np.bool_],
    phone: F64,
    times: F64,
    *,
    length: int,
    stride: int,
) -> list[int]:
    """Start indices of the windows inside one person's track.

    Args:
        frames: (F,) frame numbers of the person's gt rows (at the model's rate, any order).
        layouts, camera, phone, times: aligned with `frames` (unused here; the caller slices).
        length: T; stride: frames between starts.

    Returns:
        Indices i into the sorted arrays such that rows i .. i+T-1 are T consecutive frames
        (no frame missing): windows never straddle an out-of-view gap.
    """
    del layouts, camera, phone, times
    f = np.asarray(frames)
    if len(f) < length:
        return []
    # consecutive run boundaries: a new run starts where the frame step is not 1
    breaks = np.flatnonzero(np.diff(f) != 1) + 1
    starts: list[int] = []
    for run in np.split(np.arange(len(f)), breaks):
        if len(run) < length:
            continue
        starts.extend(int(run[0] + s) for s in range(0, len(run) - length + 1, stride))
    return starts


def windows_from_tracks(
    tracks: Sequence[dict],
    cfg: WindowConfig,
    *,
    scene_name: str = "memory",
    image_size: tuple[float, float] | None = None,
    camera: object | None = None,
) -> Windows:
    """Cut windows from in-memory per-person arrays.

    Args:
        tracks: dicts with "person" (int), "frames" (F,), "layouts" (F,5), "camera" (F,) bool,
            "phone" (F,C) in `cfg.channels` order, "times" (F,) — frames already at the
            model's rate (consecutive frame numbers).
        cfg: window config (length, stride).
        camera: the scene's `trackfuse.io.datasets.CameraModel` (None: unknown), kept in
            `Windows.cameras`.
    """
    out = {k: [] for k in ("layouts", "camera", "phone", "times", "person", "start")}
    t = cfg.length
    for tr in tracks:
        order = np.argsort(tr["frames"])
        frames = np.asarray(tr["frames"])[order]
        lay = np.asarray(tr["layouts"], float)[order]
        cam = np.asarray(tr["camera"], bool)[order]
        ph = np.asarray(tr["phone"], float)[order]
        tm = np.asarray(tr["times"], float)[order]
        if ph.shape != (len(frames), len(cfg.channels)):
            raise ValueError(
                f"person {tr['person']}: phone must be ({len(frames)}, {len(cfg.channels)}), got {ph.shape}"
            )
        for i in cut_windows(frames, lay, cam, ph, tm, length=t, stride=cfg.stride):
            if not np.isfinite(lay[i : i + t]).all():
                continue  # a gt box without depth: not a usable target
            out["layouts"].append(lay[i : i + t])
            out["camera"].append(cam[i : i + t])
            out["phone"].append(ph[i : i + t])
            out["times"].append(tm[i : i + t])
            out["person"].append(int(tr["person"]))
            out["start"].append(int(frames[i]))
    n = len(out["layouts"])
    if n == 0:
        return Windows.empty(t, cfg.channels)
    size = np.tile(np.asarray(image_size if image_size else (np.nan, np.nan), float), (n, 1))
    return Windows(
        np.stack(out["layouts"]), np.stack(out["camera"]), np.stack(out["phone"]),
        np.stack(out["times"]), np.zeros(n, np.int64), np.asarray(out["person"]),
        np.asarray(out["start"]), (scene_name,), cfg.channels, size, (camera,),
    )  # fmt: skip


def phone_features(
    imu: F64, ftm: F64, rssi: F64, channels: Sequence[str], bearing_deg: F64 | None = None
) -> F64:
    """Stack IMU19 (..., 19), FTM2 (..., 2), RSSI (...) and the bearing (..., degrees, NaN
    where unknown; None: unknown everywhere) into (..., C) in `channels` order."""
    from trackfuse.heading import bearing_features

    rssi = np.asarray(rssi)
    bear = np.full(rssi.shape, np.nan) if bearing_deg is None else np.asarray(bearing_deg, float)
    full = np.concatenate([imu, ftm, rssi[..., None], bearing_features(bear)], axis=-1)
    cols = [BEARING_PHONE_CHANNELS.index(c) for c in channels]
    return full[..., cols]


def sequence_bearings(
    seq: object, min_visibility: float, series: object | None = None
) -> dict[str, F64]:
    """Per owner phone, (K,) the calibrated bearing (degrees clockwise from the optical axis)
    on every frame of the sequence (module docs), from the owners' seen gt boxes; {} when the
    sequence has no camera model, no IMU or no owner seen walking. `series`: the sequence's
    `phone_series()` when the caller has it (else it is read here)."""
    from types import SimpleNamespace

    from trackfuse.boxes import tlwh_to_cxcywh
    from trackfuse.channels import QUAT
    from trackfuse.heading import calibrate_tracks

    cam = getattr(seq, "camera", None)
    if series is None:
        series = seq.phone_series()  # type: ignore[attr-defined]
    gt = seq.gt  # type: ignore[attr-defined]
    if cam is None or series is None or gt is None or not seq.owners:  # type: ignore[attr-defined]
        return {}
    frames_all = np.asarray(gt.frames, np.int64)
    ids_all = np.asarray(gt.ids, np.int64)
    vis_all = np.asarray(gt.visibility, float)
    n = len(series.times)
    ids = [str(p) for p in series.phone_ids]
    tracks = []
    for phone_id, person in seq.owners.items():  # type: ignore[attr-defined]
        if str(phone_id) not in ids:
            continue
        rows = np.flatnonzero((ids_all == int(person)) & (frames_all >= 1) & (frames_all <= n))
        if len(rows) < 2:
            continue
        rows = rows[np.argsort(frames_all[rows])]
        fr = frames_all[rows]
        lay = tlwh_to_cxcywh(np.asarray(gt.tlwh, float)[rows])
        if seq.gt_depth is not None:  # type: ignore[attr-defined]
            depth = seq.gt_depth.lookup(fr, np.full(len(fr), int(person)))  # type: ignore[attr-defined]
        else:
            depth = np.full(len(fr), np.nan)
        states = np.where(vis_all[rows] >= min_visibility, 0, 1)
        tracks.append(SimpleNamespace(phone_id=str(phone_id), frames=fr, states=states,
                                      layouts=np.c_[lay, depth]))  # fmt: skip
    if not tracks:
        return {}
    cal = calibrate_tracks(tracks, series.times, ids, series.imu, cam,
                           known_north_deg=getattr(cam, "north_deg", None))  # fmt: skip
    out = {}
    for tr in tracks:
        bear, _ = cal.direction(tr.phone_id, series.imu[:, ids.index(tr.phone_id), QUAT])
        if np.isfinite(bear).any():
            out[tr.phone_id] = bear
    return out


def windows_from_sequence(path: str | Path, cfg: WindowConfig) -> Windows:
    """Cut the windows of every phone owner in one sequence folder (trackfuse.io.datasets format).

    Only people who own a phone (owners.csv) give windows, since the phone signal is an input.
    Raises FileNotFoundError / ValueError with the folder named when gt, depth or phones are
    absent or the frame rate is not a positive number (other rates are resampled, with a
    warning).
    """
    from trackfuse.boxes import tlwh_to_cxcywh
    from trackfuse.io.datasets import Sequence as Seq  # local: the reader is another module

    seq = Seq.open(path)
    name = Path(path).name
    if seq.gt is None:
        raise FileNotFoundError(f"{path}: no gt/gt.txt: windows need ground truth")
    if seq.gt_depth is None:
        raise FileNotFoundError(f"{path}: no gt/depth.txt: windows need depth")
    if not seq.owners:
        raise FileNotFoundError(f"{path}: no phones/owners.csv: windows need each person's phone")
    series = seq.phone_series()
    if series is None:
        raise FileNotFoundError(f"{path}: no phone data (phones/imu.csv, phones/wifi.csv)")
    rate = float(seq.info.frame_rate)
    resample = not is_rate_multiple(rate, cfg.frame_rate_hz) and math.isfinite(rate) and rate > 0
    if resample:
        warnings.warn(
            f"{path}: {rate:g} Hz is not an integer multiple of the model's "
            f"{cfg.frame_rate_hz:g} Hz; its tracks are resampled onto a {cfg.frame_rate_hz:g} Hz "
            "grid (layouts linear in time, phone samples from the nearest frame)",
            stacklevel=2,
        )
        step = 1
    else:
        step = subsample_step(rate, cfg.frame_rate_hz)  # a clear error for a bad rate
    gt = seq.gt
    frames_all = np.asarray(gt.frames, dtype=np.int64)
    ids_all = np.asarray(gt.ids, dtype=np.int64)
    phone_ids = [str(p) for p in series.phone_ids]
    n_frames = len(series.times)
    bearings = (
        sequence_bearings(seq, cfg.min_visibility, series)
        if any(c in cfg.channels for c in BEARING_CHANNELS)
        else {}
    )
    tracks = []
    for phone_id, person in sorted(seq.owners.items(), key=lambda kv: kv[1]):
        if str(phone_id) not in phone_ids:
            continue
        sel = (ids_all == int(person)) & (frames_all <= n_frames)
        if gt.consider is not None:
            sel &= np.asarray(gt.consider, bool)
        rows = np.flatnonzero(sel)
        if len(rows) == 0:
            continue
        rows = rows[np.argsort(frames_all[rows])]
        frames = frames_all[rows]
        keep = (frames - frames[0]) % step == 0  # subsample onto the model's rate
        rows, frames = rows[keep], frames[keep]
        cxcywh = tlwh_to_cxcywh(np.asarray(gt.tlwh, float)[rows])
        depth = seq.gt_depth.lookup(frames, np.full(len(frames), int(person)))
        vis = np.asarray(gt.visibility, float)[rows]
        lay = np.concatenate([cxcywh, depth[:, None]], axis=1)
        cam = vis >= cfg.min_visibility
        k = frames - 1
        times = series.times[k]
        model_frames = (frames - frames[0]) // step + frames[0]  # consecutive at model rate
        if resample:
            model_frames, times, lay, cam, near = resample_track(
                frames, times, lay, cam, cfg.frame_rate_hz
            )
            frames, k = frames[near], k[near]
        p = phone_ids.index(str(phone_id))
        bear = bearings.get(str(phone_id))
        phone = phone_features(series.imu[k, p], series.ftm[k, p], series.rssi[k, p], cfg.channels,
                               None if bear is None else bear[k])  # fmt: skip
        tracks.append(
            {
                "person": int(person),
                "frames": model_frames,
                "raw_frames": frames,
                "layouts": lay,
                "camera": cam,
                "phone": phone,
                "times": times,
            }
        )
    size = (float(seq.info.im_width), float(seq.info.im_height))
    w = windows_from_tracks(tracks, cfg, scene_name=name, image_size=size, camera=seq.camera)
    if (step != 1 or resample) and len(w):  # start frames in the sequence's own numbering
        starts = w.start
        lut = {}
        for tr in tracks:
            for a, b in zip(tr["frames"], tr["raw_frames"]):
                lut[(tr["person"], int(a))] = int(b)
        raw = np.array([lut[(int(p), int(s))] for p, s in zip(w.person, starts)])
        w = Windows(w.layouts, w.camera, w.phone, w.times, w.scene, w.person, raw, w.scenes,
                    w.channels, w.image_size, w.cameras)  # fmt: skip
    return w


def sequence_folders(root: str | Path) -> list[Path]:
    """Sequence folders under `root` (a folder holding seqinfo.ini, or one level of them)."""
    root = Path(root)
    if not root.exists():
        raise FileNotFoundError(f"data folder {root} does not exist")
    if (root / "seqinfo.ini").is_file():
        return [root]
    found = sorted(p.parent for p in root.glob("*/seqinfo.ini"))
    found += sorted(p.parent for p in root.glob("*/*/seqinfo.ini"))
    if not found:
        raise FileNotFoundError(f"no sequence folders (with seqinfo.ini) under {root}")
    return sorted(set(found))


def load_windows(roots: str | Path | Sequence[str | Path], cfg: WindowConfig) -> Windows:
    """Windows of every sequence under one or more data folders (ValueError when none)."""
    if isinstance(roots, (str, Path)):
        roots = [roots]
    parts = [windows_from_sequence(p, cfg) for r in roots for p in sequence_folders(r)]
    w = Windows.concatenate(parts)
    if len(w) == 0:
        raise ValueError(
            f"no window of {cfg.length} frames with gt on every frame in {list(map(str, roots))}"
        )
    return w


def split_by_scene(windows: Windows, val_fraction: float, seed: int) -> tuple[Windows, Windows]:
    """Split by source scene (no scene in both parts) when there are >= 2 scenes, else by
    window. Seeded."""
    rng = np.random.default_rng(seed)
    scenes = np.unique(windows.scene)
    if len(scenes) >= 2:
        n_val = max(1, round(val_fraction * len(scenes)))
        val_scenes = rng.permutation(scenes)[:n_val]
        is_val = np.isin(windows.scene, val_scenes)
    else:
        is_val = np.zeros(len(windows), bool)
        is_val[rng.permutation(len(windows))[: max(1, round(val_fraction * len(windows)))]] = True
    return windows[np.flatnonzero(~is_val)], windows[np.flatnonzero(is_val)]


def _synthetic_people(
    n_people: int,
    frames: int,
    seed: int,
    image_size: tuple[float, float],
    frame_rate_hz: float = 10.0,
) -> list[dict]:
    """Toy people: walk on a ground plane in front of a pinhole camera with smooth random
    headings; the phone reports a noisy ground velocity in acc_x/acc_y (m/s), gravity, a unit
    quaternion, FTM range to an access point at the camera (20 % dropped) and RSSI."""
    rng = np.random.default_rng(seed)
    fx, (w_img, h_img) = 900.0, image_size
    dt = 1.0 / frame_rate_hz
    people = []
    for person in range(1, n_people + 1):
        pos = np.array([rng.uniform(-4, 4), rng.uniform(5, 15)])
        heading = rng.uniform(0, 2 * np.pi)
        speed = rng.uniform(0.6, 1.6)
        xs, vs = [], []
        for _ in range(frames):
            heading += rng.normal(0, 0.08 * np.sqrt(10.0 * dt))
            v = speed * np.array([np.cos(heading), np.sin(heading)])
            pos = pos + v * dt
            pos[1] = np.clip(pos[1], 3.0, 25.0)
            xs.append(pos.copy())
            vs.append(v)
        xs, vs = np.array(xs), np.array(vs)
        depth = xs[:, 1]
        hgt = fx * 1.7 / depth
        lay = np.stack([w_img / 2 + fx * xs[:, 0] / depth, h_img * 0.45 + fx * 0.6 / depth,
                        0.4 * hgt, hgt, depth], axis=1)  # fmt: skip
        imu = np.zeros((frames, 19))
        imu[:, 0:2] = vs + rng.normal(0, 0.15, (frames, 2))
        imu[:, 9:12] = [0.0, 0.0, 9.81]
        imu[:, 15] = 1.0
        rng_m = np.linalg.norm(np.c_[xs, np.full(frames, 1.0)], axis=1)
        ftm = np.stack([rng_m + rng.normal(0, 0.5, frames), np.full(frames, 0.5)], axis=1)
        ftm[rng.random(frames) < 0.2] = np.nan
        rssi = -40.0 - 20 * np.log10(rng_m) + rng.normal(0, 2, frames)
        people.append({"person": person, "layouts": lay, "imu": imu, "ftm": ftm, "rssi": rssi,
                       "camera": rng.random(frames) > 0.2, "times": np.arange(frames) * dt})  # fmt: skip
    return people


def synthetic_windows(
    n_people: int,
    *,
    length: int = 50,
    frames: int = 120,
    seed: int = 0,
    channels: tuple[str, ...] = PHONE_CHANNELS,
    image_size: tuple[float, float] = (1280.0, 720.0),
    stride: int = 10,
) -> Windows:
    """A deterministic toy corpus in memory (tests and smoke runs, not the shipped model);
    see `_synthetic_people`. All people share one scene and start frame (one group per start)."""
    cfg = WindowConfig(length=length, stride=stride, channels=channels)
    tracks = [
        {"person": p["person"], "frames": np.arange(1, frames + 1), "layouts": p["layouts"],
         "camera": p["camera"], "phone": phone_features(p["imu"], p["ftm"], p["rssi"], channels),
         "times": p["times"]}
        for p in _synthetic_people(n_people, frames, seed, image_size)
    ]  # fmt: skip
    return windows_from_tracks(tracks, cfg, scene_name=f"synthetic-{seed}", image_size=image_size)


def write_synthetic_sequence(
    path: str | Path,
    *,
    n_people: int = 4,
    frames: int = 120,
    frame_rate_hz: float = 10.0,
    seed: int = 0,
    image_size: tuple[int, int] = (1280, 720),
) -> Path:
    """Write the toy people of `_synthetic_people` as a sequence folder (trackfuse.io.datasets
    format: seqinfo.ini, gt/gt.txt, gt/depth.txt, phones/*.csv) — for tests of the folder path."""
    from trackfuse.boxes import cxcywh_to_tlwh
    from trackfuse.io.datasets import DepthTable, GroundTruth, SeqInfo, write_sequence
    from trackfuse.io.phones import ImuTable, WifiTable

    people = _synthetic_people(n_people, frames, seed, image_size, frame_rate_hz)
    k = np.arange(1, frames + 1)
    fr = np.concatenate([k for _ in people])
    ids = np.concatenate([np.full(frames, p["person"]) for p in people])
    tlwh = np.concatenate([cxcywh_to_tlwh(p["layouts"][:, :4]) for p in people])
    vis = np.concatenate([np.where(p["camera"], 1.0, 0.0) for p in people])
    n = len(fr)
    gt = GroundTruth(fr, ids, tlwh, np.ones(n, bool), np.ones(n, np.int64), vis)
    depth = DepthTable(fr, ids, np.concatenate([p["layouts"][:, 4] for p in people]))
    t = np.concatenate([p["times"] for p in people])
    pid = np.concatenate([np.full(frames, f"phone{p['person']}") for p in people])
    order = np.lexsort((pid, t))
    imu = ImuTable(t[order], pid[order], np.concatenate([p["imu"] for p in people])[order])
    ftm = np.concatenate([p["ftm"] for p in people])[order]
    wifi = WifiTable(t[order], pid[order], ftm[:, 0], ftm[:, 1],
                     np.concatenate([p["rssi"] for p in people])[order])  # fmt: skip
    info = SeqInfo(Path(path).name, frame_rate_hz, frames, image_size[0], image_size[1])
    owners = {f"phone{p['person']}": p["person"] for p in people}
    return write_sequence(path, info, gt=gt, gt_depth=depth, imu=imu, wifi=wifi, owners=owners)
