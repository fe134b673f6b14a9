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

__all__ = ["TrackRun", "build_pipeline", "resolve_infill", "run_sequence", "track_sequence"]

#: gap the filler bridges with phones (seconds), since they re-identify people after long
#: occlusions; without phones, the tracker's track buffer
PHONE_MAX_GAP_S = 15.0


@dataclasses.dataclass(frozen=True)
class TrackRun:
    """What one sequence's run produced.

    Attributes:
        name: the sequence's name (seqinfo.ini). out_dir: where its files are.
        frames, tracks: counts. seconds: wall time of the pipeline (detection included).
        tracker_ms_median: median milliseconds of `Tracker.update` per frame (tracker only).
        phones_used: the phone matcher ran. infill: the resolved filler spec.
        detector_failures: frames whose detector raised (tracked without detections).
        tracks_txt, tracks_csv, video: the files written (video None without `video`).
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


def build_pipeline(
    seq: Any,  # noqa: ANN401  (an open trackfuse.io.datasets.Sequence)
    *,
    detector: str = "file",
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
) -> Pipeline:
    """A Pipeline sized to an open `Sequence`.

    Args:
        detector, depth: trackfuse.detectors.factory specs ("file" reads det/det.txt).
        infill: auto | none | linear | kalman | pdr | ltrajdiff | a checkpoint path
            (`trackfuse.fill.registry.make_infiller`); auto is pdr with phones, else linear.
        phones: use the sequence's phone logs (matcher, re-identification, extensions).
        checkpoint: for ltrajdiff, a checkpoint instead of the shipped weights.
        max_gap_s: longest gap filled (default: 15 s with phones, else the track buffer).
        lag_frames, stitch: `PipelineConfig.lag_frames`, `.stitch_by_motion`.
        samples, seed: the learned filler's samples per window and seed.
        tracker_config: a `TrackerConfig` (default `TrackerConfig()`).
        score_norm: auto | rank | none, see trackfuse.detectors.files.normalize_scores.
    """
    from trackfuse.association.matcher import PhoneMatcher
    from trackfuse.detectors.factory import make_detector
    from trackfuse.detectors.files import normalize_scores
    from trackfuse.tracker import Tracker, TrackerConfig

    info = seq.info
    use_phones = bool(phones) and (seq.imu is not None or seq.wifi is not None)
    spec, ckpt = resolve_infill(infill, checkpoint, use_phones)
    cfg = tracker_config if tracker_config is not None else TrackerConfig()
    gap = max_gap_s if max_gap_s is not None else (
        PHONE_MAX_GAP_S if use_phones else cfg.track_buffer_s
    )  # fmt: skip
    det = normalize_scores(
        make_detector(detector, seq, depth=None if depth == "none" else depth), score_norm, seq.path
    )
    tracker = Tracker(cfg, image_size=info.image_size, frame_rate=info.frame_rate)
    matcher = None
    if use_phones:
        matcher = PhoneMatcher(
            camera=seq.camera, image_size=info.image_size, frame_rate=info.frame_rate
        )
    inf = make_infiller(
        spec, max_gap_s=gap, samples=samples, seed=seed, checkpoint=ckpt, camera=seq.camera,
    )  # fmt: skip
    pipe = Pipeline(
        det,
        tracker,
        matcher,
        inf,
        config=PipelineConfig(lag_frames=lag_frames, stitch_by_motion=bool(stitch)),
    )
    return pipe


def run_sequence(
    pipe: Pipeline,
    sequence: Any,  # noqa: ANN401
    *,
    progress: bool = False,
    max_frames: int | None = None,
) -> list[Track]:
    """Feed a whole sequence folder (a path or an open `Sequence`) through `pipe`; return
    `pipe.finish()`'s tracks.

    Frames are read only when the detector needs them; phones come from phones/*.csv
    resampled onto the frame times (a log that ends early gives silent phones from then on,
    one longer than the video is ignored past its last frame).

    Raises:
        ValueError: an image detector on a sequence without frames.
    """
    from tqdm import tqdm

    from trackfuse.detectors.files import base_file_detector
    from trackfuse.io.datasets import Sequence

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
            img = seq.read_frame(k) if needs_image else None
            pipe.step(img, phones, float(times[k - 1]))
        pipe.flush()
    finally:
        if seq is not sequence:
            seq.close()
    return pipe.finish()


def track_sequence(
    seq_path: str | Path,
    out_dir: str | Path,
    *,
    detector: str = "file",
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
) -> TrackRun:
    """Track one sequence folder; write out_dir/tracks.txt, tracks.csv (+ annotated.mp4).

    Args: as `build_pipeline`; `track_buffer_s` overrides the tracker config's buffer;
    `video` also renders the annotated video (frames from the sequence, or a black canvas).

    Raises:
        FileNotFoundError: no such folder or no seqinfo.ini; a checkpoint that is absent.
        ValueError: bad specs, a corrupt checkpoint, an image detector without frames.
    """
    from trackfuse.io.datasets import Sequence, write_tracks
    from trackfuse.tracker import TrackerConfig

    cfg = tracker_config
    if track_buffer_s is not None:
        cfg = dataclasses.replace(cfg or TrackerConfig(), track_buffer_s=track_buffer_s)
    seq = Sequence.open(seq_path)
    try:
        pipe = build_pipeline(
            seq, detector=detector, infill=infill, phones=phones, checkpoint=checkpoint,
            max_gap_s=max_gap_s, depth=depth, tracker_config=cfg, lag_frames=lag_frames,
            score_norm=score_norm, stitch=stitch,
        )  # fmt: skip
        t0 = time.perf_counter()
        tracks = run_sequence(pipe, seq, progress=progress)
        secs = time.perf_counter() - t0
        out = Path(out_dir)
        txt, csv = write_tracks(out, tracks, seq.info.image_size)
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
        )
    finally:
        seq.close()
