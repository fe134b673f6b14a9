"""Read a sequence, run the pipeline, write the outputs: the one path behind `trackfuse track`.

    run = track_sequence("data/MOT17-04", "runs/mot17-04", infill="auto", video=True)
    run.tracks_txt        # runs/mot17-04/tracks.txt (MOTChallenge), tracks.csv beside it

Every option combination takes this path: `build_pipeline` sizes a `Pipeline` (detector,
tracker, phone matcher when the sequence has phone logs, the gap filler of `--infill`) to the
sequence, `run_sequence` feeds it every frame (images only when the detector needs them,
phones resampled onto the frame times), and `track_sequence` writes tracks.txt / tracks.csv
(docs/formats.md) and the annotated video. Camera-only with `stitch=False` gives ByteTrack's
output: one id per tracker track, gaps filled by linear interpolation.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np

from trackfuse.fill.registry import CLASSIC, LEARNED, make_infiller
from trackfuse.pipeline import Pipeline, PipelineConfig
from trackfuse.types import Track

__all__ = [
    "TrackRun",
    "build_pipeline",
    "calibration_usable",
    "focal_from_phones",
    "heading_camera",
    "needs_calibration",
    "phone_range_pairs",
    "resolve_detector",
    "resolve_infill",
    "run_sequence",
    "save_sequence",
    "self_calibrate",
    "track_sequence",
]

#: gap the filler bridges with phones (seconds), since they re-identify people after long
#: occlusions; without phones, the tracker's track buffer
PHONE_MAX_GAP_S = 15.0


@dataclasses.dataclass(frozen=True)
class TrackRun:
    """What one sequence's run produced.

    Attributes:
        name: the sequence's name (seqinfo.ini). out_dir: where its files are.
        frames, tracks: counts. seconds: wall time of the pipeline (detection, and the
            self-calibration's warm-up, included; writing the outputs excluded).
        tracker_ms_median: median milliseconds of `Tracker.update` per frame (tracker only).
        phones_used: the phone matcher ran. infill: the resolved filler spec.
        detector_failures: frames whose detector raised (tracked without detections).
        tracks_txt, tracks_csv, video: the files written (video None without `video`).
        calibration: calibration.json when the camera was self-calibrated (its "used" says
            whether the estimate was precise enough to be used), else None.
    """

    name: str
    out_dir: Path
    frames: int
    tracks: int
    seconds: float
    tracker_ms_median: float
    phones_used: bool
    infill: str
    detector_failures: int
    tracks_txt: Path
    tracks_csv: Path
    video: Path | None = None
    calibration: Path | None = None

    @property
    def fps(self) -> float:
        """Frames per second of the whole pipeline."""
        return self.frames / self.seconds if self.seconds > 0 else float("inf")


def resolve_infill(
    spec: str, checkpoint: str | Path | None, use_phones: bool
) -> tuple[str, Path | None]:
    """(spec, checkpoint) with "auto" resolved (pdr with phones, else linear) and a checkpoint
    path given as the spec turned into ("ltrajdiff"-style learned spec, path).

    Raises:
        FileNotFoundError: a spec that names no known filler and no existing file.
    """
    name = str(spec).strip()
    if name.lower() == "auto":
        return ("pdr" if use_phones else "linear"), None
    if name.lower() in (*CLASSIC, *LEARNED):
        return name.lower(), None if checkpoint is None else Path(checkpoint)
    path = Path(name)
    if not path.is_file():
        raise FileNotFoundError(f"--infill {name}: no such checkpoint file")
    return name, path


#: seconds of frames the self-calibration's warm-up looks at (image detectors): about 10 s
#: with 3-5 people in view fix the height and pitch when the focal length is known, about
#: 30 s when it is estimated too (docs/calibration.md)
CALIBRATION_WARMUP_S = 30.0
#: detections below this score are left out of the self-calibration (the tracker's
#: high_thresh: the boxes it would trust for a match)
CALIBRATION_MIN_SCORE = 0.5


def resolve_detector(spec: str, seq: Any) -> str:  # noqa: ANN401
    """The detector spec for an open Sequence: "auto" is the sequence's det/det.txt when it
    has one, else the shipped learned person detector when it has frames.

    Raises:
        ValueError: "auto" on a folder with neither detections nor frames (names the
            detectors there are).
    """
    name = str(spec).strip()
    if name.lower() != "auto":
        return name
    if seq.det is not None:
        return "file"
    from trackfuse.detectors.factory import DEFAULT_IMAGE_DETECTOR, DETECTOR_SPECS

    if seq.has_frames:
        return DEFAULT_IMAGE_DETECTOR

    raise ValueError(
        f"{seq.path}: no det/det.txt and no frames (img1/ or a video) to detect on; pass "
        f"--detector ({' | '.join(DETECTOR_SPECS)})"
    )


class _Replay:
    """A detector that serves cached detections for the frames it holds (the calibration
    warm-up's) and asks the wrapped detector for the others. `.detector` is the wrapped one
    (so `base_file_detector` sees through it)."""

    def __init__(self, detector: Any, cache: dict[int, Any]) -> None:  # noqa: ANN401
        self.detector = detector
        self._cache = cache

    def detect(self, frame: Any, frame_index: int) -> Any:  # noqa: ANN401
        got = self._cache.pop(int(frame_index), None)
        return got if got is not None else self.detector.detect(frame, frame_index)


class _Recorder:
    """A detector wrapper that keeps every frame's detections (for `save_sequence`)."""

    def __init__(self, detector: Any) -> None:  # noqa: ANN401
        self.detector = detector
        self.frames: list[tuple[int, Any]] = []

    def detect(self, frame: Any, frame_index: int) -> Any:  # noqa: ANN401
        d = self.detector.detect(frame, frame_index)
        self.frames.append((int(frame_index), d))
        return d

    def table(self) -> Any:  # noqa: ANN401
        return _detection_table(self.frames)


def _detection_table(pairs: list[tuple[int, Any]]) -> Any:  # noqa: ANN401
    """[(frame, Detections)] -> one DetectionTable (frames, tlwh, scores, depth)."""
    from trackfuse.boxes import xyxy_to_tlwh
    from trackfuse.io.datasets import DetectionTable

    rows = [(k, d) for k, d in pairs if len(d)]
    if not rows:
        return DetectionTable(np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros(0))
    return DetectionTable(
        np.concatenate([np.full(len(d), k, np.int64) for k, d in rows]),
        xyxy_to_tlwh(np.concatenate([d.boxes for _, d in rows])),
        np.concatenate([d.scores for _, d in rows]),
        np.concatenate([d.depth for _, d in rows]),
    )


def needs_calibration(camera: Any) -> bool:  # noqa: ANN401
    """True when the camera is unknown or lacks its height or pitch above the ground."""
    return camera is None or camera.height_m is None or camera.pitch_deg is None


def self_calibrate(
    seq: Any,  # noqa: ANN401
    detector: Any,  # noqa: ANN401
    *,
    warmup_s: float = CALIBRATION_WARMUP_S,
    detect_every: int = 1,
    progress: bool = False,
) -> tuple[Any, dict[int, Any]]:
    """Estimate the camera's height, pitch (and focal length when unknown) from the people
    the detector finds (`trackfuse.calibrate.calibrate_from_boxes`).

    A detection file is used whole (no cost); an image detector runs on the first
    `warmup_s` seconds of frames (every `detect_every`-th), and those detections are
    returned as a cache for the run to reuse, so no frame is detected twice.

    Returns:
        (SelfCalibration, or None when too few people were found (warned), {frame: Detections},
        the boxes it was fitted to: (tlwh (N, 4), scores (N,), frames (N,))).
    """
    import warnings

    from tqdm import tqdm

    from trackfuse.calibrate import calibrate_from_boxes
    from trackfuse.detectors.files import base_file_detector

    cache: dict[int, Any] = {}
    base = base_file_detector(detector)
    if base is not None and seq.det is not None:  # the whole file, on the run's score scale
        got = [(int(k), detector.detect(None, int(k))) for k in seq.det.frame_numbers]
    else:
        if not seq.has_frames:
            return None, cache, None
        n = min(seq.num_frames, max(1, int(round(warmup_s * seq.info.frame_rate))))
        every = max(1, int(detect_every))
        for k in tqdm(range(1, n + 1), disable=not progress, leave=False, desc="calibrating"):
            if (k - 1) % every == 0:
                cache[k] = detector.detect(seq.read_frame(k), k)
            else:
                seq.skip_frame(k)  # sequential decoding: a seek per frame is far slower
        got = list(cache.items())
    tab = _detection_table(got)
    tlwh, scores, frames = tab.tlwh, tab.scores, tab.frames
    intrinsics = seq.camera  # fx, fy, cx, cy when known
    try:
        cal = calibrate_from_boxes(tlwh, seq.info.image_size, scores=scores, frames=frames,
                                   camera=intrinsics, min_score=CALIBRATION_MIN_SCORE)  # fmt: skip
    except ValueError as exc:
        warnings.warn(f"{seq.path}: self-calibration skipped: {exc}", UserWarning, stacklevel=2)
        return None, cache, None
    return cal, cache, (tlwh, scores, frames)


def phone_range_pairs(seq: Any, tracks: list[Track], max_dt_s: float = 0.3) -> tuple:  # noqa: ANN401
    """(layouts (K, 5), FTM ranges (K,) m) of the detected boxes of tracks holding a phone,
    each with that phone's FTM reading nearest in time (within `max_dt_s`)."""
    from trackfuse.types import Source

    w = seq.wifi
    lays, rngs = [], []
    if w is None:
        return np.zeros((0, 5)), np.zeros(0)
    ok = np.isfinite(w.ftm_range)
    for t in tracks:
        if not t.phone_id:
            continue
        m = ok & (w.phone_ids == t.phone_id)
        if not m.any():
            continue
        tw, rw = w.t[m], w.ftm_range[m]
        det = t.sources == Source.DETECTED
        tf = (t.frames[det] - 1) / seq.info.frame_rate
        j = np.clip(np.searchsorted(tw, tf), 1, len(tw) - 1) if len(tw) > 1 else np.zeros(
            len(tf), np.int64)  # fmt: skip
        if len(tw) > 1:
            j = np.where(np.abs(tw[j - 1] - tf) < np.abs(tw[j] - tf), j - 1, j)
        near = np.abs(tw[j] - tf) <= max_dt_s
        lays.append(t.layouts[det][near])
        rngs.append(rw[j][near])
    if not lays:
        return np.zeros((0, 5)), np.zeros(0)
    return np.concatenate(lays), np.concatenate(rngs)


def focal_from_phones(
    cal: Any,  # noqa: ANN401  (a SelfCalibration with an estimated focal)
    boxes: tuple,
    image_size: tuple[int, int],
    layouts: Any,  # noqa: ANN401
    ranges: Any,  # noqa: ANN401
    *,
    min_pairs: int = 50,
) -> Any:  # noqa: ANN401
    """The self-calibration re-fitted with the focal length that best explains the matched
    phones' FTM ranges (which measure distance, the scale the boxes barely fix): candidate
    focals from 0.6x to 1.6x the estimate (10 % steps, then 2 % around the best), each with its
    own height and pitch from the boxes, scored by the median |FTM range - camera range| over
    the (box, reading) pairs (the median: some pairs are phones on the wrong person). None when
    there are too few pairs or no candidate beats the estimate by 20 %. A phone whose FTM reads
    a constant offset long (uncalibrated Android phones: 1.5-2.5 m) pulls the focal up; the
    median over several phones limits that, it does not remove it."""
    from trackfuse.calibrate import calibrate_from_boxes
    from trackfuse.geometry import CameraModel, ground_depth, track_range

    if len(ranges) < min_pairs:
        return None
    tlwh, scores, frames = boxes
    w, h = image_size

    def cost(c: Any) -> float:  # noqa: ANN401
        lay = np.array(layouts, np.float64, copy=True)
        lay[:, 4] = ground_depth(lay, c.camera)
        r = track_range(lay, c.camera)
        good = np.isfinite(r)
        return float(np.median(np.abs(ranges[good] - r[good]))) if good.sum() >= min_pairs \
            else np.inf  # fmt: skip

    base = cost(cal)
    best, best_cost, best_k = None, base, 1.0
    # a coarse grid (10 % steps), then a fine one (2 %) around its best
    for grid in (np.geomspace(0.6, 1.6, 11), np.geomspace(0.93, 1.07, 7)):
        centre = best_k
        for k in grid * (centre if grid[0] > 0.9 else 1.0):
            if grid[0] > 0.9 and abs(k - centre) < 1e-9:
                continue  # the coarse best, already scored
            f = float(cal.focal_px * k)
            try:
                c = calibrate_from_boxes(tlwh, image_size, scores=scores, frames=frames,
                                         camera=CameraModel(f, f, w / 2.0, h / 2.0),
                                         min_score=CALIBRATION_MIN_SCORE)  # fmt: skip
            except ValueError:
                continue
            v = cost(c)
            if v < best_cost:
                best, best_cost, best_k = c, v, k
    if best is None or not best_cost < 0.8 * base:
        return None
    note = (f"focal length from {len(ranges)} matched-phone FTM ranges: {best_k:.2f} x the "
            f"boxes' estimate; median range residual {base:.2f} -> {best_cost:.2f} m")  # fmt: skip
    return dataclasses.replace(best, focal_estimated=True, notes=[*best.notes, note])


def calibration_usable(cal: Any) -> bool:  # noqa: ANN401
    """A self-calibration precise enough to replace the fallbacks (straight-line phone dead
    reckoning, the height-prior depth): height within 10 % and pitch within 3 degrees (1
    std). Less certain ones are written to calibration.json with "used": false, and warned."""
    return bool(cal.height_std_m < 0.1 * cal.height_m and cal.pitch_std_deg < 3.0)


def build_pipeline(
    seq: Any,  # noqa: ANN401  (an open trackfuse.io.datasets.Sequence)
    *,
    detector: str = "auto",
    infill: str = "auto",
    phones: bool = True,
    checkpoint: str | Path | None = None,
    max_gap_s: float | None = None,
    lag_frames: int = 10,
    samples: int = 4,
    seed: int = 0,
    depth: str = "none",
    tracker_config: Any = None,  # noqa: ANN401
    score_norm: str = "auto",
    stitch: bool = True,
    calibrate: str = "auto",
    detect_every: int = 1,
    progress: bool = False,
    matcher_config: Any = None,  # noqa: ANN401  (an association.matcher.MatcherConfig)
    heading_bearing: bool = True,
    extend_hidden: bool = True,
    relink_ghosts: bool = False,
) -> Pipeline:
    """A Pipeline sized to an open `Sequence`.

    Args:
        detector, depth: trackfuse.detectors.factory specs ("file" reads det/det.txt; "auto"
            is "file" when the sequence has detections, else the learned "person" detector).
        infill: auto | none | linear | kalman | pdr | ltrajdiff | a checkpoint path
            (`trackfuse.fill.registry.make_infiller`); auto is pdr with phones, else linear.
        phones: use the sequence's phone logs (matcher, re-identification, extensions).
        checkpoint: for ltrajdiff, a checkpoint instead of the shipped weights.
        max_gap_s: longest gap filled (default: 15 s with phones, else the track buffer).
        lag_frames, stitch: `PipelineConfig.lag_frames`, `.stitch_by_motion`.
        heading_bearing, extend_hidden: `PipelineConfig.heading_bearing` (the online heading
            estimate on the sequence's camera, `heading_camera`), `.extend_hidden`.
        relink_ghosts: `PipelineConfig.relink_ghosts` (a person who walked out of the image
            and comes back takes their old id at once, by their phone's dead reckoning).
        matcher_config: the phone matcher's `MatcherConfig` (None: its defaults).
        samples, seed: the learned filler's samples per window and seed.
        tracker_config: a `TrackerConfig` (default `TrackerConfig()`).
        score_norm: auto | rank | none, see trackfuse.detectors.files.normalize_scores.
        calibrate: "auto" estimates the camera's height and pitch (and focal length) from
            the people (`self_calibrate`) when camera.json lacks them, and sets
            `seq.camera` to the estimate (kept in `pipe.calibration`); "off" never does.
        detect_every: run the detector on every N-th frame only (the caller passes
            `detect=False` to `Pipeline.step` on the others; `run_sequence` does).
        progress: a progress bar for the calibration warm-up.
    """
    import warnings

    from trackfuse.association.matcher import PhoneMatcher
    from trackfuse.detectors.depth import WithDepth
    from trackfuse.detectors.factory import make_depth_estimator, make_detector
    from trackfuse.detectors.files import normalize_scores
    from trackfuse.tracker import Tracker, TrackerConfig

    if calibrate not in ("auto", "off"):
        raise ValueError(f"calibrate must be 'auto' or 'off', got {calibrate!r}")
    if int(detect_every) < 1:
        raise ValueError(f"--detect-every must be at least 1, got {detect_every}")
    info = seq.info
    use_phones = bool(phones) and (seq.imu is not None or seq.wifi is not None)
    spec, ckpt = resolve_infill(infill, checkpoint, use_phones)
    cfg = tracker_config if tracker_config is not None else TrackerConfig()
    gap = max_gap_s if max_gap_s is not None else (
        PHONE_MAX_GAP_S if use_phones else cfg.track_buffer_s
    )  # fmt: skip
    if ckpt is not None and spec not in CLASSIC:  # a bad checkpoint fails before detecting
        from trackfuse.predictor.checkpoint import read_payload

        read_payload(ckpt)
    det: Any = normalize_scores(make_detector(resolve_detector(detector, seq), seq), score_norm,
                                seq.path)  # fmt: skip
    calibration, boxes = None, None
    if calibrate == "auto" and needs_calibration(seq.camera):
        calibration, cache, boxes = self_calibrate(seq, det, detect_every=detect_every,
                                                   progress=progress)  # fmt: skip
        if calibration is not None and calibration_usable(calibration):
            seq.camera = calibration.camera
        elif calibration is not None:
            warnings.warn(
                f"{seq.path}: self-calibration too uncertain to use (height "
                f"{calibration.height_m:.2f} +- {calibration.height_std_m:.2f} m, pitch "
                f"{calibration.pitch_deg:.1f} +- {calibration.pitch_std_deg:.1f} deg); the "
                "camera is used as given",
                UserWarning,
                stacklevel=2,
            )
        if cache:
            det = _Replay(det, cache)
    if depth != "none":
        det = WithDepth(det, make_depth_estimator(depth, seq))
    tracker = Tracker(cfg, image_size=info.image_size, frame_rate=info.frame_rate)
    matcher = None
    if use_phones:
        matcher = PhoneMatcher(
            matcher_config, camera=seq.camera, image_size=info.image_size,
            frame_rate=info.frame_rate,
        )  # fmt: skip
    inf = make_infiller(
        spec, max_gap_s=gap, samples=samples, seed=seed, checkpoint=ckpt, camera=seq.camera,
    )  # fmt: skip
    pcfg = PipelineConfig(
        lag_frames=lag_frames, stitch_by_motion=bool(stitch),
        heading_bearing=bool(heading_bearing), extend_hidden=bool(extend_hidden),
        relink_ghosts=bool(relink_ghosts),
    )  # fmt: skip
    pipe = Pipeline(det, tracker, matcher, inf, config=pcfg, camera=heading_camera(seq))
    pipe.calibration = calibration
    pipe.calibration_boxes = boxes
    pipe.detect_every = int(detect_every)
    return pipe


def run_sequence(
    pipe: Pipeline,
    sequence: Any,  # noqa: ANN401
    *,
    progress: bool = False,
    max_frames: int | None = None,
    detect_every: int | None = None,
) -> list[Track]:
    """Feed a whole sequence folder (a path or an open `Sequence`) through `pipe`; return
    `pipe.finish()`'s tracks.

    Frames are read only when the detector needs them; phones come from phones/*.csv
    resampled onto the frame times (a log that ends early gives silent phones from then on,
    one longer than the video is ignored past its last frame). `detect_every` (default: the
    pipeline's, 1) runs the detector on frames 1, 1 + N, 1 + 2N, ... only.

    Raises:
        ValueError: an image detector on a sequence without frames.
    """
    from tqdm import tqdm

    from trackfuse.detectors.files import base_file_detector
    from trackfuse.io.datasets import Sequence

    every = int(detect_every if detect_every is not None else getattr(pipe, "detect_every", 1))
    if every < 1:
        raise ValueError(f"detect_every must be at least 1, got {every}")
    seq = sequence if isinstance(sequence, Sequence) else Sequence.open(sequence)
    try:
        n = seq.num_frames if seq.has_frames else seq.info.seq_length
        if max_frames is not None:
            n = min(n, int(max_frames))
        times = seq.frame_times()[:n]
        series = seq.phone_series() if pipe.matcher is not None else None
        det = pipe.detector
        needs_image = det is not None and base_file_detector(det) is None
        if needs_image and not seq.has_frames:
            raise ValueError(f"{seq.path}: the detector needs frames (img1/ or a video)")
        for k in tqdm(range(1, n + 1), disable=not progress, leave=False, desc=seq.info.name):
            phones = series.frame(k - 1) if series is not None else None
            on = (k - 1) % every == 0
            img = seq.read_frame(k) if needs_image and on else None
            if needs_image and not on:
                seq.skip_frame(k)
            pipe.step(img, phones, float(times[k - 1]), detect=on)
        pipe.flush()
    finally:
        if seq is not sequence:
            seq.close()
    return pipe.finish()


def save_sequence(
    seq: Any,  # noqa: ANN401
    dest: str | Path,
    det: Any = None,  # noqa: ANN401  (a DetectionTable)
) -> Path:
    """Write an input (video, image folder or sequence) out as a sequence folder for later
    evaluation (`trackfuse evaluate`, `--detector file`): seqinfo.ini, the frames (the video
    copied as it is; images as img1/000001<ext>...), camera.json (given or self-calibrated),
    det/det.txt (the detections of this run) and phones/ (the logs given).

    Raises:
        ValueError: `dest` is the input's own folder.
    """
    import dataclasses as dc
    import shutil

    from trackfuse.io.datasets import write_sequence

    d = Path(dest)
    if d.resolve() == Path(seq.path).resolve():
        raise ValueError(f"--save-sequence {d}: that is the input's own folder")
    info = seq.info
    vid = seq._video
    imgs = seq._images
    if vid is not None:
        name = "video" + vid.path.suffix.lower()
        info = dc.replace(info, video=name, seq_length=seq.num_frames)
    else:
        info = dc.replace(info, video=None, im_dir="img1", seq_length=seq.num_frames)
    write_sequence(d, info, camera=seq.camera, det=det, imu=seq.imu, wifi=seq.wifi,
                   owners=seq.owners)  # fmt: skip
    if vid is not None:
        shutil.copyfile(vid.path, d / info.video)  # type: ignore[operator]
    elif imgs is not None:
        (d / "img1").mkdir(exist_ok=True)
        for k in range(1, seq.num_frames + 1):
            src = imgs.path_of(k)
            dst = d / "img1" / f"{k:06d}{info.im_ext}"
            if src.suffix == info.im_ext:
                shutil.copyfile(src, dst)
            else:  # pragma: no cover (mixed extensions in one folder)
                import cv2

                cv2.imwrite(str(dst), seq.read_frame(k))
    return d


def heading_camera(seq: Any) -> Any:  # noqa: ANN401
    """The camera the heading calibration puts tracks on the ground with: the sequence's
    (camera.json or its self-calibration), else the default for its image size (no height:
    box centres at their depth)."""
    from trackfuse.geometry import CameraModel

    return seq.camera if seq.camera is not None else CameraModel.default(*seq.info.image_size)


def write_heading(out_dir: str | Path, tracks: list[Track], seq: Any) -> Path | None:  # noqa: ANN401
    """out_dir/heading.json: the phones' heading offsets and the camera's north from the
    matched tracks (`trackfuse.heading.calibrate_tracks`; camera.json's north_deg when given),
    written atomically; None (nothing written) for a sequence without phone IMU logs."""
    from trackfuse.heading import calibrate_tracks, write_heading_json

    if getattr(seq, "imu", None) is None:
        return None
    series = seq.phone_series()
    if series is None or len(series.phone_ids) == 0:
        return None
    cam = heading_camera(seq)
    cal = calibrate_tracks(
        tracks, series.times, series.phone_ids.tolist(), series.imu, cam,
        known_north_deg=getattr(cam, "north_deg", None),
    )  # fmt: skip
    return write_heading_json(Path(out_dir) / "heading.json", cal)


def _matcher_config(uncalibrated: bool) -> Any:  # noqa: ANN401
    if not uncalibrated:
        return None
    from trackfuse.association.matcher import UNCALIBRATED_PHONES, MatcherConfig

    return MatcherConfig(**UNCALIBRATED_PHONES)  # type: ignore[arg-type]


def track_sequence(
    source: Any,  # noqa: ANN401  (a path: video, image folder, sequence folder; or a Sequence)
    out_dir: str | Path,
    *,
    detector: str = "auto",
    depth: str = "none",
    infill: str = "auto",
    checkpoint: str | Path | None = None,
    max_gap_s: float | None = None,
    score_norm: str = "auto",
    track_buffer_s: float | None = None,
    tracker_config: Any = None,  # noqa: ANN401
    lag_frames: int = 10,
    video: bool = False,
    progress: bool = True,
    phones: bool = True,
    stitch: bool = True,
    fps: float | None = None,
    phone_logs: str | Path | None = None,
    imu: str | Path | None = None,
    wifi: str | Path | None = None,
    camera: str | Path | None = None,
    calibrate: str = "auto",
    detect_every: int = 1,
    save_as: str | Path | None = None,
    uncalibrated_phones: bool = False,
    heading_bearing: bool = True,
    relink_ghosts: bool = False,
) -> TrackRun:
    """Track one input; write out_dir/tracks.txt, tracks.csv, joins.json (`Pipeline.joins`:
    which pieces of track were joined under one id), heading.json (with phone logs,
    `write_heading`) (+ annotated.mp4, calibration.json when the camera was self-calibrated,
    and relinks.json with `relink_ghosts` when the ghosts re-linked anyone:
    `Pipeline.ghost_relinks`).

    Args: as `build_pipeline`; `source` is a video file, an image folder, a sequence folder
    (`trackfuse.io.media.open_input`, with `fps`, `phone_logs` (a folder) or `imu` / `wifi`,
    and `camera`) or an open Sequence; `track_buffer_s` overrides the tracker config's
    buffer; `video` also renders the annotated video (frames from the input, or a black
    canvas); `save_as` writes the input out as a sequence folder (`save_sequence`);
    `uncalibrated_phones` tells the online matcher the phones' FTM may read a constant offset
    (`association.matcher.UNCALIBRATED_PHONES`; the offline phone paths estimate each phone's
    offset either way); `heading_bearing`, `relink_ghosts`: `PipelineConfig.heading_bearing`,
    `.relink_ghosts`.

    Raises:
        FileNotFoundError: an input that does not exist; a checkpoint that is absent.
        ValueError: bad specs, a corrupt checkpoint, an image detector without frames, a
            video OpenCV cannot open.
    """
    from trackfuse.io.atomic import atomic_write_text
    from trackfuse.io.datasets import Sequence, write_tracks
    from trackfuse.io.media import open_input
    from trackfuse.tracker import TrackerConfig

    cfg = tracker_config
    if track_buffer_s is not None:
        cfg = dataclasses.replace(cfg or TrackerConfig(), track_buffer_s=track_buffer_s)
    own = not isinstance(source, Sequence)
    seq = open_input(source, fps=fps, phones=phone_logs, imu=imu, wifi=wifi, camera=camera) \
        if own else source  # fmt: skip
    try:
        t0 = time.perf_counter()  # the calibration warm-up's detections count as run time
        opts = dict(
            detector=detector, infill=infill, phones=phones, checkpoint=checkpoint,
            max_gap_s=max_gap_s, depth=depth, tracker_config=cfg, lag_frames=lag_frames,
            score_norm=score_norm, stitch=stitch, detect_every=detect_every,
            matcher_config=_matcher_config(uncalibrated_phones),
            heading_bearing=heading_bearing, relink_ghosts=relink_ghosts,
        )  # fmt: skip
        pipe = build_pipeline(seq, calibrate=calibrate, progress=progress, **opts)
        recorder = None
        refine = (
            pipe.calibration is not None and pipe.calibration.focal_estimated
            and pipe.matcher is not None and seq.wifi is not None and depth == "none"
        )  # fmt: skip
        if save_as is not None or refine:
            recorder = pipe.detector = _Recorder(pipe.detector)
        tracks = run_sequence(pipe, seq, progress=progress)
        if refine:  # the focal length the boxes barely fix, from the phones' ranges
            lay, rng = phone_range_pairs(seq, tracks)
            better = focal_from_phones(pipe.calibration, pipe.calibration_boxes,
                                       seq.info.image_size, lay, rng)  # fmt: skip
            if better is not None and calibration_usable(better):
                seq.camera = better.camera
                again = build_pipeline(seq, calibrate="off", **opts)
                again.detector = _Replay(again.detector, dict(recorder.frames))
                tracks = run_sequence(again, seq, progress=progress)
                again.calibration = better
                pipe = again
        secs = time.perf_counter() - t0
        out = Path(out_dir)
        # an earlier run's joins.json must never sit beside these tracks: gone first, then
        # written last (a failure between leaves none, which nothing scores)
        (out / "joins.json").unlink(missing_ok=True)
        txt, csv = write_tracks(out, tracks, seq.info.image_size)
        write_heading(out, tracks, seq)
        from trackfuse.io.joins import write_joins

        write_joins(out / "joins.json", pipe.joins)
        if relink_ghosts and pipe.ghost_relinks:
            import json

            atomic_write_text(out / "relinks.json",
                              json.dumps({"relinks": pipe.ghost_relinks}, indent=1) + "\n")  # fmt: skip
        cal_path = None
        if pipe.calibration is not None:
            import json

            doc = {"used": calibration_usable(pipe.calibration), **pipe.calibration.to_dict()}
            cal_path = atomic_write_text(out / "calibration.json", json.dumps(doc, indent=2) + "\n")
        if save_as is not None:
            save_sequence(seq, save_as, det=recorder.table() if recorder else None)
        vid = None
        if video:
            from trackfuse.draw import render_video

            vid = render_video(
                out / "annotated.mp4", tracks, pipe.frame, seq.info.frame_rate,
                seq.info.image_size, seq.read_frame if seq.has_frames else None,
            )  # fmt: skip
        ms = pipe.tracker_ms
        return TrackRun(
            name=seq.info.name,
            out_dir=out,
            frames=pipe.frame,
            tracks=len(tracks),
            seconds=secs,
            tracker_ms_median=float(np.median(ms)) if len(ms) else 0.0,
            phones_used=pipe.matcher is not None,
            infill=resolve_infill(infill, checkpoint, pipe.matcher is not None)[0],
            detector_failures=pipe.detector_failures,
            tracks_txt=Path(txt),
            tracks_csv=Path(csv),
            video=None if vid is None else Path(vid),
            calibration=None if cal_path is None else Path(cal_path),
        )
    finally:
        if own:
            seq.close()
