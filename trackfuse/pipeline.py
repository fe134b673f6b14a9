"""The fusion pipeline: detector -> tracker (+ phone matcher) -> gap filler, online and offline.

    pipe = Pipeline(detector, Tracker(...), PhoneMatcher(...), infiller, config=PipelineConfig())
    for k, (frame, phones, t) in enumerate(stream, 1):
        result = pipe.step(frame, phones, t)   # FrameResult of frame k - lag (final)
    tracks = pipe.finish()                    # whole tracks, every gap filled

Online (`step`): every call advances the tracker one frame and returns the *final* boxes of the
frame `lag_frames` (L) frames back, plus the provisional boxes of the newest frame. During those
L frames a hidden span that ends (the track is seen again) is filled by the infiller; once a
frame leaves the lag window it is final and never changes. L = 0 gives no look-ahead: gaps are
never bridged backwards, only hidden tracks with a phone are extended.

Hidden tracks whose phone is still matched are extended with predicted boxes (source
`predicted`, state occluded or out_of_view): a window of the track's last `window_frames` frames
(observed boxes plus the phone's features) ends at the current frame, and the infiller fills its
hidden frames. All windows of a frame (the extensions and the gaps that closed) go to the
infiller in one batched call. A phone-conditioned diffusion infiller (`PredictorInfiller` with
samples > 1) gives a per-frame spread; an extension stops when

- the phone goes silent (no Wi-Fi reading for `phone_silence_s` and no IMU sample this frame),
- the spread's centre component exceeds `max_spread_frac` of the box height (the prediction
  no longer says where the person is), or
- it has run `max_extend_s` seconds, or the phone is matched to another, visible track.

A hidden track without a phone (or whose extension stopped) is not output online: ByteTrack's
convention (lost tracks are not reported), so a tracker's guess never counts as a detection.

Offline (`run(sequence)`): steps through a sequence folder, then `finish()` returns every
track with its interior gaps filled by the tracker's `finalize(infiller)` in one batched call
and its trailing hidden span replaced by the online phone extension; tracks that carry the
same phone one after the other are then joined into one id (the re-identification the online
matcher missed, e.g. after an occlusion longer than the tracker's buffer) and the gap between
them is filled (`PipelineConfig.stitch_by_phone`). A track that lies inside a hidden span of an
older track of the same phone (the older one was re-identified after it) goes into that span. Measured on the simulated campus test scene
(seed 2000000, camera + phones + linear): IDF1 0.555 -> 0.604, IDSW 14 -> 13; on the other
scenes and the derived MOT17 sequences tried it changed nothing or helped a little.

Windows longer than a learned model's length: `SpanWindowInfiller` cuts each hidden span out
of a long track with context around it, so a fixed-length model (LTrajDiff's 50 frames) fills
gaps of tracks of any length; spans the window cannot hold go to a fallback filler.

`track_sequence(seq_path, out_dir, ...)` is the one-call entry point for `trackfuse track`.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from trackfuse import boxes as bx
from trackfuse.channels import PHONE_CHANNELS
from trackfuse.fill.base import InfillBatch, Infiller, InfillResult
from trackfuse.stitch import MotionStitchConfig
from trackfuse.types import Detections, PhoneFrame, Source, State, Track

__all__ = [
    "FrameResult",
    "Pipeline",
    "PipelineConfig",
    "SpanWindowInfiller",
    "load_infiller",
    "track_sequence",
]

F64 = NDArray[np.float64]
N_PHONE = len(PHONE_CHANNELS)


# ----------------------------------------------------------------------------- config
def _bounded(default: float, lo: float, hi: float) -> Any:  # noqa: ANN401
    return field(default=default, metadata={"min": lo, "max": hi})


@dataclass(frozen=True, kw_only=True)
class PipelineConfig:
    """Pipeline settings (checked on construction).

    Attributes:
        lag_frames: L, frames a result waits before it is final. More lag bridges longer gaps
            online (a gap of up to L frames is filled once the track is seen again) at the price
            of L frames of latency. 0: no look-ahead.
        window_frames: frames of history (observed boxes + phone) in each infiller window;
            at most the learned model's length (LTrajDiff: 50 = 5 s at 10 Hz).
        extend_hidden: extend hidden tracks whose phone is matched with predicted boxes.
        max_extend_s: longest extension, seconds. Longer keeps people through longer
            occlusions, with boxes that drift further.
        max_spread_frac: an extension stops when the predicted centre's spread (the larger of
            the x and y standard deviations, pixels) exceeds this fraction of the box height.
            Lower drops uncertain boxes sooner (fewer false positives, fewer recovered frames).
        phone_silence_s: a phone with no Wi-Fi reading for this long and no IMU sample in the
            frame is silent; its track's extension stops.
        extension_stride: frames an extension predicts per infiller call (the current frame
            and stride - 1 ahead, used as the next frames arrive). 1 predicts every frame from
            the newest phone reading; larger costs stride times fewer calls of a learned model
            (the predictor's cost per call dominates the pipeline's), with boxes that use
            phone readings up to stride - 1 frames old.
        stitch_by_phone: offline (`finish`), join tracks that carry the same phone and follow
            each other in time (the second starts after the first ends, within
            `stitch_max_gap_s`) into one id, and fill the gap between them with the infiller:
            the re-identification the online matcher missed. Off: ids as the tracker gave them.
            A later track that lies wholly inside a hidden span of the first (the first track
            was re-identified after it) is put into that span the same way (on the nine
            simulated campus test scenes, seeds 2000000-8: 132 -> 130 identity switches).
            A wrong phone match joins two people; the phone matcher's gates make that rare.
        offline_phones: offline (`finish`), re-decide each track's phone from its whole
            observed life (`trackfuse.association.offline`: whole-track evidence, one phone
            per person at a time, greedy by evidence) before stitching, with the matcher's
            camera and frame rate (only for a `PhoneMatcher`; other identity hooks keep
            their labels); the online matcher's
            labels stay in the per-frame results. Off: the online matcher's last label. On the
            nine simulated campus test scenes (seeds 2000000-8, camera + phones + linear):
            130 -> 125 identity switches, IDF1 0.599 -> 0.609, phone IDP 0.683 -> 0.706, MOTA
            0.695 -> 0.675 (more gaps are joined and filled, and a fill between two correct
            ends is still a straight line: wrong boxes in long gaps count as false positives).
        stitch_max_gap_s: longest gap (seconds) stitching bridges (the filler fills only what
            its own max_gap_s allows; a longer gap joins the ids and stays empty).
        stitch_by_motion: offline (`finish`, after the phone stitching), join fragments of
            one person by motion alone (`trackfuse.stitch.motion_links`: the next track
            starts where the first, continued at its speed, would be; one assignment over all
            ends and starts; never two different phones), and fill the gaps between them
            (tracks without a phone only up to `motion_stitch.fill_max_gap_s`). Off: the
            ByteTrack-style output, one id per tracker track. Measured (camera + phones +
            PDR, off -> on): nine simulated campus test scenes IDSW 111 -> 97, HOTA 0.600 ->
            0.609; MOT17-derived (7 real sequences) HOTA 0.460 -> 0.493, IDSW 633 -> 624;
            camera only: campus IDSW 170 -> 119, HOTA 0.435 -> 0.494; MOT15 FRCNN (real
            detections, 11 sequences) HOTA 0.389 -> 0.388, IDSW 364 -> 348 (README).
        motion_stitch: the gates of motion stitching (`trackfuse.stitch.MotionStitchConfig`).
        detector_errors: "skip" (a detector exception on one frame gives an empty frame and a
            warning; `Pipeline.detector_failures` counts them) or "raise".
    """

    lag_frames: int = _bounded(10, 0, 10_000)
    window_frames: int = _bounded(50, 2, 1000)
    extend_hidden: bool = True
    max_extend_s: float = _bounded(5.0, 0.0, 3600.0)
    max_spread_frac: float = _bounded(0.5, 0.0, 100.0)
    phone_silence_s: float = _bounded(2.0, 0.0, 3600.0)
    extension_stride: int = _bounded(5, 1, 1000)
    stitch_by_phone: bool = True
    offline_phones: bool = True
    stitch_max_gap_s: float = _bounded(30.0, 0.0, 3600.0)
    stitch_by_motion: bool = True
    motion_stitch: MotionStitchConfig = field(default_factory=MotionStitchConfig)
    detector_errors: str = "skip"

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if "min" not in f.metadata:
                continue
            v = getattr(self, f.name)
            if isinstance(v, bool) or not np.isfinite(v):
                raise ValueError(f"PipelineConfig.{f.name} must be a finite number, got {v!r}")
            if not f.metadata["min"] <= v <= f.metadata["max"]:
                raise ValueError(
                    f"PipelineConfig.{f.name}={v} outside [{f.metadata['min']}, "
                    f"{f.metadata['max']}]"
                )
        for name in ("lag_frames", "window_frames", "extension_stride"):
            if int(getattr(self, name)) != getattr(self, name):
                raise ValueError(f"PipelineConfig.{name} must be an integer")
        if self.detector_errors not in ("skip", "raise"):
            raise ValueError(
                f"PipelineConfig.detector_errors must be 'skip' or 'raise', "
                f"got {self.detector_errors!r}"
            )


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class FrameResult:
    """Boxes of one frame.

    Attributes:
        frame: frame number (1-based); t: seconds.
        ids: (K,) track ids. layouts: (K, 5) [cx, cy, w, h, depth] (px, px, px, px, m).
        states: (K,) `State` codes. sources: (K,) `Source` codes. scores: (K,).
        phone_ids: (K,) object, '' where none. spread: (K, 5) standard deviation of predicted
            layouts (0 where detected, NaN where the filler gives none).
        final: True when this frame will not change any more (it left the lag window).
        latest: for a lagged result, the provisional boxes of the newest frame (None when
            lag is 0, where the result is itself the newest frame).
    """

    frame: int
    t: float
    ids: NDArray[np.int64]
    layouts: F64
    states: NDArray[np.int8]
    sources: NDArray[np.int8]
    scores: F64
    phone_ids: NDArray[np.object_]
    spread: F64
    final: bool = True
    latest: FrameResult | None = None

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def boxes(self) -> F64:
        """(K, 4) xyxy pixels."""
        return bx.layout_to_xyxy(self.layouts)

    @classmethod
    def empty(cls, frame: int, t: float, *, final: bool = True) -> FrameResult:
        return cls(
            frame, t, np.zeros(0, np.int64), np.zeros((0, 5)), np.zeros(0, np.int8),
            np.zeros(0, np.int8), np.zeros(0), np.zeros(0, object), np.zeros((0, 5)), final,
        )  # fmt: skip


@dataclass
class _Row:
    layout: F64
    state: int
    source: int
    score: float
    phone: str
    spread: F64
    emit: bool


@dataclass
class _FrameRec:
    frame: int
    t: float
    rows: dict[int, _Row]
    phones: PhoneFrame | None


@dataclass
class _History:
    """One track's last `window_frames` frames (frame number, time, layout, observed)."""

    frames: deque
    times: deque
    layouts: deque
    observed: deque
    last_obs_frame: int = 0
    last_obs_t: float = -np.inf
    last_score: float = float("nan")
    phone: str = ""
    hidden_since_t: float | None = None
    extending: bool = True
    ahead: dict = field(default_factory=dict)  # frame -> (layout, spread) predicted ahead


