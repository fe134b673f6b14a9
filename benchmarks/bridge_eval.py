"""`python -m benchmarks.bridge_eval [ROOT ...]`: gap fillers on long ground-truth occlusions.

For every simulated scene folder under each ROOT (default: the campus, street and crowd test
corpora made by `trackfuse simulate-corpus /tmp/pdr_corpus_<preset> --split test --n 9
--preset <preset> --frames 600`), every long *undetected* gap of each ground-truth person is
taken: a run of >= `--min-gap` consecutive frames in which the person is present and no
detection covers them (trackfuse.metrics.occlusion: per frame, one-to-one Hungarian matching
of the gt boxes to the detections at IoU >= 0.5), with the person present and detected in the
frames just before and after. Each gap becomes one InfillBatch window: the gt boxes (and gt
depth) of the frames `--context` before and after it in which the person is detected are the
seen frames (`--seen det`: the matched detection boxes and depths instead, with the
detector's noise); the person's phone (phones/owners.csv) resampled onto the frame times
(`Sequence.phone_series().features()`, as the pipeline builds `InfillBatch.phone`) is the
phone channel, NaN for people without a phone.

Each filler (linear, kalman, pdr) fills all windows of a scene in one call; reported per
preset: recall at IoU 0.5 and mean IoU of the filled box against the person's own gt box
over the gap frames (a NaN box counts IoU 0), for all gaps and for the gaps of phone owners,
plus how many of the pdr boxes came from the phone (bridge) rather than the linear fallback.

Extrapolation (`--tails`): the same windows cut at the end of each gap, so the gap is a
trailing hidden span (the person walks on unseen), scored over its first 3 seconds:
linear extrapolation (`LinearInfiller(extrapolate=True, max_extrapolate_s=3)`) against pdr.

Robustness (`--robust`): the phone channels are transformed as another sensor model might
deliver them, and pdr is run again on the phone owners' gaps:
- gyro_flip: gyroscope sign flipped (clockwise-positive rates);
- gravity_down: gravity, accelerometer and linear acceleration negated (iOS: gravity points
  down), so gyr . grav changes sign;
- lefthanded: x and y swapped on every vector sensor (a left-handed device frame), the
  gyroscope as a pseudovector (-P gyr);
- axes_permuted: every vector sensor's axes permuted cyclically (x, y, z) -> (y, z, x) (a
  device frame with other axis names, still right-handed);
- gyro_permuted: the gyroscope's axes permuted cyclically (x, y, z) -> (y, z, x) while gravity
  is not (a wrong axis map: the yaw rate is garbage);
- deg_per_s: gyroscope in degrees per second;
- no_gait: linear acceleration and accelerometer missing (NaN).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from trackfuse.boxes import iou_matrix, tlwh_to_xyxy
from trackfuse.channels import ACC, GRAV, GYR, LIN, MAG, N_PHONE
from trackfuse.fill.base import InfillBatch, Infiller
from trackfuse.io.datasets import Sequence

F64 = NDArray[np.float64]

DEFAULT_ROOTS = (
    "/tmp/pdr_corpus_campus/test",
    "/tmp/pdr_corpus/test",
    "/tmp/pdr_corpus_crowd/test",
)

VARIANTS = (
    "gyro_flip",
    "gravity_down",
    "lefthanded",
    "axes_permuted",
    "gyro_permuted",
    "deg_per_s",
    "no_gait",
)


@dataclass
class Windows:
    """The gap windows of one scene, plus what scoring needs."""

    batch: InfillBatch
    gap: NDArray[np.bool_]  # (B, T) frames of the gap being scored
    truth: F64  # (B, T, 4) gt tlwh
    has_phone: NDArray[np.bool_]  # (B,)


def _detected(seq: Sequence, det_iou: float = 0.5) -> tuple[NDArray, NDArray, F64, NDArray]:
    """Evaluated gt rows: (frames, ids, tlwh, matched detection row or -1), detected per the
    occlusion metric (one-to-one Hungarian matching at IoU >= det_iou in each frame)."""
    gt = seq.gt
    ev = gt.evaluated
    frames, ids, tlwh = gt.frames[ev], gt.ids[ev], gt.tlwh[ev]
    det = seq.det
    match = np.full(len(frames), -1, np.int64)
    for f in np.unique(frames):
        rows = np.flatnonzero(frames == f)
        d_rows = np.flatnonzero(det.frames == f)
        if len(d_rows) == 0:
            continue
        sim = iou_matrix(tlwh_to_xyxy(tlwh[rows]), tlwh_to_xyxy(det.tlwh[d_rows]))
        score = np.where(sim >= det_iou, sim, 0.0)
        r, c = linear_sum_assignment(-score)
        ok = score[r, c] > 0
        match[rows[r[ok]]] = d_rows[c[ok]]
    return frames, ids, tlwh, match


def scene_windows(
    seq: Sequence, min_gap: int, context: int, seen_from: str = "gt"
) -> Windows | None:
    """All long undetected gaps of a scene as one batch of windows (see the module docs).

    `seen_from`: "gt" (the seen frames carry the gt boxes and gt depth) or "det" (the matched
    detection boxes and their depth column: the detector's noise, as the tracker sees it)."""
    n = seq.info.seq_length
    times = seq.frame_times()[:n]
    frames, ids, tlwh, match = _detected(seq)
    detected = match >= 0
    depth_of = {}
    if seq.gt_depth is not None:
        gd = seq.gt_depth
        depth_of = {(int(f), int(i)): float(d) for f, i, d in zip(gd.frames, gd.ids, gd.depth)}
    series = seq.phone_series()
    feats = series.features() if series is not None else None  # (K, P, 22)
    phone_of = {int(g): p for p, g in (seq.owners or {}).items()}
    rows = []
    for pid in np.unique(ids):
        sel = np.flatnonzero(ids == pid)
        present = np.zeros(n + 2, bool)
        det_ok = np.zeros(n + 2, bool)
        lay = np.full((n + 2, 5), np.nan)
        box = np.full((n + 2, 4), np.nan)
        f = frames[sel]
        present[f] = True
        det_ok[f] = detected[sel]
        box[f] = tlwh[sel]
        src = tlwh[sel]
        dep = np.array([depth_of.get((int(k), int(pid)), np.nan) for k in f])
        if seen_from == "det":
            m = match[sel]
            src = np.where((m >= 0)[:, None], seq.det.tlwh[np.maximum(m, 0)], src)
            dep = np.where(m >= 0, seq.det.depth[np.maximum(m, 0)], dep)
        lay[f, 0] = src[:, 0] + src[:, 2] / 2
        lay[f, 1] = src[:, 1] + src[:, 3] / 2
        lay[f, 2:4] = src[:, 2:4]
        lay[f, 4] = dep
        und = present & ~det_ok
        edges = np.flatnonzero(np.diff(und.astype(np.int8)))
        for s0, s1 in zip(edges[::2] + 1, edges[1::2] + 1):  # und[s0:s1] True
            if s1 - s0 < min_gap or not (det_ok[s0 - 1] and det_ok[s1]):
                continue
            lo, hi = max(1, s0 - context), min(n, s1 - 1 + context)
            rows.append((int(pid), s0, s1, lo, hi, lay, box, det_ok))
    if not rows:
        return None
    b = len(rows)
    t = max(r[4] - r[3] + 1 for r in rows)
    layouts = np.full((b, t, 5), np.nan)
    mask = np.zeros((b, t), bool)
    valid = np.zeros((b, t), bool)
    tt = np.zeros((b, t))
    gap = np.zeros((b, t), bool)
    truth = np.full((b, t, 4), np.nan)
    phone = np.full((b, t, N_PHONE), np.nan)
    has_phone = np.zeros(b, bool)
    for i, (pid, s0, s1, lo, hi, lay, box, det_ok) in enumerate(rows):
        fr = np.arange(lo, hi + 1)
        m = len(fr)
        inside = (fr >= s0) & (fr < s1)
        layouts[i, :m] = lay[fr]
        mask[i, :m] = det_ok[fr] & ~inside
        valid[i, :m] = True
        tt[i, :m] = times[fr - 1]
        tt[i, m:] = times[fr[-1] - 1]
        gap[i, :m] = inside
        truth[i, :m] = box[fr]
        p = phone_of.get(pid)
        if feats is not None and p is not None and p in set(series.phone_ids.tolist()):
            j = int(np.flatnonzero(series.phone_ids == p)[0])
            phone[i, :m] = feats[fr - 1, j]
            has_phone[i] = True
    hidden = np.where(mask[..., None], layouts, np.nan)  # fillers must not read hidden boxes
    size = (float(seq.info.im_width), float(seq.info.im_height))
    batch = InfillBatch(hidden, mask, tt, valid, phone, size)
    return Windows(batch, gap, truth, has_phone)


def tail_windows(w: Windows, horizon_s: float) -> Windows:
    """The same windows cut at the end of each gap: the gap becomes a trailing hidden span
    (an occluded person still walking), scored over its first `horizon_s` seconds."""
    b, t = w.gap.shape
    idx = np.arange(t)[None]
    last_gap = np.where(w.gap, idx, -1).max(axis=1)
    after = idx > last_gap[:, None]
    first = np.where(w.gap, idx, t).min(axis=1)
    t0 = np.take_along_axis(w.batch.times, np.clip(first - 1, 0, t - 1)[:, None], axis=1)
    gap = w.gap & (w.batch.times - t0 <= horizon_s + 1e-9)
    bb = w.batch
    batch = InfillBatch(
        bb.layouts, bb.mask & ~after, bb.times, bb.valid & ~after, bb.phone, bb.image_size
    )
    return Windows(batch, gap, w.truth, w.has_phone)


def transform_phone(phone: F64, variant: str) -> F64:
    """The phone channels as another sensor model's conventions would give them."""
    p = phone.copy()
    if variant == "gyro_flip":
        p[..., GYR] *= -1.0
    elif variant == "gravity_down":
        for sl in (ACC, GRAV, LIN):
            p[..., sl] *= -1.0
    elif variant == "lefthanded":
        for sl in (ACC, GYR, MAG, GRAV, LIN):
            v = p[..., sl]
            p[..., sl] = v[..., [1, 0, 2]]
        p[..., GYR] *= -1.0
    elif variant == "axes_permuted":
        for sl in (ACC, GYR, MAG, GRAV, LIN):
            p[..., sl] = phone[..., sl][..., [1, 2, 0]]
    elif variant == "gyro_permuted":
        p[..., GYR] = phone[..., GYR][..., [1, 2, 0]]
    elif variant == "deg_per_s":
        p[..., GYR] *= 180.0 / np.pi
    elif variant == "no_gait":
        p[..., ACC] = np.nan
        p[..., LIN] = np.nan
    else:
        raise ValueError(f"unknown variant {variant!r}")
    return p


def score(w: Windows, filled: F64, rows: NDArray[np.bool_]) -> dict[str, float]:
    """Recall at IoU 0.5 and mean IoU over the gap frames of the selected windows."""
    sel = w.gap & rows[:, None]
    f = filled[sel]
    tl = np.stack([f[:, 0] - f[:, 2] / 2, f[:, 1] - f[:, 3] / 2, f[:, 2], f[:, 3]], -1)
    a, b = tlwh_to_xyxy(tl), tlwh_to_xyxy(w.truth[sel])
    lt = np.maximum(a[:, :2], b[:, :2])
    rb = np.minimum(a[:, 2:], b[:, 2:])
    inter = np.prod(np.clip(rb - lt, 0, None), axis=1)
    union = np.prod(a[:, 2:] - a[:, :2], 1) + np.prod(b[:, 2:] - b[:, :2], 1) - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.nan_to_num(inter / union, nan=0.0)
    return {"iou_sum": float(iou.sum()), "hit": int((iou >= 0.5).sum()), "n": int(sel.sum())}


def _add(acc: dict, key: str, s: dict) -> None:
    cur = acc.setdefault(key, {"iou_sum": 0.0, "hit": 0, "n": 0})
    for k in cur:
        cur[k] += s[k]


def main(argv: list[str] | None = None) -> int:
    from trackfuse.fill.classic import KalmanInfiller, LinearInfiller
    from trackfuse.fill.pdr import BRIDGE, PhoneBridgeInfiller

    ap = argparse.ArgumentParser(prog="python -m benchmarks.bridge_eval", description=__doc__)
    ap.add_argument("roots", nargs="*", default=list(DEFAULT_ROOTS), help="corpus split folders")
    ap.add_argument("--min-gap", type=int, default=10, help="shortest gap scored, frames")
    ap.add_argument("--context", type=int, default=30, help="frames each side of a gap")
    ap.add_argument("--robust", action="store_true", help="also the phone-convention variants")
    ap.add_argument(
        "--seen",
        choices=("gt", "det"),
        default="gt",
        help="boxes of the seen frames: gt, or the matched detections (their noise)",
    )
    ap.add_argument(
        "--tails", action="store_true", help="also the gaps as trailing spans (extrapolation)"
    )
    ap.add_argument("--json", type=Path, default=None, help="write the table as JSON here")
    args = ap.parse_args(argv)

    table: dict[str, dict] = {}
    for root in args.roots:
        for folder in sorted(p for p in Path(root).iterdir() if (p / "seqinfo.ini").is_file()):
            preset = folder.name.split("-")[0]
            seq = Sequence.open(folder)
            w = scene_windows(seq, args.min_gap, args.context, args.seen)
            if w is None:
                continue
            fillers: dict[str, Infiller] = {
                "linear": LinearInfiller(max_gap_s=1e3),
                "kalman": KalmanInfiller(max_gap_s=1e3),
                "pdr": PhoneBridgeInfiller(camera=seq.camera, max_gap_s=1e3),
                "pdr_nogait": PhoneBridgeInfiller(
                    camera=seq.camera, max_gap_s=1e3, gait_speed=False
                ),
            }
            acc = table.setdefault(preset, {})
            everyone = np.ones(w.batch.shape[0], bool)
            for name, filler in fillers.items():
                if isinstance(filler, PhoneBridgeInfiller):
                    lay, _, method = filler.fill_with_methods(w.batch)
                    sel = w.gap & w.has_phone[:, None]
                    _add(
                        acc,
                        f"{name}:phone_share",
                        {
                            "iou_sum": 0.0,
                            "hit": int((method[sel] == BRIDGE).sum()),
                            "n": int(sel.sum()),
                        },
                    )
                else:
                    lay = filler.fill(w.batch).layouts
                _add(acc, f"{name}:all", score(w, lay, everyone))
                _add(acc, f"{name}:phone", score(w, lay, w.has_phone))
            if args.robust and w.has_phone.any():
                pdr = fillers["pdr"]
                for v in VARIANTS:
                    b = w.batch
                    vb = InfillBatch(
                        b.layouts,
                        b.mask,
                        b.times,
                        b.valid,
                        transform_phone(b.phone, v),
                        b.image_size,
                    )
                    lay, _, method = pdr.fill_with_methods(vb)
                    _add(acc, f"pdr[{v}]:phone", score(w, lay, w.has_phone))
                    sel = w.gap & w.has_phone[:, None]
                    _add(
                        acc,
                        f"pdr[{v}]:phone_share",
                        {
                            "iou_sum": 0.0,
                            "hit": int((method[sel] == BRIDGE).sum()),
                            "n": int(sel.sum()),
                        },
                    )
            if args.tails:
                tw = tail_windows(w, 3.0)
                tail_fillers: dict[str, Infiller] = {
                    "linear_extrap": LinearInfiller(extrapolate=True, max_extrapolate_s=3.0),
                    "pdr": PhoneBridgeInfiller(camera=seq.camera, max_extrapolate_s=3.0),
                }
                for name, filler in tail_fillers.items():
                    lay = filler.fill(tw.batch).layouts
                    _add(acc, f"tail3s/{name}:all", score(tw, lay, everyone))
                    _add(acc, f"tail3s/{name}:phone", score(tw, lay, tw.has_phone))
                if args.robust and tw.has_phone.any():
                    for v in VARIANTS:
                        b = tw.batch
                        ph = transform_phone(b.phone, v)
                        vb = InfillBatch(b.layouts, b.mask, b.times, b.valid, ph, b.image_size)
                        lay = tail_fillers["pdr"].fill(vb).layouts
                        _add(acc, f"tail3s/pdr[{v}]:phone", score(tw, lay, tw.has_phone))
            seq.close()
    print(
        f"{'preset':8s} {'filler':24s} {'subset':6s} {'recall@0.5':>10s} {'mean IoU':>9s} {'boxes':>6s}"
    )
    out = {}
    for preset, acc in table.items():
        for key, s in acc.items():
            name, subset = key.split(":")
            if subset == "phone_share":
                continue
            n = max(s["n"], 1)
            share = acc.get(f"{name}:phone_share")
            extra = (
                f"  (phone-bridged {share['hit'] / max(share['n'], 1):.0%} of owners' boxes)"
                if share and subset == "phone"
                else ""
            )
            print(
                f"{preset:8s} {name:24s} {subset:6s} {s['hit'] / n:10.3f} {s['iou_sum'] / n:9.3f} {s['n']:6d}{extra}"
            )
            out[f"{preset}/{key}"] = {
                "recall": s["hit"] / n,
                "mean_iou": s["iou_sum"] / n,
                "n": s["n"],
            }
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
