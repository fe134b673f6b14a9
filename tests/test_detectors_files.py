"""FileDetector over det/det.txt (MOT15 and MOT16+ forms, optional depth column) and the
detector factory."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from trackfuse.detectors import (
    Detector,
    FileDetector,
    HOGDetector,
    MOG2Detector,
    WithDepth,
    make_depth_estimator,
    make_detector,
)
from trackfuse.detectors.depth import ChainedDepth, HeightPriorDepth
from trackfuse.io.datasets import DetectionTable, SeqInfo, Sequence, write_det, write_seqinfo


def _sequence(tmp_path: Path, det_text: str | None, camera: str | None = None) -> Path:
    seq = tmp_path / "SEQ"
    (seq / "det").mkdir(parents=True)
    write_seqinfo(seq / "seqinfo.ini", SeqInfo("SEQ", 10.0, 5, 640, 480))
    if det_text is not None:
        (seq / "det" / "det.txt").write_text(det_text)
    if camera is not None:
        (seq / "camera.json").write_text(camera)
    return seq


def test_mot15_public_detections(shared_data: Path):
    seq = Sequence.open(shared_data / "MOT15" / "train" / "TUD-Campus")
    det = FileDetector.from_sequence(seq)
    assert isinstance(det, Detector)
    rows = np.loadtxt(seq.path / "det" / "det.txt", delimiter=",")
    for k in (1, 35, 71):
        want = rows[rows[:, 0] == k]
        out = det.detect(None, k)  # the frame is not needed
        assert len(out) == len(want) > 0
        order = np.lexsort((out.boxes[:, 1], out.boxes[:, 0]))
        w_order = np.lexsort((want[:, 3], want[:, 2]))
        np.testing.assert_allclose(out.tlwh[order], want[w_order, 2:6])
        np.testing.assert_allclose(out.scores[order], want[w_order, 6])
        assert np.isnan(out.depth).all()
    # MOT15 scores run 0-100: a threshold in that scale drops the weak rows.
    strong = FileDetector.from_sequence(seq, min_score=40.0).detect(None, 1)
    assert 0 < len(strong) < len(det.detect(None, 1))
    assert (strong.scores >= 40.0).all()


def test_mot16_form_from_path(shared_data: Path):
    path = shared_data / "MOT15-SORT-FRCNN-det" / "train" / "TUD-Campus" / "det" / "det.txt"
    det = FileDetector.from_path(path)
    out = det.detect(np.zeros((480, 640, 3), np.uint8), 1)
    assert len(out) > 0
    assert ((out.scores >= 0) & (out.scores <= 1)).all()
    # A sequence folder works as well as the file itself.
    same = FileDetector.from_path(path.parents[1]).detect(None, 1)
    np.testing.assert_array_equal(same.boxes, out.boxes)


def test_depth_column_and_empty_frames(tmp_path: Path):
    text = (
        "1,-1,10,20,30,60,0.9,-1,-1,-1,7.5\n"
        "1,-1,100,20,30,60,0.4,-1,-1,-1,-1\n"  # -1: depth unknown
        "3,-1,50,50,20,40,0.8,-1,-1,-1,12.25\n"
    )
    det = make_detector("file", _sequence(tmp_path, text))
    one = det.detect(None, 1)
    np.testing.assert_allclose(one.boxes, [[10, 20, 40, 80], [100, 20, 130, 80]])
    np.testing.assert_allclose(one.depth, [7.5, np.nan])
    assert len(det.detect(None, 2)) == 0  # no rows in frame 2
    assert len(det.detect(None, 999)) == 0
    np.testing.assert_allclose(det.detect(None, 3).depth, [12.25])
    with pytest.raises(ValueError, match="1-based"):
        det.detect(None, 0)
    with pytest.raises(TypeError, match="int"):
        det.detect(None, 1.0)  # type: ignore[arg-type]


def test_round_trip_through_the_writer(tmp_path: Path):
    table = DetectionTable(
        frames=np.array([2, 1, 2]),
        tlwh=np.array([[1.5, 2.0, 10.0, 20.0], [0.0, 0.0, 5.0, 5.0], [30.0, 40.0, 8.0, 16.0]]),
        scores=np.array([0.5, 0.7, 0.9]),
        depth=np.array([4.0, np.nan, 9.0]),
    )
    write_det(tmp_path / "det.txt", table)
    out = FileDetector.from_path(tmp_path / "det.txt").detect(None, 2)
    order = np.argsort(out.scores)
    np.testing.assert_allclose(out.tlwh[order], table.tlwh[[0, 2]])
    np.testing.assert_allclose(out.depth[order], [4.0, 9.0])


def test_missing_and_bad_files(tmp_path: Path):
    seq = Sequence.open(_sequence(tmp_path, None))
    with pytest.raises(FileNotFoundError, match="det.txt"):
        FileDetector.from_sequence(seq)
    with pytest.raises(FileNotFoundError):
        FileDetector.from_path(tmp_path / "none.txt")
    bad = tmp_path / "bad.txt"
    bad.write_text("1,-1,10,20,-30,60,0.9,-1,-1,-1\n")  # negative width
    with pytest.raises(ValueError, match="width"):
        FileDetector.from_path(bad)
    with pytest.raises(TypeError, match="DetectionTable"):
        FileDetector("det.txt")  # type: ignore[arg-type]


def test_factory_specs(tmp_path: Path):
    seq_dir = _sequence(
        tmp_path,
        "1,-1,10,20,30,60,0.9,-1,-1,-1\n",
        camera='{"fx": 500, "fy": 500, "cx": 320, "cy": 240}',
    )
    assert isinstance(make_detector("mog2", warmup_frames=3), MOG2Detector)
    assert make_detector("MOG2").config.warmup_frames == 25
    assert isinstance(make_detector(" hog ", min_margin=0.5), HOGDetector)
    with_depth = make_detector("file", seq_dir, depth="auto")
    assert isinstance(with_depth, WithDepth)
    out = with_depth.detect(None, 1)
    # Height prior, no pitch, a 0.2 m deep upright person: t_i = (y_i - cy) / fy and
    # D = (H + r (|t1| + |t2|)) / (t2 - t1) (near fy H / h = 14.2 m for this thin box).
    t1, t2 = (20 - 240) / 500, (80 - 240) / 500
    np.testing.assert_allclose(out.depth, [(1.7 + 0.2 * (abs(t1) + abs(t2))) / (t2 - t1)])
    assert isinstance(make_depth_estimator("height", seq_dir), HeightPriorDepth)
    assert make_depth_estimator("none", seq_dir) is None
    for spec, error, match in [
        ("yolo", ValueError, "unknown detector"),
        ("onnx", ValueError, "model path"),
        ("onnx:" + str(tmp_path / "missing.onnx"), FileNotFoundError, "not found"),
        ("file", ValueError, "pass the sequence"),
    ]:
        with pytest.raises(error, match=match):
            make_detector(spec)
    with pytest.raises(ValueError, match="height_m"):
        make_depth_estimator("ground", seq_dir)
    with pytest.raises(ValueError, match="unknown depth"):
        make_depth_estimator("lidar", seq_dir)
    with pytest.raises(ValueError, match="needs the sequence"):
        make_depth_estimator("auto")


def test_factory_ground_depth_chain(tmp_path: Path):
    camera = '{"fx": 500, "fy": 500, "cx": 320, "cy": 240, "height_m": 3.0, "pitch_deg": 10}'
    seq_dir = _sequence(tmp_path, "1,-1,10,20,30,60,0.9,-1,-1,-1\n", camera=camera)
    est = make_depth_estimator("auto", seq_dir)
    assert isinstance(est, ChainedDepth)