# ----------------------------------------------------------------------------- windows
class SpanWindowInfiller(Infiller):
    """Fit a fixed-length filler to hidden spans of tracks of any length.

    Each hidden span of each (B, T) window is cut out with up to `length` frames around it
    (context split evenly before and after, more on one side when the other runs out), all cut
    windows go to `inner` in one call, and the filled frames are written back. Spans longer
    than `length - 2` frames (no room for an observation on both sides) and windows `inner`
    leaves NaN go to `fallback` (None: left NaN).

    Args:
        inner: the fixed-length filler (e.g. `PredictorInfiller`, length = its model's T).
        length: its window length, frames.
        fallback: the filler for what `inner` cannot fill.
        max_span: the longest span, frames, that goes to `inner` (default and at most
            `length - 2`); longer ones go to `fallback`. Lower leaves more to the fallback.
        base_from_fallback: when `inner` has `fill_with_base` (a PDR-base
            `PredictorInfiller`), the fallback fills the whole rows first and each cut
            window gets its part of that fill as the base (which then also serves the
            frames left to the fallback, so it runs once).
    """

    def __init__(
        self,
        inner: Infiller,
        length: int,
        fallback: Infiller | None = None,
        max_span: int | None = None,
        base_from_fallback: bool = True,
    ) -> None:
        if length < 3:
            raise ValueError(f"SpanWindowInfiller.length must be >= 3, got {length}")
        self.inner, self.length, self.fallback = inner, int(length), fallback
        self.max_span = self.length - 2 if max_span is None else min(int(max_span), self.length - 2)
        self.base_from_fallback = bool(base_from_fallback)
        self.name = getattr(inner, "name", "infiller")

    def fill(self, batch: InfillBatch) -> InfillResult:
        b, t = batch.shape
        seen = batch.mask & batch.valid
        out = np.where(seen[..., None], batch.layouts, np.nan)
        spread = np.where(seen[..., None], 0.0, np.full((b, t, 5), np.nan))
        # the fallback's fill of the whole rows, first, where the inner filler takes a base
        # (`fill_with_base`: a PDR-base checkpoint refines the dead reckoning of the whole
        # track instead of redoing it from the few seen frames of its window)
        fb = None
        if (
            self.fallback is not None
            and self.base_from_fallback
            and hasattr(self.inner, "fill_with_base")
        ):
            fb = self.fallback.fill(batch)

        def inner(sub: InfillBatch, base: np.ndarray | None) -> InfillResult:
            if base is None:
                return self.inner.fill(sub)
            return self.inner.fill_with_base(sub, base)  # type: ignore[attr-defined]

        if t <= self.length and self.max_span >= self.length - 2:
            res = inner(batch, None if fb is None else np.asarray(fb.layouts, np.float64))
            out, spread = self._merge(res, batch, out, spread, slice(None))
            return self._fallback(batch, out, self._base_spread(batch, out, spread, fb), fb)
        cuts: list[tuple[int, int, int, int, int]] = []  # (row, lo, hi, span_lo, span_hi)
        for i in range(b):
            v = np.flatnonzero(batch.valid[i])
            if len(v) == 0:
                continue
            n = v[-1] + 1
            hid = ~seen[i, :n]
            edges = np.flatnonzero(np.diff(np.r_[0, hid.astype(np.int8), 0]))
            for s0, s1 in zip(edges[::2], edges[1::2]):
                span = s1 - s0
                if span > self.max_span:
                    continue
                room = self.length - span
                before = min(room // 2, s0)
                after = min(room - before, n - s1)
                before = min(room - after, s0)
                cuts.append((i, s0 - before, s1 + after, s0, s1))
        if cuts:
            tl = self.length
            k = len(cuts)
            lay = np.full((k, tl, 5), np.nan)
            base = None if fb is None else np.full((k, tl, 5), np.nan)
            mask = np.zeros((k, tl), bool)
            valid = np.zeros((k, tl), bool)
            times = np.zeros((k, tl))
            phone = None if batch.phone is None else np.full((k, tl, batch.phone.shape[2]), np.nan)
            for j, (i, lo, hi, _, _) in enumerate(cuts):
                m = hi - lo
                lay[j, :m] = batch.layouts[i, lo:hi]
                if base is not None:
                    base[j, :m] = fb.layouts[i, lo:hi]  # type: ignore[union-attr]
                mask[j, :m] = seen[i, lo:hi]
                valid[j, :m] = True
                times[j, :m] = batch.times[i, lo:hi]
                times[j, m:] = batch.times[i, hi - 1]
                if phone is not None:
                    phone[j, :m] = batch.phone[i, lo:hi]
            res = inner(InfillBatch(lay, mask, times, valid, phone, batch.image_size), base)
            r_lay = np.asarray(res.layouts, np.float64)
            r_sp = None if res.spread is None else np.asarray(res.spread, np.float64)
            for j, (i, lo, _, s0, s1) in enumerate(cuts):
                out[i, s0:s1] = r_lay[j, s0 - lo : s1 - lo]
                if r_sp is not None:
                    spread[i, s0:s1] = r_sp[j, s0 - lo : s1 - lo]
        return self._fallback(batch, out, self._base_spread(batch, out, spread, fb), fb)

    @staticmethod
    def _base_spread(batch: InfillBatch, out: F64, spread: F64, fb: InfillResult | None) -> F64:
        """Spread of the frames a base-taking inner filler filled: sqrt(samples' spread² +
        base spread²), the base's alone where the inner gave none (one sample). The model
        refines the dead reckoning and is about as accurate as it (shipped checkpoint, test
        windows: MSE-T 691 against PDR's 690 px²), so the base's uncertainty still applies;
        the samples' own spread is far narrower than their error. In the tracker (shipped
        checkpoint, 3 simulated campus test scenes, predicted boxes within 5 frames of a
        detection matched to ground truth at IoU 0.3), median |cx error| / cx spread went
        from 74 with the samples' spread alone to 0.63 (a calibrated Gaussian gives 0.67);
        PDR's own frames 0.29, on the safe side by design (`trackfuse.fill.pdr`)."""
        if fb is None or fb.spread is None:
            return spread
        fbs = np.asarray(fb.spread, np.float64)
        filled = batch.valid & ~batch.mask & np.isfinite(out[..., :4]).all(axis=2)
        use = filled[..., None] & np.isfinite(fbs)
        comb = np.sqrt(np.where(np.isfinite(spread), spread, 0.0) ** 2 + fbs**2)
        return np.where(use, comb, spread)

    @staticmethod
    def _merge(
        res: InfillResult, batch: InfillBatch, out: F64, spread: F64, sel: slice
    ) -> tuple[F64, F64]:
        lay = np.asarray(res.layouts, np.float64)
        hidden = (~batch.mask & batch.valid)[..., None]
        out = np.where(hidden, lay, out)
        if res.spread is not None:
            spread = np.where(hidden, np.asarray(res.spread, np.float64), spread)
        return out, spread

    def _fallback(
        self, batch: InfillBatch, out: F64, spread: F64, res: InfillResult | None = None
    ) -> InfillResult:
        todo = batch.valid & ~batch.mask & ~np.isfinite(out[..., :4]).all(axis=2)
        if self.fallback is not None and todo.any():
            res = res if res is not None else self.fallback.fill(batch)
            fb = np.asarray(res.layouts, np.float64)
            out = np.where(todo[..., None], fb, out)
            if res.spread is not None:
                spread = np.where(todo[..., None], np.asarray(res.spread, np.float64), spread)
        return InfillResult(out, spread)


def load_infiller(
    spec: str | None,
    *,
    max_gap_s: float = 1.0,
    samples: int = 4,
    seed: int = 0,
    checkpoint: str | Path | None = None,
    threads: int = 1,
    camera: Any = None,  # noqa: ANN401
    model_max_span_s: float | None = 1.0,
    steps: int | None = None,
) -> Infiller | None:
    """An infiller from its spec: none | linear | kalman | pdr | ltrajdiff | a checkpoint path.

    pdr (`trackfuse.fill.pdr.PhoneBridgeInfiller`: phone dead reckoning on the ground plane)
    needs `camera` (a `CameraModel` with height_m, e.g. the sequence's camera.json); without
    one it fills linearly. Learned checkpoints whose residual base is the PDR fill get the
    same camera (without one they use their internal base, with a warning).

    Learned fillers (ltrajdiff = the shipped weights in predictor/weights/, or a checkpoint
    file) are wrapped in `SpanWindowInfiller` with a fallback for gaps longer than the
    model's window, up to `max_gap_s` (pdr with a camera, else linear), and sample `samples`
    times for the spread. The model fills hidden spans of up to `model_max_span_s` seconds
    (None: all that fit its window with a seen frame each side), the fallback the longer
    ones; a PDR-base checkpoint refines the fallback's fill of the whole track
    (`SpanWindowInfiller.base_from_fallback`). Measured with the shipped checkpoint in the
    pipeline (6 simulated campus val scenes, `--split val`; HOTA / MOTA / long-gap recall):
    spans up to 4.8 s 0.605 / 0.799 / 0.458, up to 2 s 0.606 / 0.804 / 0.465, up to 1 s
    0.606 / 0.805 / 0.466, PDR alone 0.606 / 0.805 / 0.468: over longer spans the 5-s
    window sees fewer seen frames than PDR over the whole track does, and the network adds
    nothing the dead reckoning has not already got. Diffusion checkpoints sample with DDIM
    `steps` steps (None: 2 for checkpoints that predict y_0, as the shipped one does, 5 for
    noise-predicting ones). Measured with the shipped checkpoint, 4 samples, random masks
    (MSE-T px² / IoU-D, val then test windows of runs/corpus; ms per 32 windows on one
    thread): DDIM 5 377 / 0.919 and 704 / 0.922, 237-243 ms; DDIM 2 387 / 0.921 and 681 /
    0.924, 125 ms; DDIM 1 385 / 0.923 and 692 / 0.924, 84-101 ms: level within the 2 % the
    step counts scatter by, and in the pipeline the same HOTA / IDF1 / IDSW on the demo scene
    and the nine campus test scenes at 117 instead of 81 frames/s (demo, `--no-video`).
    Two steps, not one, keep a refinement step (one DDIM step is a single y_0 regression from
    noise). The samples' spread is narrower than the error at any step count (val: mean
    |error| of cx 4.4 px against a spread of 0.4-0.7 px), which is why a PDR-base model's
    frames also carry the base's spread (`SpanWindowInfiller._base_spread`). They run on
    `threads` torch threads (default 1: the pipeline's batches are a few windows per frame,
    where more threads only add synchronisation; measured on 2 busy cores, one call of 2
    windows x 4 samples took 27 ms on 1 thread and 2.6-5 s on 2).

    Raises:
        FileNotFoundError: the checkpoint (or the shipped weights) is absent.
        ValueError: an unknown spec or a corrupt checkpoint (its loader's message).
    """
    from trackfuse.fill.classic import LinearInfiller, make_infiller

    name = "none" if spec is None else str(spec).strip()
    if name.lower() in ("none", "linear", "kalman", "pdr"):
        return make_infiller(name, max_gap_s=max_gap_s, camera=camera)
    if name.lower() == "ltrajdiff":
        from trackfuse.predictor.checkpoint import DEFAULT_WEIGHTS

        path = Path(checkpoint) if checkpoint is not None else DEFAULT_WEIGHTS
    else:
        path = Path(name)
        if not path.suffix and not path.exists():
            raise ValueError(
                f"unknown infiller {spec!r}; expected none, linear, kalman, pdr, ltrajdiff or "
                "a checkpoint file"
            )
    if not path.is_file():
        raise FileNotFoundError(f"{path}: predictor checkpoint not found")
    from trackfuse.predictor.checkpoint import load_checkpoint
    from trackfuse.predictor.infiller import LTrajDiffInfiller, PredictorInfiller

    if steps is not None and int(steps) < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")

    cls = LTrajDiffInfiller if name.lower() == "ltrajdiff" else PredictorInfiller
    try:
        ckpt = load_checkpoint(path)
        y0 = getattr(ckpt.config, "prediction_type", "sample") == "sample"
        n_steps = int(steps) if steps is not None else (2 if y0 else 5)
        inner = cls(ckpt, samples=samples, seed=seed, threads=threads, camera=camera,
                    steps=n_steps)  # fmt: skip
    except (RuntimeError, EOFError, OSError, KeyError) as exc:  # torch's unpickling errors
        raise ValueError(f"{path}: not a readable predictor checkpoint ({exc})") from exc
    length = int(inner.cfg.length)
    max_span = (
        None
        if model_max_span_s is None
        else max(1, int(round(model_max_span_s * inner.ckpt.window.frame_rate_hz)))
    )
    # spans longer than the model's window: phone dead reckoning where there is a camera
    # (it is linear itself without a phone), else linear
    fallback = (
        make_infiller("pdr", max_gap_s=max_gap_s, camera=camera)
        if camera is not None
        else LinearInfiller(max_gap_s=max_gap_s)
    )
    return SpanWindowInfiller(inner, length, fallback, max_span=max_span)


# ----------------------------------------------------------------------------- pipeline
class Pipeline:
    """Detector + tracker + phone matcher + gap filler, one frame at a time.

    Args:
        detector: object with `detect(frame, frame_index) -> Detections` (trackfuse.detectors),
            or None when `step` is always given Detections.
        tracker: a `trackfuse.tracker.Tracker` (fresh: no frames yet).
        matcher: the phone matcher (`trackfuse.association.matcher.PhoneMatcher`, any
            `IdentityHook`), installed as the tracker's identity hook; None: no phones used.
        infiller: the gap filler (`trackfuse.fill.base.Infiller`), None: no filling/extension.
        config: `PipelineConfig`.
    """

    def __init__(
        self,
        detector: Any = None,  # noqa: ANN401
        tracker: Any = None,  # noqa: ANN401
        matcher: Any = None,  # noqa: ANN401
        infiller: Infiller | None = None,
        *,
        config: PipelineConfig | None = None,
    ) -> None:
        from trackfuse.tracker import Tracker

        if tracker is None:
            tracker = Tracker()
        if not isinstance(tracker, Tracker):
            raise TypeError(f"tracker must be a trackfuse.tracker.Tracker, got {type(tracker)}")
        if tracker.frame != 0:
            raise ValueError("the tracker has already seen frames; give the pipeline a fresh one")
        if matcher is not None:
            if tracker.identity_hook is not None and tracker.identity_hook is not matcher:
                raise ValueError("the tracker already holds another identity hook")
            tracker.identity_hook = matcher
        if infiller is not None and not isinstance(infiller, Infiller):
            raise TypeError(
                f"infiller must be a trackfuse.fill.base.Infiller, got {type(infiller)}"
            )
        self.detector, self.tracker, self.matcher, self.infiller = (
            detector, tracker, matcher, infiller,
        )  # fmt: skip
        self.config = config if config is not None else PipelineConfig()
        self.frame = 0
        self.detector_failures = 0
        self.fill_calls = 0  # batched infiller calls (one per frame at most)
        self.motion_links = 0  # fragments joined by `_stitch_motion` (finish)
        self._pending: deque[_FrameRec] = deque()
        self._hist: dict[int, _History] = {}
        self._phone_ring: deque[tuple[int, PhoneFrame | None]] = deque(
            maxlen=int(self.config.window_frames)
        )
        self._last_wifi_t: dict[str, float] = {}
        # Online extension rows of every frame (for `finish`): track id -> {frame: _Row}
        self._extended: dict[int, dict[int, _Row]] = {}
        self._times: list[float] = []  # every frame's time (for the offline stitching)
        self._phone_frames: list[PhoneFrame | None] = []  # for stitching / offline phones
        # A streaming tracker (keep_history False) keeps no whole-run state here either.
        self._keep = bool(tracker.config.keep_history)

    # -- the per-frame step ---------------------------------------------------------------
    def step(
        self,
        frame_or_detections: Detections | NDArray[np.uint8] | None,
        phone_readings: PhoneFrame | None = None,
        t: float | None = None,
    ) -> FrameResult:
        """Advance one frame; return the final result of frame `frame - lag_frames`.

        Args:
            frame_or_detections: this frame's Detections, or its image (BGR uint8, H x W x 3)
                for the detector, or None (a detector that needs no image, e.g. a file).
            phone_readings: this frame's PhoneFrame (trackfuse.io.phones resamples logs onto
                frame times), or None when no phone reported.
            t: seconds (camera clock, non-decreasing); None: (frame - 1) / frame_rate.

        Returns:
            FrameResult of the frame L frames back (`final` True), with `.latest` the
            provisional boxes of this frame; before L frames have passed, an empty
            non-final result for frame 0.
        """
        k = self.frame + 1
        dets = self._detect(frame_or_detections, k)
        if phone_readings is not None and not isinstance(phone_readings, PhoneFrame):
            raise TypeError(
                f"phone_readings must be a PhoneFrame or None, got {type(phone_readings)}"
            )
        ft = self.tracker.update(dets, phone_readings, t)
        self.frame = k
        tk = float(ft.t)
        if self._keep:
            self._times.append(tk)
            if self.config.stitch_by_phone or self.config.offline_phones:
                self._phone_frames.append(phone_readings)
        self._note_phones(phone_readings, tk)
        self._phone_ring.append((k, phone_readings))
        rec = _FrameRec(k, tk, {}, phone_readings)
        windows: list[tuple[str, int, Any]] = []  # (kind, track id, payload)
        seen_now: set[int] = set()
        for i in range(len(ft)):
            tid = int(ft.ids[i])
            seen_now.add(tid)
            h = self._hist.get(tid)
            if h is None:
                h = self._hist[tid] = self._new_history()
            st = int(ft.states[i])
            lay = ft.layouts[i].copy()
            obs = st == State.OBSERVED
            h.phone = str(ft.phone_ids[i] or "")
            self._push(h, k, tk, lay, obs)
            if obs:
                gap = k - h.last_obs_frame - 1 if h.last_obs_frame else 0
                if gap > 0 and self.infiller is not None and self.config.lag_frames > 0:
                    windows.append(("gap", tid, gap))
                h.last_obs_frame, h.last_obs_t = k, tk
                h.last_score = float(ft.scores[i])
                h.hidden_since_t, h.extending = None, True
                h.ahead.clear()
                rec.rows[tid] = _Row(lay, st, int(Source.DETECTED), float(ft.scores[i]),
                                     h.phone, np.zeros(5), True)  # fmt: skip
            else:
                if h.hidden_since_t is None:
                    h.hidden_since_t = tk
                rec.rows[tid] = _Row(lay, st, int(Source.KALMAN), float(ft.scores[i]),
                                     h.phone, np.full(5, np.nan), False)  # fmt: skip
                if self._may_extend(h, tk) and not self._use_ahead(h, tid, rec, k):
                    windows.append(("ext", tid, None))
        # Tracks the tracker dropped (lost past its buffer) but whose phone is still held.
        if self.config.extend_hidden and self.infiller is not None:
            held = self._held_phones()
            for tid, h in list(self._hist.items()):
                if tid in seen_now:
                    continue
                if h.phone and h.extending and held.get(h.phone) == tid and self._may_extend(h, tk):
                    self._push(h, k, tk, np.full(5, np.nan), False)
                    st = int(State.OCCLUDED)
                    rec.rows[tid] = _Row(np.full(5, np.nan), st, int(Source.KALMAN), h.last_score,
                                         h.phone, np.full(5, np.nan), False)  # fmt: skip
                    if not self._use_ahead(h, tid, rec, k):
                        windows.append(("ext", tid, None))
                elif k - h.last_obs_frame > self.config.window_frames:
                    del self._hist[tid]
        self._pending.append(rec)
        if windows:
            self._fill_windows(windows, k)
        return self._emit()

    def finish(self) -> list[Track]:
        """Whole tracks: the tracker's `finalize(infiller)` (interior gaps, one batched call)
        plus the phone extensions past each track's last observation. The pipeline can keep
        running afterwards.

        Raises:
            RuntimeError: the tracker streams (`TrackerConfig.keep_history` False): there are
                no whole tracks, only the per-frame results of `step`.
        """
        tracks = self.tracker.finalize(self.infiller)
        by_id = {t.id: t for t in tracks}
        out = []
        for tid in sorted(set(by_id) | set(self._extended)):
            ext = self._extended.get(tid, {})
            base = by_id.get(tid)
            if base is None:
                continue  # never confirmed with an observation
            have = set(base.frames.tolist())
            extra = sorted(f for f in ext if f not in have)
            if not extra:
                out.append(base)
                continue
            rows = [ext[f] for f in extra]
            sp_base = _spread_of(base)
            frames = np.r_[base.frames, extra]
            order = np.argsort(frames, kind="stable")
            out.append(
                Track(
                    tid,
                    frames[order],
                    np.r_[base.layouts, np.array([r.layout for r in rows])][order],
                    np.r_[base.scores, [r.score for r in rows]][order],
                    np.r_[base.states, [r.state for r in rows]].astype(np.int8)[order],
                    np.r_[base.sources, [r.source for r in rows]].astype(np.int8)[order],
                    phone_id=base.phone_id or (rows[-1].phone or None),
                    spread=np.r_[sp_base, np.array([r.spread for r in rows])][order],
                )
            )
        if (
            self.config.offline_phones
            and hasattr(self.matcher, "camera")  # a PhoneMatcher (not any identity hook)
            and self._phone_frames
        ):
            out = self._offline_phones(out)
        if self.config.stitch_by_phone:
            out = self._stitch(out)
        if self.config.stitch_by_motion:
            out = self._stitch_motion(out)
        return out

    def _offline_phones(self, tracks: list[Track]) -> list[Track]:
        """Re-decide every track's phone from its whole observed life
        (`trackfuse.association.offline`)."""
        from trackfuse.association import offline

        tables = offline.phone_tables(self._phone_frames, self._times)
        cfg = offline.OfflineConfig(matcher=self.matcher.config)  # the matcher's cost terms
        scores = offline.track_phone_scores(
            tracks, tables, self.matcher.camera, config=cfg, frame_rate=self.matcher.frame_rate
        )
        got = offline.assign_phones(tracks, scores, tables.ids, config=cfg)
        return [dataclasses.replace(t, phone_id=got.get(t.id)) for t in tracks]

    def _stitch(self, tracks: list[Track]) -> list[Track]:
        """Join time-disjoint tracks of the same phone; fill their gaps in one batched call."""
        times = np.asarray(self._times, np.float64)
        by_phone: dict[str, list[Track]] = {}
        for t in tracks:
            if t.phone_id and (t.states == State.OBSERVED).any():
                by_phone.setdefault(t.phone_id, []).append(t)
        result = {t.id: t for t in tracks}
        gone: set[int] = set()
        joined: set[int] = set()
        for group in by_phone.values():
            group.sort(key=lambda t: int(t.frames[0]))
            head = group[0]
            for nxt in group[1:]:
                seen = head.frames[head.states == State.OBSERVED]
                n_seen = nxt.frames[nxt.states == State.OBSERVED]
                start, last = int(nxt.frames[0]), int(n_seen[-1])
                before, after = seen[seen < start], seen[seen > last]
                max_gap = self.config.stitch_max_gap_s
                if (
                    len(before) == 0
                    or len(before) + len(after) < len(seen)  # head seen during nxt
                    or times[start - 1] - times[before[-1] - 1] > max_gap
                    or (len(after) and times[after[0] - 1] - times[last - 1] > max_gap)
                ):
                    head = nxt
                    continue
                # nxt follows head's last sighting, or lies in one of head's hidden spans
                # (head was re-identified after it): either way it goes into head's gap.
                end = int(before[-1])
                resume = int(after[0]) if len(after) else None
                head = _concat_tracks(head, nxt, end, resume, last)
                result[head.id] = head
                gone.add(nxt.id)
                joined.add(head.id)
        if not joined:
            return tracks
        out = [result[t.id] for t in tracks if t.id not in gone]
        if self.infiller is not None:
            todo = [t for t in out if t.id in joined]
            done = {t.id: t for t in self._fill_holes(todo, times)}
            out = [done.get(t.id, t) for t in out]
        return out

    def _stitch_motion(self, tracks: list[Track]) -> list[Track]:
        """Join fragments of one person by their motion (`trackfuse.stitch`); fill the gaps
        in one batched call."""
        from trackfuse.stitch import chains, motion_links, observed_span

        times = np.asarray(self._times, np.float64)
        links = motion_links(tracks, times, self.config.motion_stitch)
        if not links:
            return tracks
        result: dict[int, Track] = {}
        gone: set[int] = set()
        unfilled: dict[int, list[tuple[int, int]]] = {}  # id -> gaps (last, first) too long
        fill_max = self.config.motion_stitch.fill_max_gap_s
        for chain in chains(links, len(tracks)):
            head = tracks[chain[0]]
            for k in chain[1:]:
                nxt = tracks[k]
                first = observed_span(nxt)[0]
                nxt = _track_rows(nxt, nxt.frames >= first)
                last = observed_span(head)[1]
                if times[first - 1] - times[last - 1] > fill_max and not (
                    head.phone_id or nxt.phone_id
                ):
                    unfilled.setdefault(head.id, []).append((last, first))
                head = _concat_tracks(head, nxt, last)
                gone.add(nxt.id)
            result[head.id] = head
        self.motion_links += len(links)
        out = [result.get(t.id, t) for t in tracks if t.id not in gone]
        if self.infiller is not None:
            done = {t.id: t for t in self._fill_holes(list(result.values()), times)}
            for tid, gaps in unfilled.items():
                done[tid] = _without_frames(done[tid], gaps)
            out = [done.get(t.id, t) for t in out]
        return out

    def _fill_holes(self, tracks: list[Track], times: F64) -> list[Track]:
        """Fill the missing frames of stitched tracks with the infiller, all in one call."""
        spans = [np.arange(t.frames[0], t.frames[-1] + 1) for t in tracks]
        b, n_max = len(tracks), max(len(s) for s in spans)
        lay = np.full((b, n_max, 5), np.nan)
        mask = np.zeros((b, n_max), bool)
        valid = np.zeros((b, n_max), bool)
        tt = np.zeros((b, n_max))
        phone = np.full((b, n_max, N_PHONE), np.nan) if self._phone_frames else None
        for i, (tr, span) in enumerate(zip(tracks, spans)):
            n = len(span)
            pos = tr.frames - span[0]
            obs = tr.states == State.OBSERVED
            lay[i, pos[obs]] = tr.layouts[obs]
            mask[i, pos[obs]] = True
            valid[i, :n] = True
            tt[i, :n] = times[span - 1]
            tt[i, n:] = tt[i, n - 1]
            if phone is not None and tr.phone_id:
                for j, f in enumerate(span):
                    pf = self._phone_frames[f - 1] if f - 1 < len(self._phone_frames) else None
                    if pf is not None and tr.phone_id in set(pf.ids.tolist()):
                        phone[i, j] = pf.features()[pf.index_of(tr.phone_id)]
        batch = InfillBatch(lay, mask, tt, valid, phone, self.tracker.image_size)
        self.fill_calls += 1
        res = self.infiller.fill(batch)  # type: ignore[union-attr]
        filled_all = np.asarray(res.layouts, np.float64)
        sp_all = None if res.spread is None else np.asarray(res.spread, np.float64)
        return [
            self._with_holes(
                tr,
                span,
                filled_all[i, : len(span)],
                None if sp_all is None else sp_all[i, : len(span)],
            )  # fmt: skip
            for i, (tr, span) in enumerate(zip(tracks, spans))
        ]

    def _with_holes(
        self, track: Track, span: NDArray[np.int64], filled: F64, sp: F64 | None
    ) -> Track:
        """`track` plus the filled frames of `span` it lacked (source predicted)."""
        n = len(span)
        holes = np.ones(n, bool)
        holes[track.frames - span[0]] = False
        holes &= np.isfinite(filled[:, :4]).all(axis=1) & (filled[:, 2] > 0) & (filled[:, 3] > 0)
        if not holes.any():
            return track
        h = np.flatnonzero(holes)
        new_lay = filled[h].copy()
        depth_known = np.isfinite(track.layouts[:, 4])
        if not np.isfinite(new_lay[:, 4]).all() and depth_known.any():
            new_lay[:, 4] = np.where(
                np.isfinite(new_lay[:, 4]),
                new_lay[:, 4],
                np.interp(span[h], track.frames[depth_known], track.layouts[depth_known, 4]),
            )
        new_sp = sp[h] if sp is not None else np.full((len(h), 5), np.nan)
        frames = np.r_[track.frames, span[h]]
        order = np.argsort(frames, kind="stable")
        states = np.array([self._state_of(x) for x in new_lay], np.int8)
        last_score = track.scores[np.searchsorted(track.frames, span[h]) - 1]
        return Track(
            track.id,
            frames[order],
            np.r_[track.layouts, new_lay][order],
            np.r_[track.scores, last_score][order],
            np.r_[track.states, states].astype(np.int8)[order],
            np.r_[track.sources, np.full(len(h), Source.PREDICTED)].astype(np.int8)[order],
            phone_id=track.phone_id,
            spread=np.r_[_spread_of(track), new_sp][order],
        )

    def flush(self) -> list[FrameResult]:
        """Finalise and return the frames still waiting in the lag window (end of stream)."""
        out = []
        while self._pending:
            out.append(self._result(self._pending.popleft(), final=True))
        return out

    def run(
        self,
        sequence: Any,
        *,
        progress: bool = False,
        max_frames: int | None = None,  # noqa: ANN401
    ) -> list[Track]:
        """Track a whole sequence folder (a path or an open `trackfuse.io.datasets.Sequence`):
        detections from the detector (frames read only when it needs them), phones from
        phones/*.csv resampled onto the frame times; returns `finish()`'s tracks.

        A phone log that ends early gives NaN readings (silent phones) from then on; logs
        longer than the video are ignored past its last frame.
        """
        from tqdm import tqdm

        from trackfuse.io.datasets import Sequence

        seq = sequence if isinstance(sequence, Sequence) else Sequence.open(sequence)
        try:
            n = seq.num_frames if seq.has_frames else seq.info.seq_length
            if max_frames is not None:
                n = min(n, int(max_frames))
            times = seq.frame_times()[:n]
            series = seq.phone_series() if self.matcher is not None else None
            needs_image = self.detector is not None and not _is_file_detector(self.detector)
            if needs_image and not seq.has_frames:
                raise ValueError(f"{seq.path}: the detector needs frames (img1/ or a video)")
            for k in tqdm(range(1, n + 1), disable=not progress, leave=False, desc=seq.info.name):
                phones = series.frame(k - 1) if series is not None else None
                img = seq.read_frame(k) if needs_image else None
                self.step(img, phones, float(times[k - 1]))
            self.flush()
        finally:
            if seq is not sequence:
                seq.close()
        return self.finish()

    # -- helpers --------------------------------------------------------------------------
    def _detect(self, x: Any, k: int) -> Detections:  # noqa: ANN401
        if isinstance(x, Detections):
            return x
        if self.detector is None:
            raise ValueError(
                "step() got no Detections and the pipeline has no detector "
                f"(got {type(x).__name__})"
            )
        try:
            dets = self.detector.detect(x, k)
            if not isinstance(dets, Detections):
                raise TypeError(f"detector returned {type(dets).__name__}, not Detections")
            return dets
        except Exception as exc:
            if self.config.detector_errors == "raise":
                raise
            self.detector_failures += 1
            warnings.warn(
                f"frame {k}: detector failed ({type(exc).__name__}: {exc}); frame tracked "
                "without detections",
                RuntimeWarning,
                stacklevel=3,
            )
            return Detections.empty()

    def _new_history(self) -> _History:
        w = int(self.config.window_frames)
        return _History(deque(maxlen=w), deque(maxlen=w), deque(maxlen=w), deque(maxlen=w))

    @staticmethod
    def _push(h: _History, k: int, t: float, lay: F64, obs: bool) -> None:
        if h.frames and h.frames[-1] == k:
            return
        h.frames.append(k)
        h.times.append(t)
        h.layouts.append(lay if obs else np.full(5, np.nan))
        h.observed.append(obs)

    def _note_phones(self, pf: PhoneFrame | None, t: float) -> None:
        if pf is None:
            return
        fresh = np.isfinite(pf.ftm[:, 0]) | np.isfinite(pf.rssi)
        age = np.where(np.isfinite(pf.wifi_age), pf.wifi_age, 0.0)
        for pid, ok, a in zip(pf.ids.tolist(), fresh.tolist(), age.tolist()):
            if ok:
                self._last_wifi_t[pid] = max(self._last_wifi_t.get(pid, -np.inf), t - a)

    def _phone_silent(self, pid: str, t: float) -> bool:
        last = self._last_wifi_t.get(pid)
        wifi_silent = last is None or t - last > self.config.phone_silence_s
        pf = self._phone_ring[-1][1] if self._phone_ring else None
        imu_now = False
        if pf is not None and pid in set(pf.ids.tolist()):
            imu_now = bool(np.isfinite(pf.imu[pf.index_of(pid)]).any())
        return wifi_silent and not imu_now

    def _held_phones(self) -> dict[str, int]:
        """phone id -> the track that holds it: the matcher's current assignment, else the
        phone's last owner (a hidden person's phone stays with its track until another track
        takes it)."""
        m = self.matcher
        if m is None:
            return {}
        assignment = getattr(m, "assignment", None)
        out: dict[str, int] = {}
        last_owner = getattr(m, "last_owner", None)
        if callable(last_owner):
            for h in self._hist.values():
                if h.phone and h.phone not in out:
                    owner = last_owner(h.phone)
                    if owner is not None:
                        out[h.phone] = int(owner)
        if isinstance(assignment, dict):
            out.update({str(p): int(t) for t, p in assignment.items()})
        return out

    def _may_extend(self, h: _History, t: float) -> bool:
        cfg = self.config
        if not (cfg.extend_hidden and self.infiller is not None and h.phone and h.extending):
            return False
        if h.hidden_since_t is not None and t - h.hidden_since_t > cfg.max_extend_s:
            h.extending = False
            return False
        if self._phone_silent(h.phone, t):
            h.extending = False
            return False
        return True

    def _fill_windows(self, windows: list[tuple[str, int, Any]], k: int) -> None:
        """One batched infiller call for every extension and closed gap of frame k."""
        w = int(self.config.window_frames)
        b = len(windows)
        lay = np.full((b, w, 5), np.nan)
        mask = np.zeros((b, w), bool)
        valid = np.zeros((b, w), bool)
        times = np.zeros((b, w))
        frames = np.zeros((b, w), np.int64)
        want_phone = self.matcher is not None
        phone = np.full((b, w, N_PHONE), np.nan) if want_phone else None
        ring = {f: pf for f, pf in self._phone_ring}
        stride = int(self.config.extension_stride)
        ahead = min(stride - 1, w - 1)
        n_hist = np.zeros(b, np.int64)  # history frames in each window
        for i, (kind, tid, _) in enumerate(windows):
            h = self._hist[tid]
            n = len(h.frames)
            skip = max(0, n + ahead - w) if kind == "ext" else 0
            m = n - skip
            n_hist[i] = m
            lay[i, :m] = np.array(h.layouts)[skip:]
            mask[i, :m] = np.array(h.observed)[skip:]
            valid[i, :m] = True
            times[i, :m] = np.array(h.times)[skip:]
            times[i, m:] = h.times[-1]
            frames[i, :m] = np.array(h.frames)[skip:]
            if kind == "ext" and ahead:
                # hidden frames ahead, at the track's frame interval
                dt = float(np.median(np.diff(h.times))) if n > 1 else 1.0 / self.tracker.frame_rate
                dt = dt if dt > 0 else 1.0 / self.tracker.frame_rate
                valid[i, m : m + ahead] = True
                times[i, m : m + ahead] = h.times[-1] + dt * np.arange(1, ahead + 1)
                times[i, m + ahead :] = times[i, m + ahead - 1]
                frames[i, m : m + ahead] = k + np.arange(1, ahead + 1)
            if phone is not None and h.phone:
                for j, f in enumerate(list(h.frames)[skip:]):
                    pf = ring.get(f)
                    if pf is not None and h.phone in set(pf.ids.tolist()):
                        phone[i, j] = pf.features()[pf.index_of(h.phone)]
        usable = mask.any(axis=1)
        if not usable.any():
            return
        image_size = self.tracker.image_size
        batch = InfillBatch(lay, mask, times, valid, phone, image_size)
        self.fill_calls += 1
        res = self.infiller.fill(batch)  # type: ignore[union-attr]
        out = np.asarray(res.layouts, np.float64)
        spread = None if res.spread is None else np.asarray(res.spread, np.float64)
        pending = {r.frame: r for r in self._pending}
        oldest_open = k - int(self.config.lag_frames)
        for i, (kind, tid, _) in enumerate(windows):
            h = self._hist[tid]
            m = int(n_hist[i])
            if kind == "ext":
                cols = [m - 1]
                for j in range(m, m + ahead):
                    sp = spread[i, j] if spread is not None else np.full(5, np.nan)
                    h.ahead[int(frames[i, j])] = (out[i, j].copy(), np.asarray(sp).copy())
            else:
                cols = [j for j in range(m) if not mask[i, j] and frames[i, j] >= oldest_open]
            for j in cols:
                f = int(frames[i, j])
                rec = pending.get(f)
                if rec is None:
                    continue
                sp = spread[i, j] if spread is not None else np.full(5, np.nan)
                self._apply(kind, tid, h, rec, out[i, j], sp)

    def _use_ahead(self, h: _History, tid: int, rec: _FrameRec, k: int) -> bool:
        """Apply the box predicted ahead for frame k, if any (True: no new call needed)."""
        got = h.ahead.pop(k, None)
        if got is None:
            h.ahead.clear()  # stale (a frame was skipped): predict afresh
            return False
        self._apply("ext", tid, h, rec, got[0], got[1])
        return True

    def _apply(self, kind: str, tid: int, h: _History, rec: _FrameRec, new: F64, sp: F64) -> None:
        """Write a filled layout into frame record `rec` (checks, spread bound, state)."""
        if tid not in rec.rows:
            rec.rows[tid] = _Row(np.full(5, np.nan), int(State.OCCLUDED), int(Source.KALMAN),
                                 h.last_score, h.phone, np.full(5, np.nan), False)  # fmt: skip
        row = rec.rows[tid]
        if not np.isfinite(new[:4]).all() or new[2] <= 0 or new[3] <= 0:
            return
        if kind == "ext" and np.isfinite(sp[:2]).all():
            if max(sp[0], sp[1]) > self.config.max_spread_frac * new[3]:
                h.extending = False
                h.ahead.clear()
                return
        new = np.asarray(new, np.float64).copy()
        if not np.isfinite(new[4]):
            new[4] = row.layout[4]
        row.layout, row.source, row.spread, row.emit = new, int(Source.PREDICTED), sp, True
        row.state = int(self._state_of(new))
        if kind == "ext" and self._keep:
            self._extended.setdefault(tid, {})[rec.frame] = row

    def _state_of(self, layout: F64) -> State:
        size = self.tracker.image_size
        if size is None:
            return State.OCCLUDED
        x1, y1, x2, y2 = bx.layout_to_xyxy(layout[None])[0]
        w, h = size
        iw = max(0.0, min(x2, w) - max(x1, 0.0))
        ih = max(0.0, min(y2, h) - max(y1, 0.0))
        area = max((x2 - x1) * (y2 - y1), 1e-9)
        inside = iw * ih / area
        frac = self.tracker.config.out_of_view_fraction
        return State.OUT_OF_VIEW if inside < frac else State.OCCLUDED

    def _emit(self) -> FrameResult:
        lag = int(self.config.lag_frames)
        newest = self._pending[-1]
        if len(self._pending) > lag:
            rec = self._pending.popleft()
            res = self._result(rec, final=True)
            if lag == 0:
                return res
            return dataclasses.replace(res, latest=self._result(newest, final=False))
        return dataclasses.replace(
            FrameResult.empty(0, newest.t, final=False), latest=self._result(newest, final=False)
        )

    @staticmethod
    def _result(rec: _FrameRec, *, final: bool) -> FrameResult:
        rows = [(tid, r) for tid, r in sorted(rec.rows.items()) if r.emit]
        if not rows:
            return FrameResult.empty(rec.frame, rec.t, final=final)
        return FrameResult(
            rec.frame,
            rec.t,
            np.array([tid for tid, _ in rows], np.int64),
            np.array([r.layout for _, r in rows]),
            np.array([r.state for _, r in rows], np.int8),
            np.array([r.source for _, r in rows], np.int8),
            np.array([r.score for _, r in rows]),
            np.array([r.phone for _, r in rows], dtype=object),
            np.array([r.spread for _, r in rows]),
            final,
        )


def _spread_of(track: Track) -> F64:
    """(F, 5) spread of a track: its own, else 0 where detected and NaN elsewhere."""
    if track.spread is not None:
        return track.spread
    return np.where(
        (track.sources == Source.DETECTED)[:, None], 0.0, np.full((len(track), 5), np.nan)
    )


def _concat_tracks(
    a: Track, b: Track, end: int, resume: int | None = None, b_last: int | None = None
) -> Track:
    """`a` up to frame `end` followed by `b` (b.frames[0] > end), under a's id; with
    `resume`, `b` only up to frame `b_last` (< resume) and then `a` again from `resume`.
    The frames between are left out, for the gap filler."""
    keep = a.frames <= end
    take = np.ones(len(b), bool)
    if resume is not None:
        keep |= a.frames >= resume
        take = b.frames <= (b_last if b_last is not None else resume - 1)
    frames = np.r_[a.frames[keep], b.frames[take]]
    order = np.argsort(frames, kind="stable")
    return Track(
        a.id,
        frames[order],
        np.r_[a.layouts[keep], b.layouts[take]][order],
        np.r_[a.scores[keep], b.scores[take]][order],
        np.r_[a.states[keep], b.states[take]].astype(np.int8)[order],
        np.r_[a.sources[keep], b.sources[take]].astype(np.int8)[order],
        phone_id=(a.phone_id if resume is not None else b.phone_id) or a.phone_id,
        spread=np.r_[_spread_of(a)[keep], _spread_of(b)[take]][order],
    )


def _track_rows(track: Track, keep: NDArray[np.bool_]) -> Track:
    """`track` with only the frames where `keep` (F,) is True."""
    return dataclasses.replace(
        track,
        frames=track.frames[keep],
        layouts=track.layouts[keep],
        scores=track.scores[keep],
        states=track.states[keep],
        sources=track.sources[keep],
        spread=None if track.spread is None else track.spread[keep],
    )


def _without_frames(track: Track, gaps: list[tuple[int, int]]) -> Track:
    """`track` without its frames strictly inside any (lo, hi) of `gaps`."""
    drop = np.zeros(len(track), bool)
    for lo, hi in gaps:
        drop |= (track.frames > lo) & (track.frames < hi)
    return _track_rows(track, ~drop) if drop.any() else track


def _is_file_detector(det: Any) -> bool:  # noqa: ANN401
    from trackfuse.detectors.files import base_file_detector

    return base_file_detector(det) is not None


# ----------------------------------------------------------------------------- one call
def build_pipeline(
    seq: Any,  # noqa: ANN401
    *,
    detector: str = "file",
    infill: str = "linear",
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
    """A Pipeline for an open `Sequence`: detector spec (and `depth` spec, see
    trackfuse.detectors.factory), tracker sized to the sequence (`tracker_config`, default
    `TrackerConfig()`), the phone matcher when `phones` and the sequence has phone logs, the
    infiller of `infill` (see `load_infiller`).

    `max_gap_s` (default: the track buffer, or 15 s with phones, since re-identification
    bridges long occlusions; on the nine simulated campus test scenes with pdr, 10 -> 15 s
    raised HOTA 0.593 -> 0.601 and long-gap occluded recall 0.329 -> 0.393, 20 s gave the
    same, street / crowd / MOT17-derived were within 0.002 HOTA) bounds the gaps the filler
    fills. `score_norm` puts detection-file
    scores on the tracker's 0-1 scale (trackfuse.detectors.files.normalize_scores). `stitch`:
    `PipelineConfig.stitch_by_motion` (off gives the ByteTrack-style baseline)."""
    from trackfuse.association.matcher import PhoneMatcher
    from trackfuse.detectors.factory import make_detector
    from trackfuse.detectors.files import normalize_scores
    from trackfuse.tracker import Tracker, TrackerConfig

    info = seq.info
    use_phones = bool(phones) and (seq.imu is not None or seq.wifi is not None)
    cfg = tracker_config if tracker_config is not None else TrackerConfig()
    gap = max_gap_s if max_gap_s is not None else (15.0 if use_phones else cfg.track_buffer_s)
    det = normalize_scores(
        make_detector(detector, seq, depth=None if depth == "none" else depth), score_norm, seq.path
    )
    tracker = Tracker(cfg, image_size=info.image_size, frame_rate=info.frame_rate)
    matcher = None
    if use_phones:
        matcher = PhoneMatcher(
            camera=seq.camera, image_size=info.image_size, frame_rate=info.frame_rate
        )
    inf = load_infiller(
        infill, max_gap_s=gap, samples=samples, seed=seed, checkpoint=checkpoint,
        camera=seq.camera,
    )  # fmt: skip
    return Pipeline(
        det,
        tracker,
        matcher,
        inf,
        config=PipelineConfig(lag_frames=lag_frames, stitch_by_motion=bool(stitch)),
    )


def track_sequence(
    seq_path: str | Path,
    out_dir: str | Path,
    *,
    detector: str = "file",
    infill: str = "linear",
    phones: bool = True,
    video: bool = False,
    checkpoint: str | Path | None = None,
    max_gap_s: float | None = None,
    depth: str = "none",
    tracker_config: Any = None,  # noqa: ANN401
    lag_frames: int = 10,
    progress: bool = False,
    score_norm: str = "auto",
    stitch: bool = True,
) -> dict[str, Any]:
    """Track one sequence folder with the full pipeline; write out_dir/tracks.txt, tracks.csv
    (and annotated.mp4 with `video`).

    Args:
        infill: none | linear | kalman | ltrajdiff | a checkpoint path.
        phones: use phones/*.csv (matcher, re-identification, extensions) when present.
        checkpoint: LTrajDiff checkpoint for infill="ltrajdiff" (default: the shipped one).
        detector, depth: trackfuse.detectors.factory specs ("file" reads det/det.txt).
        score_norm: auto | rank | none, see trackfuse.detectors.files.normalize_scores.
        max_gap_s, tracker_config, lag_frames, stitch: see `build_pipeline` /
            `PipelineConfig`.

    Raises:
        FileNotFoundError: no seqinfo.ini, or the checkpoint is absent.
        ValueError: bad specs, a corrupt checkpoint, an image detector without frames.

    Returns:
        {"name", "frames", "tracks", "seconds", "fps", "phones_used", "infill",
        "detector_failures", "tracks_txt", "tracks_csv", "video"}.
    """
    from trackfuse.io.datasets import Sequence, write_tracks

    seq = Sequence.open(seq_path)
    try:
        pipe = build_pipeline(
            seq, detector=detector, infill=infill, phones=phones, checkpoint=checkpoint,
            max_gap_s=max_gap_s, depth=depth, tracker_config=tracker_config,
            lag_frames=lag_frames, score_norm=score_norm, stitch=stitch,
        )  # fmt: skip
        t0 = time.perf_counter()
        tracks = pipe.run(seq, progress=progress)
        secs = time.perf_counter() - t0
        out = Path(out_dir)
        txt, csv = write_tracks(out, tracks, seq.info.image_size)
        vid = None
        if video:
            from trackfuse.draw import render_video

            n = pipe.frame
            vid = render_video(
                out / "annotated.mp4", tracks, n, seq.info.frame_rate, seq.info.image_size,
                seq.read_frame if seq.has_frames else None,
            )  # fmt: skip
        return {
            "name": seq.info.name,
            "frames": pipe.frame,
            "tracks": len(tracks),
            "seconds": secs,
            "fps": pipe.frame / secs if secs > 0 else float("inf"),
            "phones_used": pipe.matcher is not None,
            "infill": infill,
            "detector_failures": pipe.detector_failures,
            "tracks_txt": str(txt),
            "tracks_csv": str(csv),
            "video": None if vid is None else str(vid),
        }
    finally:
        seq.close()
