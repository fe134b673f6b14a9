"""A preview video of a sequence folder with its ground truth drawn (for `make demo`).

Reads the folder through trackfuse.io.datasets (frames from video.mp4 or img1/, or a grey canvas
when it has none), and draws every gt box coloured by id: solid when at least half visible,
thin when mostly hidden, with "id visibility" above it; detections as thin white boxes; the
phone id over its owner's box when phones/owners.csv exists.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from trackfuse.io import datasets as ds


def _colour(track_id: int) -> tuple[int, int, int]:
    hue = (track_id * 47) % 180
    bgr = cv2.cvtColor(np.uint8([[[hue, 220, 255]]]), cv2.COLOR_HSV2BGR)[0, 0]
    return int(bgr[0]), int(bgr[1]), int(bgr[2])


def write_preview(
    seq_dir: str | Path, out_path: str | Path, *, max_frames: int | None = None
) -> Path:
    """Write `out_path` (mp4v) showing the sequence's frames with ground truth and detections.

    Raises:
        FileNotFoundError: no seqinfo.ini in seq_dir.
        ValueError: the folder has no gt/gt.txt.
    """
    seq = ds.Sequence.open(seq_dir)
    if seq.gt is None:
        raise ValueError(f"{seq_dir}: no gt/gt.txt to preview")
    w, h = seq.image_size
    n = seq.num_frames if seq.has_frames else seq.info.seq_length
    if max_frames is not None:
        n = min(n, max_frames)
    owner_of = {gt_id: pid for pid, gt_id in (seq.owners or {}).items()}
    gt = seq.gt
    try:
        with ds.VideoWriter(out_path, seq.info.frame_rate, (w, h)) as vw:
            for k in range(1, n + 1):
                img = (
                    seq.read_frame(k).copy() if seq.has_frames else np.full((h, w, 3), 90, np.uint8)
                )
                if seq.det is not None:
                    for box in seq.det.frame(k).boxes:
                        x1, y1, x2, y2 = np.round(box).astype(int)
                        cv2.rectangle(img, (x1, y1), (x2, y2), (255, 255, 255), 1)
                rows = np.flatnonzero(gt.frames == k)
                for r in rows:
                    tid = int(gt.ids[r])
                    x, y, bw, bh = gt.tlwh[r]
                    vis = float(gt.visibility[r])
                    col = _colour(tid)
                    thick = 2 if not np.isfinite(vis) or vis >= 0.5 else 1
                    p1 = (int(round(x)), int(round(y)))
                    p2 = (int(round(x + bw)), int(round(y + bh)))
                    cv2.rectangle(img, p1, p2, col, thick)
                    label = f"{tid} {vis:.2f}" if np.isfinite(vis) else str(tid)
                    if tid in owner_of:
                        label += f" {owner_of[tid]}"
                    cv2.putText(
                        img,
                        label,
                        (p1[0], max(p1[1] - 4, 10)),
                        cv2.FONT_HERSHEY_SIMPLEX,
                        0.45,
                        col,
                        1,
                    )
                cv2.putText(img, f"{seq.name}  frame {k}/{seq.info.seq_length}", (10, 22),
                            cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2)  # fmt: skip
                vw.write(img)
    finally:
        seq.close()
    return Path(out_path)
