"""The gap-filler headroom experiment: the oracle fill and the gap breakdown."""

from __future__ import annotations

import numpy as np
import pytest

from trackfuse.experiments import fill_headroom as fh
from trackfuse.types import Source, State, Track

FPS = 10.0


def _truth() -> fh._Truth:
    """Person 1 walks right 10 px a frame at y 100, person 2 stands at x 400, frames 1-6."""
    frames, ids, tlwh = [], [], []
    for f in range(1, 7):
        frames += [f, f]
        ids += [1, 2]
        tlwh += [[100 + 10 * f, 100, 40, 100], [400, 100, 40, 100]]
    return fh._Truth(np.array(frames), np.array(ids), np.array(tlwh, float))


def _track(xs: list[float], detected: list[bool], phone: str | None = None, tid: int = 1) -> Track:
    n = len(xs)
    lay = np.array([[x + 20, 150, 40, 100, 5.0] for x in xs])
    src = np.where(detected, Source.DETECTED, Source.PREDICTED).astype(np.int8)
    st = np.where(detected, State.OBSERVED, State.OCCLUDED).astype(np.int8)
    return Track(tid, np.arange(1, n + 1), lay, np.ones(n), st, src, phone_id=phone)


def test_majority_person_and_oracle_fill_replace_only_filled_boxes() -> None:
    truth = _truth()
    # detected at frames 1 and 5 on person 1, three filled frames 30 px off
    xs = [110, 150, 160, 170, 150, 160]
    tr = _track(xs, [True, False, False, False, True, True])
    assert fh.majority_person(tr, truth) == 1
    (filled,) = fh.oracle_fill([tr], truth)
    np.testing.assert_allclose(filled.layouts[1:4, 0], [120 + 20, 130 + 20, 140 + 20])
    np.testing.assert_array_equal(filled.layouts[[0, 4, 5]], tr.layouts[[0, 4, 5]])
    assert filled.layouts[1, 4] == 5.0  # depth kept
    # not selected: unchanged; nobody matched: unchanged
    (same,) = fh.oracle_fill([tr], truth, select=lambda t: False)
    np.testing.assert_array_equal(same.layouts, tr.layouts)
    far = _track([900] * 6, [True] * 6)
    assert fh.majority_person(far, truth) is None
    np.testing.assert_array_equal(fh.oracle_fill([far], truth)[0].layouts, far.layouts)


def test_gap_records_kind_ends_and_iou() -> None:
    truth = _truth()
    xs = [110, 150, 160, 170, 150, 160]
    det = [True, False, False, False, True, True]
    recs = fh.gap_records([_track(xs, det)], truth, {}, FPS)
    assert recs.shape == (3, 4)
    np.testing.assert_allclose(recs[:, 0], 0.4)  # frames 1 -> 5
    assert (recs[:, 1] == 2).all() and (recs[:, 2] == 1).all()  # no phone, same person
    # 30 px off on a 40 px wide box: IoU 10 / 70
    np.testing.assert_allclose(recs[:, 3], 10 / 70, rtol=1e-6)
    own = fh.gap_records([_track(xs, det, "p")], truth, {"p": 1}, FPS)
    other = fh.gap_records([_track(xs, det, "p")], truth, {"p": 2}, FPS)
    assert (own[:, 1] == 0).all() and (other[:, 1] == 1).all()
    # the gap ends on person 2: two people
    xs2 = [110, 150, 160, 170, 400, 400]
    two = fh.gap_records([_track(xs2, det)], truth, {}, FPS)
    assert (two[:, 2] == 0).all()
    # adjacent detections leave no gap
    assert len(fh.gap_records([_track(xs, [True] * 6)], truth, {}, FPS)) == 0


def test_gap_table_bins() -> None:
    recs = np.array([[0.4, 2, 1, 0.9], [0.4, 2, 1, 0.2], [4.0, 0, 1, 0.6], [4.0, 0, 0, np.nan]])
    rows = fh.gap_table(recs)
    by = {(r["phone"], r["ends"], tuple(r["gap_s"])): r for r in rows}
    short = by[("no phone", "same person", (0.0, 1.0))]
    assert short["frames"] == 2 and short["recovered"] == pytest.approx(0.5)
    assert short["mean_iou"] == pytest.approx(0.55)
    assert by[("own phone", "same person", (3.0, 5.0))]["recovered"] == 1.0
    wrong = by[("own phone", "two people or unmatched", (3.0, 5.0))]
    assert wrong["scored"] == 0 and wrong["mean_iou"] is None


def test_experiment_writes_its_report(tmp_path) -> None:  # noqa: ANN001
    import json

    out = tmp_path / "fh"
    argv = ["--out", str(out), "--seeds", "2000000", "--presets", "campus", "--frames", "150",
            "--infill", "pdr"]  # fmt: skip
    assert fh.main(argv) == 0
    doc = json.loads((out / "fill_headroom.json").read_text())
    views = doc["compare"]["pdr"]
    assert list(views) == ["as filled", "oracle on phone tracks", "oracle on every track"]
    for m in views.values():
        assert set(fh.COLUMNS) <= set(m)
    for m in views.values():
        assert 0.0 <= m["occluded_recall_long"] <= 1.0 and 0.0 <= m["HOTA"] <= 1.0
    assert doc["gaps"]["pdr"] and "Interior gaps" in (out / "fill_headroom.md").read_text()


def test_experiment_refuses_bad_arguments(tmp_path) -> None:  # noqa: ANN001
    with pytest.raises(SystemExit):
        fh.main(["--out", str(tmp_path), "--seeds", "1000000"])  # val seeds only with --tune
    with pytest.raises(SystemExit):
        fh.main(["--out", str(tmp_path), "--presets", "street"])
    with pytest.raises(SystemExit):  # an unknown filler, before any scene is simulated
        fh.main(["--out", str(tmp_path), "--infill", "pdrr"])
    assert not (tmp_path / "scenes").exists()
