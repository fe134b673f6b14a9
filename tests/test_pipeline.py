"""The fusion pipeline: lag and finality, gap filling, phone extensions with spread and their
stopping rules, batching, failures, and the offline run over a folder."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from trackfuse.fill.base import InfillBatch, Infiller, InfillResult
from trackfuse.fill.classic import LinearInfiller
from trackfuse.fill.registry import make_infiller
from trackfuse.fill.window import SpanWindowInfiller
from trackfuse.pipeline import FrameResult, Pipeline, PipelineConfig
from trackfuse.run import run_sequence, track_sequence
from trackfuse.tracker import Tracker
from trackfuse.types import Detections, PhoneFrame, Source, State, Track

W, H = 640.0, 480.0


class Counting(Infiller):
    """Records every batch it is given, then delegates (to check the batching)."""

    def __init__(self, inner: Infiller) -> None:
        self.inner, self.batches = inner, []
        self.name = inner.name

    def fill(self, batch: InfillBatch) -> InfillResult:
        self.batches.append(batch.shape)
        return self.inner.fill(batch)


class OnePhone:
    """An identity hook that gives phone `p{id}` to every track and never re-identifies."""

    def __init__(self) -> None:
        self.assignment: dict[int, str] = {}

    def on_frame(self, snapshot, phones):  # noqa: ANN001, ANN201
        changes = {}
        for tid, had in zip(snapshot.ids.tolist(), snapshot.phone_ids.tolist()):
            if not had:
                changes[int(tid)] = f"p{tid}"
                self.assignment[int(tid)] = f"p{tid}"
        return changes or None

    def reidentify(self, new_tracks, candidates):  # noqa: ANN001, ANN201
        return {}

    def last_owner(self, phone_id: str) -> int | None:
        for t, p in self.assignment.items():
            if p == phone_id:
                return t
        return None


def _box(x: float) -> np.ndarray:
    return np.array([[x, 100.0, x + 40.0, 200.0]])


def _dets(k: int, hidden: set[int], people: int = 1) -> Detections:
    boxes = [_box(50.0 + 8.0 * k + 200.0 * p) for p in range(people)]
    if k in hidden:
        return Detections.empty()
    return Detections(np.concatenate(boxes), np.full(people, 0.9))


def _phones(t: float, ids: list[str], silent: bool = False) -> PhoneFrame:
    p = len(ids)
    val = np.nan if silent else 1.0
    return PhoneFrame(t, ids, np.full((p, 19), val), np.full((p, 2), val), np.full(p, val))


def _pipe(lag: int, infiller: Infiller | None, hook=None, **cfg) -> Pipeline:  # noqa: ANN001
    tracker = Tracker(image_size=(W, H), frame_rate=10.0)
    return Pipeline(None, tracker, hook, infiller, config=PipelineConfig(lag_frames=lag, **cfg))


def test_lag_makes_closed_gaps_final_and_each_frame_comes_once() -> None:
    hidden = {6, 7, 8}
    pipe = _pipe(5, LinearInfiller(max_gap_s=2.0))
    results: list[FrameResult] = []
    for k in range(1, 16):
        r = pipe.step(_dets(k, hidden), None, (k - 1) / 10)
        if k <= 5:
            assert r.frame == 0 and not r.final and r.latest is not None
        else:
            assert r.final and r.frame == k - 5 and r.latest.frame == k
            results.append(r)
    results += pipe.flush()
    assert [r.frame for r in results] == list(range(1, 16))
    for r in results:
        assert len(r) == 1
    for k in hidden:
        r = results[k - 1]
        assert r.sources[0] == Source.PREDICTED and r.states[0] == State.OCCLUDED
        # linear between the detections at frames 5 and 9: x1 = 50 + 8 k
        assert r.boxes[0, 0] == pytest.approx(50.0 + 8.0 * k, abs=1.0)


def test_lag_zero_reports_no_hidden_box_without_a_phone() -> None:
    pipe = _pipe(0, LinearInfiller(max_gap_s=2.0))
    out = [pipe.step(_dets(k, {6, 7, 8}), None, (k - 1) / 10) for k in range(1, 13)]
    assert all(r.final and r.latest is None for r in out)
    assert [len(r) for r in out] == [1] * 5 + [0] * 3 + [1] * 4
    assert all((r.sources == Source.DETECTED).all() for r in out)


def test_hidden_track_with_phone_is_extended_until_the_phone_goes_silent() -> None:
    hook = OnePhone()
    infiller = LinearInfiller(extrapolate=True, max_extrapolate_s=100.0)
    pipe = _pipe(0, infiller, hook, max_extend_s=100.0)
    hidden = set(range(6, 50))
    out = []
    for k in range(1, 50):
        t = (k - 1) / 10
        silent = k >= 20  # last reading at t = 1.8 s; silent from t > 3.8 s (frame 40)
        out.append(pipe.step(_dets(k, hidden), _phones(t, ["p1"], silent=silent), t))
    ext = out[5:38]
    assert all(len(r) == 1 and r.sources[0] == Source.PREDICTED for r in ext)
    assert all(r.phone_ids[0] == "p1" for r in ext)
    # extrapolated along the track's velocity (8 px per frame)
    assert ext[-1].boxes[0, 0] == pytest.approx(50 + 8 * 38, abs=8.0)
    # silent for more than phone_silence_s (2 s) -> stops, and stays stopped
    assert all(len(r) == 0 for r in out[40:])
    # the offline tracks keep the extension past the last observation
    tracks = pipe.finish()
    assert len(tracks) == 1
    tr = tracks[0]
    assert tr.phone_id == "p1" and 38 <= tr.frames[-1] <= 40
    assert (tr.sources[tr.frames > 5] == Source.PREDICTED).all()


def test_extension_stops_at_max_extend_and_without_phone() -> None:
    infiller = LinearInfiller(extrapolate=True, max_extrapolate_s=100.0)
    pipe = _pipe(0, infiller, OnePhone(), max_extend_s=0.5)
    hidden = set(range(6, 30))
    out = [pipe.step(_dets(k, hidden), _phones((k - 1) / 10, ["p1"]), (k - 1) / 10)
           for k in range(1, 30)]  # fmt: skip
    n_ext = sum(len(r) for r in out[5:])
    assert 4 <= n_ext <= 7  # 0.5 s at 10 Hz, plus the frame that starts it
    pipe2 = _pipe(0, infiller, None)  # no matcher: no phone, no extension
    out2 = [pipe2.step(_dets(k, hidden), None, (k - 1) / 10) for k in range(1, 30)]
    assert sum(len(r) for r in out2[5:]) == 0


class Spread(Infiller):
    """Linear extrapolation with a spread that grows 5 px per hidden frame."""

    name = "spread"

    def fill(self, batch: InfillBatch) -> InfillResult:
        res = LinearInfiller(extrapolate=True, max_extrapolate_s=100.0).fill(batch)
        idx = np.arange(batch.shape[1])[None, :]
        last_seen = np.where(batch.mask, idx, -1).max(axis=1)[:, None]
        sp = np.clip(idx - last_seen, 0, None)[..., None] * 5.0 * np.ones(5)
        return InfillResult(res.layouts, sp)


def test_extension_stops_when_the_spread_exceeds_the_bound() -> None:
    # box height 100 px, bound 0.5 -> 50 px -> at most 10 hidden frames
    pipe = _pipe(0, Spread(), OnePhone(), max_extend_s=100.0, max_spread_frac=0.5)
    hidden = set(range(6, 40))
    out = [pipe.step(_dets(k, hidden), _phones((k - 1) / 10, ["p1"]), (k - 1) / 10)
           for k in range(1, 40)]  # fmt: skip
    ext = [r for r in out[5:] if len(r)]
    assert 8 <= len(ext) <= 10
    assert all(r.spread[0, 0] <= 50.0 for r in ext)
    assert all(len(r) == 0 for r in out[20:])


def test_all_hidden_spans_of_a_frame_go_in_one_call() -> None:
    counting = Counting(LinearInfiller(extrapolate=True, max_extrapolate_s=100.0))
    pipe = _pipe(3, counting, OnePhone(), max_extend_s=100.0, extension_stride=1)
    hidden = {6, 7}
    for k in range(1, 12):
        t = (k - 1) / 10
        pipe.step(_dets(k, hidden, people=3), _phones(t, ["p1", "p2", "p3"]), t)
    # frames 6, 7: three extensions each; frame 8: three closed gaps; one call per frame
    assert counting.batches == [(3, 50), (3, 50), (3, 50)]
    assert pipe.fill_calls == 3


def _extended_boxes(stride: int) -> tuple[list[np.ndarray], int]:
    counting = Counting(LinearInfiller(extrapolate=True, max_extrapolate_s=100.0))
    pipe = _pipe(0, counting, OnePhone(), max_extend_s=100.0, extension_stride=stride)
    hidden = set(range(6, 20))
    boxes = []
    for k in range(1, 20):
        t = (k - 1) / 10
        r = pipe.step(_dets(k, hidden, people=2), _phones(t, ["p1", "p2"]), t)
        boxes.append(r.boxes)
    return boxes, pipe.fill_calls


def test_extension_stride_predicts_ahead_with_fewer_calls() -> None:
    every, n1 = _extended_boxes(1)
    ahead, n5 = _extended_boxes(5)
    assert n1 == 14 and n5 == 3  # 14 hidden frames: calls at frames 6, 11, 16
    # linear extrapolation ahead gives the boxes a per-frame call gives
    for a, b in zip(every, ahead):
        np.testing.assert_allclose(a, b, atol=1e-6)
    with pytest.raises(ValueError, match="extension_stride"):
        PipelineConfig(extension_stride=0)


class Flaky:
    def detect(self, frame, k):  # noqa: ANN001, ANN201
        if k == 3:
            raise RuntimeError("camera glitch")
        return _dets(k, set())


def test_a_detector_failure_on_one_frame_is_skipped_with_a_warning() -> None:
    pipe = Pipeline(Flaky(), Tracker(image_size=(W, H), frame_rate=10.0), None, None,
                    config=PipelineConfig(lag_frames=0))  # fmt: skip
    with pytest.warns(RuntimeWarning, match="frame 3: detector failed"):
        out = [pipe.step(np.zeros((4, 4, 3), np.uint8), None, (k - 1) / 10) for k in range(1, 8)]
    assert pipe.detector_failures == 1
    assert len(out[2]) == 0 and len(out[6]) == 1
    strict = Pipeline(Flaky(), Tracker(), None, None,
                      config=PipelineConfig(detector_errors="raise"))  # fmt: skip
    with pytest.raises(RuntimeError, match="glitch"):
        for _k in range(1, 5):
            strict.step(np.zeros((4, 4, 3), np.uint8), None, None)


def test_bad_input_is_refused_clearly() -> None:
    with pytest.raises(ValueError, match="lag_frames"):
        PipelineConfig(lag_frames=-1)
    with pytest.raises(ValueError, match="detector_errors"):
        PipelineConfig(detector_errors="ignore")
    pipe = _pipe(0, None)
    with pytest.raises(ValueError, match="no detector"):
        pipe.step(np.zeros((4, 4, 3), np.uint8), None, 0.0)
    with pytest.raises(TypeError, match="PhoneFrame"):
        pipe.step(Detections.empty(), {"p1": 1}, 0.0)
    used = Tracker()
    used.update(Detections.empty())
    with pytest.raises(ValueError, match="fresh"):
        Pipeline(None, used)


def test_span_window_infiller_cuts_long_tracks_for_a_fixed_length_filler() -> None:
    t = 300
    x = np.arange(t, dtype=float)
    lay = np.stack([10 + 2 * x, 50 + x, 20 + 0 * x, 40 + 0 * x, 5 + 0 * x], axis=1)[None]
    mask = np.ones((1, t), bool)
    mask[0, 100:110] = False  # a short gap: cut out with context
    mask[0, 200:260] = False  # longer than the window: fallback
    batch = InfillBatch(lay, mask, x[None] / 10, np.ones((1, t), bool))
    inner = Counting(LinearInfiller(max_gap_s=100.0))
    span = SpanWindowInfiller(inner, 50, fallback=LinearInfiller(max_gap_s=100.0))
    res = span.fill(batch)
    assert inner.batches == [(1, 50)]
    np.testing.assert_allclose(res.layouts[0, 100:110], lay[0, 100:110], atol=1e-9)
    np.testing.assert_allclose(res.layouts[0, 200:260], lay[0, 200:260], atol=1e-9)
    no_fb = SpanWindowInfiller(LinearInfiller(max_gap_s=100.0), 50).fill(batch)
    assert np.isnan(no_fb.layouts[0, 200:260]).all()


class TakesBase(Infiller):
    """A filler that returns the base it is given (`fill_with_base`), else a constant."""

    name = "takes-base"

    def __init__(self) -> None:
        self.bases: list[np.ndarray] = []

    def fill(self, batch: InfillBatch) -> InfillResult:
        return InfillResult(np.where(batch.mask[..., None], batch.layouts, -1.0))

    def fill_with_base(self, batch: InfillBatch, base: np.ndarray) -> InfillResult:
        self.bases.append(base)
        return InfillResult(np.where(batch.mask[..., None], batch.layouts, base))


def test_span_window_infiller_routes_long_spans_and_hands_the_fallback_fill_as_base() -> None:
    t = 300
    x = np.arange(t, dtype=float)
    lay = np.stack([10 + 2 * x, 50 + x, 20 + 0 * x, 40 + 0 * x, 5 + 0 * x], axis=1)[None]
    mask = np.ones((1, t), bool)
    mask[0, 100:105] = False  # 5 frames: the inner filler
    mask[0, 150:170] = False  # 20 frames: within the window but over max_span
    batch = InfillBatch(lay, mask, x[None] / 10, np.ones((1, t), bool))
    fb = LinearInfiller(max_gap_s=100.0)
    inner = Counting(TakesBase())  # no fill_with_base through Counting: plain fill, -1
    res = SpanWindowInfiller(inner, 50, fallback=fb, max_span=10).fill(batch)
    assert inner.batches == [(1, 50)]  # only the short span was cut
    assert (res.layouts[0, 100:105] == -1).all()
    np.testing.assert_allclose(res.layouts[0, 150:170], lay[0, 150:170], atol=1e-9)
    # short rows (t <= length) are routed the same way when max_span is lowered
    short = InfillBatch(
        lay[:, 140:180], mask[:, 140:180], x[None, 140:180] / 10, np.ones((1, 40), bool)
    )
    r2 = SpanWindowInfiller(inner, 50, fallback=fb, max_span=10).fill(short)
    np.testing.assert_allclose(r2.layouts[0, 10:30], lay[0, 150:170], atol=1e-9)
    # a filler that takes a base gets the fallback's fill of the whole row, cut to its window
    takes = TakesBase()
    r3 = SpanWindowInfiller(takes, 50, fallback=fb).fill(batch)
    assert len(takes.bases) == 1 and takes.bases[0].shape == (2, 50, 5)
    np.testing.assert_allclose(r3.layouts[0, 100:105], lay[0, 100:105], atol=1e-9)
    np.testing.assert_allclose(r3.layouts[0, 150:170], lay[0, 150:170], atol=1e-9)
    off = TakesBase()
    r4 = SpanWindowInfiller(off, 50, fallback=fb, base_from_fallback=False).fill(batch)
    assert off.bases == [] and (r4.layouts[0, 100:105] == -1).all()


class WithSpread(Infiller):
    """Wraps a filler and gives its hidden frames a constant spread (None: no spread)."""

    def __init__(self, inner: Infiller, value: float | None) -> None:
        self.inner, self.value, self.name = inner, value, "with-spread"

    def _out(self, batch: InfillBatch, res: InfillResult) -> InfillResult:
        if self.value is None:
            return InfillResult(res.layouts)
        sp = np.where(batch.mask[..., None], 0.0, np.full(res.layouts.shape, self.value))
        return InfillResult(res.layouts, sp)

    def fill(self, batch: InfillBatch) -> InfillResult:
        return self._out(batch, self.inner.fill(batch))

    def fill_with_base(self, batch: InfillBatch, base: np.ndarray) -> InfillResult:
        return self._out(batch, self.inner.fill_with_base(batch, base))  # type: ignore[attr-defined]


@pytest.mark.parametrize(("inner_spread", "expected"), [(1.5, 2.5), (None, 2.0)])
def test_a_base_taking_filler_reports_the_base_spread_too(
    inner_spread: float | None, expected: float
) -> None:
    """Frames a PDR-base model fills carry sqrt(its spread² + the base's spread²) (the
    base's alone when it gives none); frames the fallback fills keep the fallback's."""
    t = 120
    x = np.arange(t, dtype=float)
    lay = np.stack([10 + 2 * x, 50 + x, 20 + 0 * x, 40 + 0 * x, 5 + 0 * x], axis=1)[None]
    mask = np.ones((1, t), bool)
    mask[0, 40:45] = False  # to the inner filler
    mask[0, 80:100] = False  # over max_span: the fallback
    batch = InfillBatch(lay, mask, x[None] / 10, np.ones((1, t), bool))
    fb = WithSpread(LinearInfiller(max_gap_s=100.0), 2.0)
    res = SpanWindowInfiller(WithSpread(TakesBase(), inner_spread), 50, fb, max_span=10).fill(batch)
    np.testing.assert_allclose(res.spread[0, 40:45], expected)
    np.testing.assert_allclose(res.spread[0, 80:100], 2.0)
    assert (res.spread[0, mask[0]] == 0).all()
    # without a base the inner filler's own spread stands
    plain = SpanWindowInfiller(WithSpread(TakesBase(), 1.5), 50, fb, max_span=10,
                               base_from_fallback=False).fill(batch)  # fmt: skip
    np.testing.assert_allclose(plain.spread[0, 40:45], 1.5)


def test_make_infiller_specs_and_bad_checkpoints(tmp_path: Path) -> None:
    assert make_infiller("none") is None
    assert isinstance(make_infiller("linear"), LinearInfiller)
    with pytest.raises(ValueError, match="unknown infiller"):
        make_infiller("cubic")
    with pytest.raises(FileNotFoundError, match="not found"):
        make_infiller(str(tmp_path / "missing.pt"))
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"this is not a checkpoint")
    with pytest.raises(ValueError, match="corrupt.pt"):
        make_infiller(str(bad))


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from trackfuse.sim import simulate_scene, write_scene

    scene = simulate_scene("campus", 4, 150, render=False)
    return write_scene(scene, tmp_path_factory.mktemp("scene") / "campus-4", video=False)


def test_track_sequence_runs_the_pipeline_on_a_folder(scene_dir: Path, tmp_path: Path) -> None:
    from trackfuse.io.datasets import read_tracks_csv

    info = track_sequence(scene_dir, tmp_path / "a", infill="linear", phones=True)
    assert info.frames == 150 and info.phones_used and info.tracks > 0
    tracks = read_tracks_csv(tmp_path / "a" / "tracks.csv")
    assert len(tracks) == info.tracks
    assert any(t.phone_id for t in tracks)
    cam = track_sequence(scene_dir, tmp_path / "b", infill="none", phones=False)
    assert not cam.phones_used
    assert not any(t.phone_id for t in read_tracks_csv(tmp_path / "b" / "tracks.csv"))


def test_phone_logs_that_end_early_and_a_short_video(scene_dir: Path, tmp_path: Path) -> None:
    import shutil

    from trackfuse.association.matcher import PhoneMatcher
    from trackfuse.io import datasets as ds

    short = tmp_path / "short"
    shutil.copytree(scene_dir, short)
    imu = ds.read_imu(short / "phones" / "imu.csv")
    keep = imu.t < 5.0
    ds.write_imu(short / "phones" / "imu.csv", ds.ImuTable(imu.t[keep], imu.phone_ids[keep],
                                                           imu.values[keep]))  # fmt: skip
    wifi = ds.read_wifi(short / "phones" / "wifi.csv")
    kw = wifi.t < 5.0
    ds.write_wifi(short / "phones" / "wifi.csv", ds.WifiTable(
        wifi.t[kw], wifi.phone_ids[kw], wifi.ftm_range[kw], wifi.ftm_std[kw], wifi.rssi[kw]))  # fmt: skip
    seq = ds.Sequence.open(short)
    pipe = Pipeline(
        None,
        Tracker(image_size=seq.info.image_size, frame_rate=seq.info.frame_rate),
        PhoneMatcher(camera=seq.camera, image_size=seq.info.image_size, frame_rate=10.0),
        LinearInfiller(extrapolate=True, max_extrapolate_s=10.0),
    )
    from trackfuse.detectors.factory import make_detector

    pipe.detector = make_detector("file", seq)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tracks = run_sequence(pipe, seq, max_frames=120)  # the "video" is shorter than the logs too
    seq.close()
    assert pipe.frame == 120
    # past the logs' end (t >= 5 s + 2 s silence) nothing is extended any more
    # (predicted frames after that are interior gaps, filled offline between observations)
    assert tracks
    for t in tracks:
        late = t.frames[(t.sources == Source.PREDICTED) & (t.frames > 75)]
        assert (late < t.frames[t.states == State.OBSERVED].max()).all()


def test_an_interrupted_run_leaves_the_previous_outputs_valid(
    scene_dir: Path, tmp_path: Path
) -> None:
    from trackfuse.detectors.factory import make_detector
    from trackfuse.io import datasets as ds

    out = tmp_path / "o"
    track_sequence(scene_dir, out, infill="linear", phones=False)
    before = (out / "tracks.txt").read_bytes(), (out / "tracks.csv").read_bytes()

    class Interrupting:
        def __init__(self, inner) -> None:  # noqa: ANN001
            self.detector = inner  # a wrapper, as WithDepth: the pipeline looks through it

        def detect(self, frame, k):  # noqa: ANN001, ANN201
            if k == 50:
                raise KeyboardInterrupt
            return self.detector.detect(frame, k)

    seq = ds.Sequence.open(scene_dir)
    pipe = Pipeline(Interrupting(make_detector("file", seq)), Tracker(image_size=(1280, 720)))
    with pytest.raises(KeyboardInterrupt):  # not swallowed by detector_errors="skip"
        run_sequence(pipe, seq)
    seq.close()
    assert (out / "tracks.txt").read_bytes() == before[0]
    assert (out / "tracks.csv").read_bytes() == before[1]
    assert pipe.frame == 49
    assert not list(out.glob(".*tmp*"))


class SamePhone(OnePhone):
    """Gives phone 'p1' to every track (one person with one phone, re-found as a new track)."""

    def on_frame(self, snapshot, phones):  # noqa: ANN001, ANN201
        changes = {int(t): "p1" for t, had in zip(snapshot.ids, snapshot.phone_ids) if not had}
        self.assignment.update(changes)
        return changes or None


def _stitch_run(stitch: bool, hook) -> list:  # noqa: ANN001
    pipe = _pipe(
        0, LinearInfiller(max_gap_s=5.0), hook, stitch_by_phone=stitch, stitch_by_motion=False
    )
    # 4.5 s: longer than the tracker's buffer, also a phone holder's 4 s -> a new id after
    hidden = set(range(11, 56))
    for k in range(1, 71):
        t = (k - 1) / 10
        pipe.step(_dets(k, hidden), _phones(t, ["p1"]), t)
    return pipe.finish()


def test_finish_stitches_tracks_of_the_same_phone_and_fills_the_gap() -> None:
    apart = _stitch_run(False, SamePhone())
    assert len(apart) == 2 and [t.phone_id for t in apart] == ["p1", "p1"]
    joined = _stitch_run(True, SamePhone())
    assert len(joined) == 1
    tr = joined[0]
    assert tr.id == apart[0].id and tr.phone_id == "p1"
    np.testing.assert_array_equal(tr.frames, np.arange(1, 71))
    gap = (tr.frames >= 11) & (tr.frames <= 55)
    assert (tr.sources[gap] == Source.PREDICTED).all() and (tr.states[gap] == State.OCCLUDED).all()
    # linear between the observations around the gap: x1 = 50 + 8 k (to the filter's lag)
    np.testing.assert_allclose(tr.boxes[gap, 0], 50.0 + 8.0 * tr.frames[gap], atol=6.0)
    # different phones are never joined
    assert len(_stitch_run(True, OnePhone())) == 2


def _hand_track(tid: int, frames: np.ndarray, seen: np.ndarray, phone: str) -> Track:
    """A track walking 8 px a frame; `seen` marks observed frames, the rest predicted."""
    n = len(frames)
    lay = np.stack([50.0 + 8.0 * frames, np.full(n, 200.0), np.full(n, 40.0),
                    np.full(n, 100.0), np.full(n, 6.0)], axis=1)  # fmt: skip
    state = np.where(seen, State.OBSERVED, State.OCCLUDED).astype(np.int8)
    source = np.where(seen, Source.DETECTED, Source.PREDICTED).astype(np.int8)
    return Track(tid, frames, lay, np.full(n, 0.9), state, source, phone_id=phone)


def test_stitching_puts_a_track_into_a_hidden_span_of_an_older_one() -> None:
    """Track 1 (phone p1) is seen at frames 1-10 and 41-60 (re-identified online) and
    bridged by predictions in between; track 2 carries p1 and is seen at frames 21-30, inside
    that span. Stitching gives track 2's frames to track 1, refills the frames between with
    the filler, and leaves a track seen during the other one alone."""
    pipe = _pipe(0, LinearInfiller(max_gap_s=5.0), SamePhone())
    pipe._times = [(k - 1) / 10 for k in range(1, 61)]
    f1 = np.arange(1, 61)
    head = _hand_track(1, f1, (f1 <= 10) | (f1 >= 41), "p1")
    head.layouts[10:40, 1] += 50.0  # the old predictions: wrong, to be replaced
    f2 = np.arange(21, 31)
    (out,) = pipe._stitch([head, _hand_track(2, f2, np.ones(10, bool), "p1")])
    assert out.id == 1 and out.phone_id == "p1"
    np.testing.assert_array_equal(out.frames, f1)
    mid = (out.frames >= 21) & (out.frames <= 30)
    assert (out.states[mid] == State.OBSERVED).all()
    between = ((out.frames > 10) & (out.frames < 21)) | ((out.frames > 30) & (out.frames < 41))
    assert (out.sources[between] == Source.PREDICTED).all()
    np.testing.assert_allclose(out.layouts[between, 1], 200.0)  # refilled, not the old guess
    # Seen during the other track's observed frames: a different person, kept apart.
    f3 = np.arange(5, 15)
    both = pipe._stitch([head, _hand_track(3, f3, np.ones(10, bool), "p1")])
    assert sorted(t.id for t in both) == [1, 3]
