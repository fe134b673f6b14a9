"""`trackfuse track` end to end on small sequences written by the test, and a regression gate
on real MOT15 sequences (shared data)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from trackfuse.cli import main
from trackfuse.detectors.files import rank_scores
from trackfuse.io.datasets import DetectionTable, SeqInfo, read_tracks_csv, write_sequence
from trackfuse.metrics.evaluate import evaluate_folder
from trackfuse.run import track_sequence
from trackfuse.types import Source, State

FPS = 10.0


def _write_seq(path, name: str, *, score_scale: float = 1.0, gap=(15, 20)) -> None:
    """Two people walking; person 0 is undetected in frames gap[0]..gap[1]-1. Scores vary
    (seeded) in [0.5, 1] x score_scale."""
    n = 40
    rng = np.random.default_rng(7)
    frames, tlwh, scores = [], [], []
    for k in range(1, n + 1):
        for p, (x0, vx) in enumerate(((60.0, 8.0), (500.0, -6.0))):
            if p == 0 and gap[0] <= k < gap[1]:
                continue
            frames.append(k)
            tlwh.append([x0 + vx * k, 150.0 + 40 * p, 40.0, 100.0])
            scores.append(rng.uniform(0.5, 1.0) * score_scale)
    det = DetectionTable(np.array(frames), np.array(tlwh), np.array(scores))
    write_sequence(path, SeqInfo(name, FPS, n, 640, 480), det=det)


def test_track_one_sequence_writes_tracks_and_fills_the_gap(tmp_path, capsys) -> None:
    seq = tmp_path / "walk"
    _write_seq(seq, "walk")
    out = tmp_path / "out"
    rc = main(["track", str(seq), "--out", str(out), "--infill", "linear", "--no-progress"])
    assert rc == 0
    assert (out / "tracks.txt").is_file() and (out / "tracks.csv").is_file()
    assert "walk: 40 frames, 2 tracks" in capsys.readouterr().out
    tracks = {t.id: t for t in read_tracks_csv(out / "tracks.csv")}
    assert sorted(tracks) == [1, 2]
    a = tracks[1]
    assert a.frames.tolist() == list(range(1, 41))  # one id through the gap
    gap = (a.frames >= 15) & (a.frames < 20)
    assert (a.sources[gap] == Source.PREDICTED).all() and (a.states[gap] == State.OCCLUDED).all()
    expected_left = 60.0 + 8.0 * a.frames[gap]
    np.testing.assert_allclose(a.boxes[gap, 0], expected_left, atol=2.0)
    rows = np.loadtxt(out / "tracks.txt", delimiter=",")
    assert rows.shape[1] == 10 and len(rows) == 80


def test_infill_none_keeps_kalman_boxes(tmp_path) -> None:
    seq = tmp_path / "walk"
    _write_seq(seq, "walk")
    run = track_sequence(seq, tmp_path / "o", infill="none", progress=False)
    assert run.tracks == 2 and run.tracker_ms_median > 0
    t = {t.id: t for t in read_tracks_csv(tmp_path / "o" / "tracks.csv")}[1]
    assert (t.sources[(t.frames >= 15) & (t.frames < 20)] == Source.KALMAN).all()


def test_every_option_takes_one_path_and_reports_the_tracker_time(tmp_path, capsys) -> None:
    seq = tmp_path / "walk"
    _write_seq(seq, "walk")
    stitched = track_sequence(seq, tmp_path / "a", infill="linear", progress=False)
    plain = track_sequence(seq, tmp_path / "b", infill="linear", stitch=False, progress=False)
    assert stitched.tracker_ms_median > 0 and plain.tracker_ms_median > 0
    assert plain.infill == "linear" and not plain.phones_used
    assert main(["track", str(seq), "--out", str(tmp_path / "c"), "--no-stitch"]) == 0
    assert "ms/frame (median)" in capsys.readouterr().out
    assert (tmp_path / "c" / "tracks.txt").read_bytes() == (
        tmp_path / "b" / "tracks.txt"
    ).read_bytes()


def test_several_sequences_in_parallel_and_video(tmp_path) -> None:
    for name in ("a", "b"):
        _write_seq(tmp_path / name, f"seq-{name}")
    out = tmp_path / "out"
    argv = ["track", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(out)]
    assert main([*argv, "--workers", "2", "--video", "--no-progress"]) == 0
    for name in ("seq-a", "seq-b"):
        assert (out / name / "tracks.txt").is_file() and (out / name / "tracks.csv").is_file()
        cap = cv2.VideoCapture(str(out / name / "annotated.mp4"))
        assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 40
        ok, frame = cap.read()
        assert ok and frame.shape == (480, 640, 3) and frame.std() > 0  # boxes were drawn
        cap.release()


def test_image_detector_on_a_video_sequence(tmp_path) -> None:
    from trackfuse.io.datasets import VideoWriter

    seq = tmp_path / "vid"
    n = 60
    write_sequence(seq, SeqInfo("vid", FPS, n, 320, 240, video="video.mp4"))
    bg = np.random.default_rng(0).integers(60, 90, (240, 320, 3), dtype=np.uint8)
    with VideoWriter(seq / "video.mp4", FPS, (320, 240)) as w:
        for k in range(n):  # one bright box walking right at 3 px/frame
            img = bg.copy()
            cv2.rectangle(img, (20 + 3 * k, 80), (45 + 3 * k, 160), (230, 230, 230), -1)
            w.write(img)
    run = track_sequence(seq, tmp_path / "o", detector="mog2", video=True, progress=False)
    assert run.tracks == 1 and run.video is not None and run.video.is_file()
    (t,) = read_tracks_csv(tmp_path / "o" / "tracks.csv")
    late = (t.frames >= 40) & (t.states == State.OBSERVED)
    assert late.any()
    np.testing.assert_allclose(t.boxes[late, 0], 20 + 3 * (t.frames[late] - 1), atol=10.0)


def test_off_scale_scores_are_ranked(tmp_path) -> None:
    norm = rank_scores(np.array([5.0, 20.0, 80.0, 80.0]))
    np.testing.assert_allclose(norm(np.array([5.0, 80.0, 100.0])), [0.125, 0.75, 1.0])
    seq = tmp_path / "walk100"
    _write_seq(seq, "walk100", score_scale=100.0)  # MOT15-style 0-100 scores
    # Ranks put 40 % of these (all true) boxes below high_thresh: the low-score rescue keeps
    # the tracks, a lost one may restart after the gap.
    assert track_sequence(seq, tmp_path / "o", progress=False).tracks in (2, 3)
    scores = np.loadtxt(tmp_path / "o" / "tracks.txt", delimiter=",")[:, 6]
    assert (scores > 0).all() and (scores < 1).all()  # the tracker saw ranks in (0, 1)
    # Forced off, off-scale scores are used raw, with a warning.
    with pytest.warns(UserWarning, match="outside"):
        track_sequence(seq, tmp_path / "o2", score_norm="none", progress=False)


def test_bad_input_gives_clear_errors(tmp_path, capsys) -> None:
    assert main(["track", str(tmp_path), "--out", str(tmp_path / "o")]) == 1
    assert "no seqinfo.ini" in capsys.readouterr().err
    seq = tmp_path / "walk"
    _write_seq(seq, "walk")
    assert main(["track", str(seq), "--out", str(tmp_path / "o"), "--detector", "hog"]) == 1
    assert "needs frames" in capsys.readouterr().err
    assert main(["track", str(seq), "--out", str(tmp_path / "o"), "--workers", "0"]) == 1
    # An --infill that is neither a known filler nor an existing checkpoint file.
    assert main(["track", str(seq), "--out", str(tmp_path / "o"), "--infill", "cubic"]) == 1
    assert "no such checkpoint" in capsys.readouterr().err


# Regression gate on real data: HOTA / IDF1 of the default settings with the sequences'
# public detections. Committed values measured with this code; a drop of more than 0.5 points
# fails (an improvement passes and should be committed).
# (PETS09-S2L1 without motion stitching, `stitch=False`: 0.4276 / 0.5948.)
GATE = {"TUD-Campus": (0.2740, 0.3714), "PETS09-S2L1": (0.4552, 0.6577)}


@pytest.mark.parametrize("name", sorted(GATE))
def test_regression_gate_on_mot15(shared_data, tmp_path, name) -> None:
    seq = shared_data / "MOT15" / "train" / name
    run = track_sequence(seq, tmp_path, progress=False)
    assert run.frames > 0
    m = evaluate_folder(seq, tmp_path).metrics()
    hota, idf1 = GATE[name]
    assert m["HOTA"] >= hota - 0.005, m["HOTA"]
    assert m["IDF1"] >= idf1 - 0.005, m["IDF1"]


def test_phones_flag_routes_through_the_fusion_pipeline(tmp_path: Path) -> None:
    # A simulated campus scene has phones/: by default the pipeline matches them and
    # tracks.csv carries phone ids; --no-phones gives the camera-only tracker, no phone ids.
    from trackfuse.cli import main
    from trackfuse.io.datasets import read_tracks_csv
    from trackfuse.sim import simulate_scene, write_scene

    seq = tmp_path / "campus"
    write_scene(simulate_scene("campus", 3, frames=150, render=False), seq, video=False)
    assert main(["track", str(seq), "--out", str(tmp_path / "with"), "--no-progress"]) == 0
    assert main(["track", str(seq), "--out", str(tmp_path / "without"), "--no-phones",
                 "--no-progress"]) == 0  # fmt: skip
    with_phones = read_tracks_csv(tmp_path / "with" / "tracks.csv")
    without = read_tracks_csv(tmp_path / "without" / "tracks.csv")
    assert any(t.phone_id for t in with_phones)
    assert not any(t.phone_id for t in without)


def test_unknown_checkpoint_is_a_clear_error(tmp_path: Path) -> None:
    from trackfuse.cli import main
    from trackfuse.sim import simulate_scene, write_scene

    seq = tmp_path / "campus"
    write_scene(simulate_scene("campus", 3, frames=30, render=False), seq, video=False)
    missing = tmp_path / "nope.pt"
    assert main(["track", str(seq), "--out", str(tmp_path / "o"), "--infill", str(missing)]) == 1


def test_infill_auto_is_pdr_with_phones_and_linear_without(tmp_path: Path) -> None:
    from trackfuse.cli import main
    from trackfuse.sim import simulate_scene, write_scene

    seq = tmp_path / "campus"
    write_scene(simulate_scene("campus", 3, frames=150, render=False), seq, video=False)

    def run(name: str, *extra: str) -> str:
        assert main(["track", str(seq), "--out", str(tmp_path / name), "--no-progress",
                     *extra]) == 0  # fmt: skip
        return (tmp_path / name / "tracks.txt").read_text()

    assert run("auto") == run("pdr", "--infill", "pdr")
    assert run("auto-cam", "--no-phones") == run("lin-cam", "--no-phones", "--infill", "linear")
    assert run("auto") != run("lin", "--infill", "linear")  # the phones' filler is not linear
