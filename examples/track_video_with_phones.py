"""Track people in a video (or an image folder) with the phones they carry.

    python examples/track_video_with_phones.py VIDEO_OR_FOLDER --out DIR \
        [--imu phones/imu.csv --wifi phones/wifi.csv] [--detector mog2|hog|onnx:PATH] \
        [--infill linear|kalman|ltrajdiff|CKPT] [--fps 10] [--lag 10]

In: a video file (any OpenCV-readable format) or a folder of images (sorted by name), and
optionally the phone logs in trackfuse's sequence format (phones/imu.csv, phones/wifi.csv:
shared/specs/sequence-format.md). Out: DIR/tracks.txt (MOTChallenge), DIR/tracks.csv (every box
with depth, source, state and phone id) and DIR/annotated.mp4 (observed boxes solid, hidden
ones dashed, predicted spans with their spread, phone ids in the labels).

Without phone logs it runs camera-only (detector + tracker + gap filler). A sequence folder
(with seqinfo.ini) may be given instead of a video: its own det/det.txt and phones are used
(`trackfuse.run.track_sequence`).

Two runs to try:

    # a simulated campus scene: its rendered video and phone logs, MOG2 on the pixels
    trackfuse simulate runs/campus --preset campus --seed 0 --frames 300
    python examples/track_video_with_phones.py runs/campus/video.mp4 --fps 10 \
        --imu runs/campus/phones/imu.csv --wifi runs/campus/phones/wifi.csv --out runs/ex-sim

    # a real street video with OpenCV's HOG people detector (no phones there)
    python examples/track_video_with_phones.py \
        ../shared/data/videos/oxford_towncentre_clip_302f.mp4 --detector hog --out runs/ex-hog

The second shows the camera half only: HOG boxes tracked with ids that survive short
misses (linear filling up to 1 s), no phone ids and no phone-driven extensions; measured on
its first 60 frames: 9 tracks, no detector failures, about 2 frames/s on 2 busy cores (HOG
dominates the time).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from trackfuse.association.matcher import PhoneMatcher
from trackfuse.detectors.depth import ChainedDepth, GroundPlaneDepth, HeightPriorDepth, WithDepth
from trackfuse.detectors.factory import make_detector
from trackfuse.draw import render_video
from trackfuse.fill.registry import make_infiller
from trackfuse.io import datasets as ds
from trackfuse.pipeline import Pipeline, PipelineConfig
from trackfuse.run import track_sequence
from trackfuse.tracker import Tracker

IMAGE_EXT = (".jpg", ".jpeg", ".png", ".bmp")


def frames_of(source: Path) -> tuple[list[Path] | None, float | None, tuple[int, int], int]:
    """(image paths or None for a video, the video's fps or None, (w, h), frame count)."""
    if source.is_dir():
        images = sorted(p for p in source.iterdir() if p.suffix.lower() in IMAGE_EXT)
        if not images:
            raise FileNotFoundError(f"{source}: no images ({', '.join(IMAGE_EXT)})")
        first = cv2.imread(str(images[0]))
        if first is None:
            raise ValueError(f"{images[0]}: not a readable image")
        return images, None, (first.shape[1], first.shape[0]), len(images)
    cap = cv2.VideoCapture(str(source))
    if not cap.isOpened():
        raise FileNotFoundError(f"{source}: not a readable video")
    fps = cap.get(cv2.CAP_PROP_FPS) or None
    size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    return None, fps, size, n


def read_frames(source: Path, images: list[Path] | None) -> Iterator[np.ndarray]:
    if images is not None:
        for p in images:
            img = cv2.imread(str(p))
            if img is None:
                raise ValueError(f"{p}: not a readable image")
            yield img
        return
    cap = cv2.VideoCapture(str(source))
    try:
        while True:
            ok, img = cap.read()
            if not ok:
                return
            yield img
    finally:
        cap.release()


def track_video(
    source: str | Path,
    out: str | Path,
    *,
    imu: str | Path | None = None,
    wifi: str | Path | None = None,
    detector: str = "mog2",
    infill: str = "linear",
    fps: float | None = None,
    lag: int = 10,
    max_frames: int | None = None,
    camera: str | Path | None = None,
) -> dict:
    """Track `source` (video or image folder) with optional phone logs; write tracks and the
    annotated video under `out`. Returns a summary dict.

    Depth per detection (the phone matcher compares it with the FTM range) comes from the
    camera: `camera` (a camera.json; default: one beside the video, if any) gives the ground
    plane and the focal length, else the default camera (fx = image width) and a 1.7 m
    person-height prior, a rough guess."""
    source, out = Path(source), Path(out)
    if (source / "seqinfo.ini").is_file():
        det = "file" if detector == "mog2" and (source / "det" / "det.txt").is_file() else detector
        run = track_sequence(source, out, detector=det, infill=infill, video=True)
        return {
            "frames": run.frames,
            "tracks": run.tracks,
            "phones_used": run.phones_used,
            "detector_failures": run.detector_failures,
            "video": str(run.video),
        }
    images, video_fps, size, n = frames_of(source)
    rate = float(fps or video_fps or 10.0)
    if max_frames is not None:
        n = min(n, max_frames)
    times = np.arange(n) / rate
    stream = None
    if imu is not None or wifi is not None:
        stream = ds.PhoneStream(
            ds.read_imu(imu) if imu is not None else None,
            ds.read_wifi(wifi) if wifi is not None else None,
        )
    series = stream.on_frames(times) if stream is not None and len(stream) else None
    cam_path = Path(camera) if camera is not None else source.parent / "camera.json"
    cam = ds.read_camera(cam_path) if cam_path.is_file() else ds.CameraModel.default(*size)
    depth: list = [HeightPriorDepth(cam)]
    if cam.height_m:
        depth.insert(0, GroundPlaneDepth(cam, image_height=size[1]))
    det = WithDepth(make_detector(detector, None), ChainedDepth(depth))
    matcher = None
    if series is not None:
        matcher = PhoneMatcher(camera=cam, image_size=size, frame_rate=rate)
    pipe = Pipeline(
        det,
        Tracker(image_size=size, frame_rate=rate),
        matcher,
        make_infiller(infill, max_gap_s=10.0 if matcher else 1.0),
        config=PipelineConfig(lag_frames=lag),
    )
    k = 0
    for k, img in enumerate(read_frames(source, images), 1):
        if k > n:
            break
        phones = series.frame(k - 1) if series is not None else None
        pipe.step(img, phones, float(times[k - 1]))
    pipe.flush()
    tracks = pipe.finish()
    ds.write_tracks(out, tracks, size)
    frames = list(read_frames(source, images))[: pipe.frame] if pipe.frame else []
    video = render_video(out / "annotated.mp4", tracks, pipe.frame, rate, size,
                         (lambda j: frames[j - 1]) if frames else None)  # fmt: skip
    return {
        "frames": pipe.frame,
        "tracks": len(tracks),
        "phones_used": matcher is not None,
        "tracks_with_phone": sum(1 for t in tracks if t.phone_id),
        "detector_failures": pipe.detector_failures,
        "video": str(video),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("source", help="video file, image folder or sequence folder")
    p.add_argument("--out", required=True)
    p.add_argument("--imu", help="phones/imu.csv")
    p.add_argument("--wifi", help="phones/wifi.csv")
    p.add_argument("--detector", default="mog2", help="mog2 | hog | onnx:PATH (default mog2)")
    p.add_argument("--infill", default="linear", help="none|linear|kalman|ltrajdiff|CKPT")
    p.add_argument("--fps", type=float, default=None, help="frame rate (default: the video's)")
    p.add_argument("--lag", type=int, default=10, help="online lag, frames")
    p.add_argument("--max-frames", type=int, default=None)
    p.add_argument("--camera", default=None, help="camera.json (default: beside the video)")
    a = p.parse_args(argv)
    info = track_video(a.source, a.out, imu=a.imu, wifi=a.wifi, detector=a.detector,
                       infill=a.infill, fps=a.fps, lag=a.lag, max_frames=a.max_frames,
                       camera=a.camera)  # fmt: skip
    print(info)
    return 0


if __name__ == "__main__":
    sys.exit(main())
