"""Sequence folders: round trips of every file kind, bad input, frames from img1/ and video."""

from __future__ import annotations

import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from trackfuse.io import datasets as ds
from trackfuse.types import Source, State, Track

RNG_SEED = 20261212


def _gt(n: int = 40, seed: int = RNG_SEED) -> ds.GroundTruth:
    rng = np.random.default_rng(seed)
    frames = np.repeat(np.arange(1, n // 4 + 1), 4)
    ids = np.tile(np.arange(1, 5), n // 4)
    tlwh = np.c_[rng.uniform(-20, 600, (n, 2)), rng.uniform(5, 80, (n, 2))]
    vis = rng.uniform(0, 1, n)
    vis[::7] = np.nan
    return ds.GroundTruth(frames, ids, tlwh, rng.integers(0, 2, n), rng.integers(1, 13, n), vis)


def _write(tmp: Path, name: str, text: str) -> Path:
    p = tmp / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return p


# ------------------------------------------------------------------------------ round trips
def test_seqinfo_round_trip(tmp_path: Path) -> None:
    for info in (
        ds.SeqInfo("a", 30, 600, 1920, 1080),
        ds.SeqInfo("b", 2.5, 3, 64, 48, im_dir="frames", im_ext=".png", video="video.mp4"),
    ):
        ds.write_seqinfo(tmp_path / "seqinfo.ini", info)
        assert ds.read_seqinfo(tmp_path / "seqinfo.ini") == info
    text = (tmp_path / "seqinfo.ini").read_text()
    assert text.startswith("[Sequence]\nname=b\nimDir=frames\nframeRate=2.5\nseqLength=3\n")


def test_camera_round_trip(tmp_path: Path) -> None:
    for cam in (ds.CameraModel(528.4, 528.4, 638.9, 359.3), ds.CameraModel(1, 2, 3, 4, 5.5, -12.0)):
        ds.write_camera(tmp_path / "camera.json", cam)
        assert ds.read_camera(tmp_path / "camera.json") == cam
    d = ds.CameraModel.default(640, 480)
    assert (d.fx, d.fy, d.cx, d.cy) == (640, 640, 320, 240)
    np.testing.assert_array_equal(d.matrix, [[640, 0, 320], [0, 640, 240], [0, 0, 1]])


def test_gt_round_trip_exact(tmp_path: Path) -> None:
    gt = _gt()
    ds.write_gt(tmp_path / "gt.txt", gt)
    back = ds.read_gt(tmp_path / "gt.txt")
    for f in ("frames", "ids", "tlwh", "consider", "classes"):
        np.testing.assert_array_equal(getattr(back, f), getattr(gt, f))
    np.testing.assert_array_equal(back.visibility, gt.visibility)  # NaN -> -1 -> NaN
    first = (tmp_path / "gt.txt").read_text().splitlines()[0].split(",")
    assert len(first) == 9


def test_gt_mot15_ten_columns(tmp_path: Path) -> None:
    p = _write(
        tmp_path, "gt.txt", "1,1,399,182,121,229,1,-1,-1,-1\n2,1,400,182,121,229,0,-1,-1,-1\n"
    )
    gt = ds.read_gt(p)
    np.testing.assert_array_equal(gt.classes, [-1, -1])
    assert np.isnan(gt.visibility).all()
    np.testing.assert_array_equal(gt.consider, [True, False])
    np.testing.assert_array_equal(gt.evaluated, [True, False])
    ds.write_gt(tmp_path / "gt9.txt", gt)  # written as 9 columns, read back equal
    back = ds.read_gt(tmp_path / "gt9.txt")
    np.testing.assert_array_equal(back.classes, gt.classes)
    assert np.isnan(back.visibility).all()


def test_gt_sorted_on_write_and_frame_slice(tmp_path: Path) -> None:
    gt = ds.GroundTruth([3, 1, 1], [1, 2, 1], np.ones((3, 4)), [1, 1, 1], [1, 1, 1], [1, 1, 1])
    ds.write_gt(tmp_path / "gt.txt", gt)
    lines = (tmp_path / "gt.txt").read_text().splitlines()
    assert [ln.split(",")[:2] for ln in lines] == [["1", "1"], ["1", "2"], ["3", "1"]]
    assert len(ds.read_gt(tmp_path / "gt.txt").frame(1)) == 2


def test_depth_round_trip_and_lookup(tmp_path: Path) -> None:
    d = ds.DepthTable([2, 1, 1], [1, 1, 5], [3.25, 4.0, 12.5])
    ds.write_gt_depth(tmp_path / "depth.txt", d)
    back = ds.read_gt_depth(tmp_path / "depth.txt")
    np.testing.assert_array_equal(back.frames, [1, 1, 2])
    np.testing.assert_array_equal(back.depth, [4.0, 12.5, 3.25])
    np.testing.assert_array_equal(back.lookup([1, 2, 9], [5, 1, 1]), [12.5, 3.25, np.nan])


def test_det_round_trip_with_and_without_depth(tmp_path: Path) -> None:
    rng = np.random.default_rng(RNG_SEED)
    tlwh = np.c_[rng.uniform(0, 500, (6, 2)), rng.uniform(1, 50, (6, 2))]
    frames = np.array([2, 1, 1, 3, 3, 3])
    scores = rng.uniform(0, 1, 6)
    plain = ds.DetectionTable(frames, tlwh, scores)
    ds.write_det(tmp_path / "d10.txt", plain)
    assert all(len(ln.split(",")) == 10 for ln in (tmp_path / "d10.txt").read_text().splitlines())
    back = ds.read_det(tmp_path / "d10.txt")
    o = np.argsort(frames, kind="stable")
    np.testing.assert_array_equal(back.tlwh, tlwh[o])
    np.testing.assert_array_equal(back.scores, scores[o])
    assert np.isnan(back.depth).all()

    depth = np.array([2.0, np.nan, 7.5, 1.25, np.nan, 30.0])
    ds.write_det(tmp_path / "d11.txt", ds.DetectionTable(frames, tlwh, scores, depth))
    assert all(len(ln.split(",")) == 11 for ln in (tmp_path / "d11.txt").read_text().splitlines())
    back = ds.read_det(tmp_path / "d11.txt")
    np.testing.assert_array_equal(back.depth, depth[o])
    f3 = back.frame(3)
    assert len(f3) == 3 and len(back.frame(4)) == 0
    np.testing.assert_allclose(f3.tlwh, tlwh[3:6])
    np.testing.assert_array_equal(back.frame_numbers, [1, 2, 3])


def test_blank_and_whitespace_lines_are_skipped(tmp_path: Path) -> None:
    p = _write(tmp_path, "gt.txt", GT_OK + "\n   \n" + "2, 1, 10, 20, 30, 40, 1, 1, 0.5\r\n")
    gt = ds.read_gt(p)
    np.testing.assert_array_equal(gt.frames, [1, 2])
    p = _write(tmp_path, "gt2.txt", GT_OK + "  \n# a comment\n")
    with pytest.raises(ValueError, match=r"gt2.txt:3: row has 1 fields"):
        ds.read_gt(p)


def test_det_seven_columns(tmp_path: Path) -> None:
    p = _write(tmp_path, "det.txt", "1,-1,10,20,30,40,0.5\n")
    det = ds.read_det(p)
    np.testing.assert_array_equal(det.tlwh, [[10, 20, 30, 40]])


def test_read_mot_file_on_gt_det_and_tracks(tmp_path: Path) -> None:
    ds.write_gt(tmp_path / "gt.txt", _gt(8))
    f, i, tlwh, s = ds.read_mot_file(tmp_path / "gt.txt")
    assert len(f) == 8 and tlwh.shape == (8, 4) and set(np.unique(s)) <= {0.0, 1.0}
    p = _write(tmp_path, "six.txt", "1,3,1,2,3,4\n")
    f, i, tlwh, s = ds.read_mot_file(p)
    assert (f.tolist(), i.tolist(), s.tolist()) == ([1], [3], [1.0])


def _track(tid: int, phone: str | None, cx0: float) -> Track:
    frames = np.array([1, 2, 3, 5])
    layouts = np.array(
        [
            [cx0, 50, 20, 40, 3.0],
            [cx0 + 5, 50, 20, 40, np.nan],
            [cx0 + 10, 50, 20, 40, 3.2],
            [-500, 50, 20, 40, 4.0],
        ]
    )
    return Track(
        tid,
        frames,
        layouts,
        np.array([0.9, 0.8, 0.8, 0.8]),
        np.array([State.OBSERVED, State.OCCLUDED, State.OBSERVED, State.OUT_OF_VIEW]),
        np.array([Source.DETECTED, Source.KALMAN, Source.PREDICTED, Source.PREDICTED]),
        phone,
    )


def test_tracks_round_trip(tmp_path: Path) -> None:
    tracks = [_track(7, "phone2", 100.0), _track(2, None, 300.25)]
    txt, csv = ds.write_tracks(tmp_path / "out", tracks, (640, 480))
    rows = [ln.split(",") for ln in txt.read_text().splitlines()]
    assert [r[:2] for r in rows] == [
        ["1", "2"],
        ["1", "7"],
        ["2", "2"],
        ["2", "7"],
        ["3", "2"],
        ["3", "7"],
    ]
    assert all(r[7:] == ["-1", "-1", "-1"] for r in rows)  # frame 5 is out of view: csv only
    assert csv.read_text().splitlines()[0] == ",".join(ds.TRACKS_CSV_HEADER)
    back = {t.id: t for t in ds.read_tracks_csv(csv)}
    assert sorted(back) == [2, 7]
    for t in tracks:
        b = back[t.id]
        np.testing.assert_array_equal(b.frames, t.frames)
        np.testing.assert_allclose(b.layouts, t.layouts, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(b.states, t.states)
        np.testing.assert_array_equal(b.sources, t.sources)
        np.testing.assert_array_equal(b.scores, t.scores)
        assert b.phone_id == t.phone_id
    f, i, tlwh, s = ds.read_mot_file(txt)
    assert len(f) == 6 and 5 not in f


def test_tracks_per_frame_phones_round_trip(tmp_path: Path) -> None:
    """A track whose frames carry different phones (window labels) writes them per row and
    reads them back; its phone_id is the most frequent one."""
    t = _track(7, None, 100.0)
    t = Track(t.id, t.frames, t.layouts, t.scores, t.states, t.sources, "b",
              phones=np.array(["a", "b", "b", ""], dtype=object))  # fmt: skip
    _, csv = ds.write_tracks(tmp_path / "out", [t, _track(2, "c", 300.0)], (640, 480))
    assert [ln.rsplit(",", 1)[1] for ln in csv.read_text().splitlines()[1:]] == [
        "c", "a", "c", "b", "c", "b", "c", "",
    ]  # fmt: skip
    back = {x.id: x for x in ds.read_tracks_csv(csv)}
    assert back[7].phone_id == "b"
    assert back[7].phone_rows().tolist() == ["a", "b", "b", ""]
    assert back[2].phone_id == "c" and back[2].phones is None
    with pytest.raises(ValueError, match="phones must have shape"):
        Track(1, t.frames, t.layouts, t.scores, t.states, t.sources, phones=np.array(["a"]))


def test_tracks_empty(tmp_path: Path) -> None:
    txt, csv = ds.write_tracks(tmp_path, [], (10, 10))
    assert txt.read_text() == "" and ds.read_tracks_csv(csv) == []


def test_write_sequence_and_open_round_trip(tmp_path: Path) -> None:
    from trackfuse.io.phones import ImuTable, WifiTable

    info = ds.SeqInfo("s", 10, 10, 640, 480)
    gt = _gt(40)
    imu = ImuTable([0.0, 0.02, 0.04], ["p1", "p1", "p2"], np.arange(57.0).reshape(3, 19))
    wifi = WifiTable([0.0, 0.33], ["p1", "p2"], [3.0, 4.0], [0.5, np.nan], [-40.0, -55.0])
    cam = ds.CameraModel(500, 500, 320, 240, 3.0, 10.0)
    det = ds.DetectionTable([1, 2], [[1, 2, 3, 4], [5, 6, 7, 8]], [1, 2], [np.nan, 4.0])
    ds.write_sequence(
        tmp_path / "s", info, camera=cam, gt=gt, gt_depth=ds.DepthTable([1], [1], [5.0]),
        det=det, imu=imu, wifi=wifi, owners={"p1": 1, "p2": 2},
    )  # fmt: skip
    seq = ds.Sequence.open(tmp_path / "s")
    assert seq.info == info and seq.camera == cam and seq.owners == {"p1": 1, "p2": 2}
    np.testing.assert_array_equal(seq.gt.tlwh, gt.tlwh)
    np.testing.assert_array_equal(seq.imu.values, imu.values)
    np.testing.assert_array_equal(seq.wifi.ftm_std, [0.5, np.nan])
    np.testing.assert_array_equal(seq.det.depth, [np.nan, 4.0])
    assert seq.phones().phone_ids.tolist() == ["p1", "p2"]
    assert seq.phone_series().imu.shape == (10, 2, 19)
    assert seq.frame_time(11) == pytest.approx(1.0)
    summary = seq.summary()
    assert (summary["imu_rows"], summary["wifi_rows"], summary["phones"], summary["owners"]) == (
        3,
        2,
        2,
        2,
    )
    assert (summary["gt_boxes"], summary["gt_ids"], summary["det_boxes"]) == (40, 4, 2)
    assert not seq.has_frames
    with pytest.raises(FileNotFoundError, match="no frames"):
        seq.read_frame(1)


def test_optional_files_absent(tmp_path: Path) -> None:
    ds.write_sequence(tmp_path, ds.SeqInfo("bare", 25, 5, 32, 24))
    seq = ds.Sequence.open(tmp_path)
    assert (seq.camera, seq.gt, seq.gt_depth, seq.det, seq.imu, seq.wifi, seq.owners) == (None,) * 7
    assert seq.phones() is None and seq.phone_series() is None


def test_owner_without_data_warns_and_is_kept(tmp_path: Path) -> None:
    from trackfuse.io.phones import ImuTable

    imu = ImuTable([0.0], ["p1"], np.zeros((1, 19)))
    gt = ds.GroundTruth([1, 1], [1, 2], np.ones((2, 4)), [1, 1], [1, 1], [1, 1])
    ds.write_sequence(
        tmp_path, ds.SeqInfo("o", 10, 3, 32, 24), gt=gt, imu=imu, owners={"p1": 1, "p9": 2}
    )
    with pytest.warns(UserWarning, match=r"\['p9'\] have no IMU or Wi-Fi rows"):
        seq = ds.Sequence.open(tmp_path)
    assert seq.owners == {"p1": 1, "p9": 2}
    assert seq.phones().phone_ids.tolist() == ["p1"]


# ------------------------------------------------------------------------------ frames
def _frame(i: int, w: int = 64, h: int = 48) -> np.ndarray:
    img = np.zeros((h, w, 3), np.uint8)
    img[:, :, 2] = 30 * (i % 8)  # some colour
    img[:, : 4 + 4 * i, :2] = 255  # a bar whose width encodes i
    return img


def test_img1_frames_lazy(tmp_path: Path) -> None:
    ds.write_sequence(tmp_path, ds.SeqInfo("i", 10, 3, 64, 48, im_ext=".png"))
    (tmp_path / "img1").mkdir()
    for k in (1, 2, 3):
        cv2.imwrite(str(tmp_path / "img1" / f"{k:06d}.png"), _frame(k))
    seq = ds.Sequence.open(tmp_path)
    assert seq.has_frames
    np.testing.assert_array_equal(seq.read_frame(2), _frame(2))  # png: lossless
    with pytest.raises(IndexError, match="frame 4 out of range"):
        seq.read_frame(4)
    (tmp_path / "img1" / "000003.png").unlink()
    with pytest.raises(FileNotFoundError, match="000003.png"):
        seq.read_frame(3)


def _write_video(path: Path, n: int) -> None:
    with ds.VideoWriter(path, 10, (64, 48)) as vw:
        for i in range(n):
            vw.write(_frame(i))


def test_video_frames_random_access_matches_sequential(tmp_path: Path) -> None:
    _write_video(tmp_path / "video.mp4", 12)
    ds.write_seqinfo(tmp_path / "seqinfo.ini", ds.SeqInfo("v", 10, 12, 64, 48, video="video.mp4"))
    seq = ds.Sequence.open(tmp_path)
    seq_frames = list(ds.read_video_frames(tmp_path / "video.mp4"))
    assert len(seq_frames) == 12 and seq.num_frames == 12
    for k in (7, 2, 3, 12, 1, 7):  # seeks back and forth
        np.testing.assert_array_equal(seq.read_frame(k), seq_frames[k - 1])
    # the bar width encodes the index: decoded frames are where they should be
    widths = [int((f[:, :, 1].mean(axis=0) > 128).sum()) for f in seq_frames]
    assert np.all(np.abs(np.array(widths) - (4 + 4 * np.arange(12))) <= 2)


@pytest.mark.parametrize(("n_video", "seq_length", "usable"), [(8, 10, 8), (10, 6, 6)])
def test_video_length_disagrees_with_seqlength(
    tmp_path: Path, n_video: int, seq_length: int, usable: int
) -> None:
    _write_video(tmp_path / "video.mp4", n_video)
    ds.write_seqinfo(
        tmp_path / "seqinfo.ini", ds.SeqInfo("v", 10, seq_length, 64, 48, video="video.mp4")
    )
    with pytest.warns(
        UserWarning, match=f"video has {n_video} frames but .*seqLength={seq_length}"
    ):
        seq = ds.Sequence.open(tmp_path)
    assert seq.num_frames == usable and len(seq.frame_times()) == usable
    seq.read_frame(usable)
    with pytest.raises(IndexError, match="video.mp4"):
        seq.read_frame(usable + 1)


def test_video_writer_is_atomic(tmp_path: Path) -> None:
    target = tmp_path / "video.mp4"
    _write_video(target, 3)
    before = target.read_bytes()
    with pytest.raises(RuntimeError):
        with ds.VideoWriter(target, 10, (64, 48)) as vw:
            vw.write(_frame(0))
            raise RuntimeError("interrupted")
    assert target.read_bytes() == before
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]
    with pytest.raises(ValueError, match=r"frame must be \(48, 64, 3\) uint8"):
        with ds.VideoWriter(tmp_path / "w.mp4", 10, (64, 48)) as vw:
            vw.write(np.zeros((10, 10, 3), np.uint8))
    assert not (tmp_path / "w.mp4").exists()


# ------------------------------------------------------------------------------ bad input
GT_OK = "1,1,10,20,30,40,1,1,0.5\n"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (GT_OK + "2,1,10,20,30,40,1,1\n", r"gt.txt:2: row has 8 fields, expected 9 or 10"),
        (
            GT_OK + "2,1,10,abc,30,40,1,1,1\n",
            r"gt.txt:2: field 'top' \(column 4\) is not a number: 'abc'",
        ),
        (GT_OK + "2,1,10,20,,40,1,1,1\n", r"gt.txt:2: field 'width' \(column 5\) is empty"),
        (GT_OK + "\n2,1,nan,20,30,40,1,1,1\n", r"gt.txt:3: field 'left' must be a finite number"),
        (GT_OK + "2,1,10,20,30,inf,1,1,1\n", r"gt.txt:2: field 'height' must be a finite number"),
        (GT_OK + "2.5,1,10,20,30,40,1,1,1\n", r"gt.txt:2: field 'frame' must be an integer"),
        (GT_OK + "0,1,10,20,30,40,1,1,1\n", r"gt.txt:2: field 'frame' must be >= 1"),
        (GT_OK + "2,1,10,20,-3,40,1,1,1\n", r"gt.txt:2: field 'width' must be >= 0"),
        (GT_OK + "2,1,10,20,30,40,2,1,1\n", r"gt.txt:2: field 'consider' must be 0 or 1"),
        (GT_OK + "2,1,10,20,30,40,1,1,1.5\n", r"gt.txt:2: field 'visibility' must be in \[0, 1\]"),
        (
            GT_OK + "2,3,1,1,1,1,1,1,1\n1,1,1,1,1,1,1,1,1\n",
            r"gt.txt:3: fields 'frame','id': \(1, 1\) repeats line 1",
        ),
    ],
)
def test_bad_gt(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ds.read_gt(_write(tmp_path, "gt/gt.txt", text))


@pytest.mark.parametrize(
    ("name", "reader", "text", "message"),
    [
        (
            "det.txt",
            ds.read_det,
            "1,-1,1,2,3,4,0.5,-1,-1\n",
            r"det.txt:1: row has 9 fields, expected 7 or 10 or 11",
        ),
        (
            "det.txt",
            ds.read_det,
            "1,-1,1,2,3,4,nan,-1,-1,-1\n",
            r"det.txt:1: field 'score' must be a finite",
        ),
        (
            "det.txt",
            ds.read_det,
            "1,-1,1,2,3,4,1,-1,-1,-1,inf\n",
            r"det.txt:1: field 'depth_m' must be finite",
        ),
        (
            "det.txt",
            ds.read_det,
            "1,-1,1,2,3,4,1\n1,-1,1,2,3,4,x\n",
            r"det.txt:2: field 'score' \(column 7\) is not a number",
        ),
        (
            "depth.txt",
            ds.read_gt_depth,
            "1,1,0\n",
            r"depth.txt:1: field 'depth_m' must be positive",
        ),
        ("depth.txt", ds.read_gt_depth, "1,1,2\n1,1,3\n", r"depth.txt:2: fields 'frame','id'"),
        (
            "camera.json",
            ds.read_camera,
            '{"fx": 1, "fy": 1, "cx": 1}',
            r"camera.json: field\(s\) \['cy'\] missing",
        ),
        (
            "camera.json",
            ds.read_camera,
            '{"fx": 1, "fy": 1, "cx": 1, "cy": "a"}',
            r"camera.json: CameraModel.cy must be a finite",
        ),
        (
            "camera.json",
            ds.read_camera,
            '{"fx": 1,\n "fy": 1,, }',
            r"camera.json:2: not valid JSON",
        ),
        (
            "camera.json",
            ds.read_camera,
            '{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "k1": 0}',
            r"unknown field\(s\) \['k1'\]",
        ),
        (
            "seqinfo.ini",
            ds.read_seqinfo,
            "[Sequence]\nname=a\nframeRate=10\nseqLength=5\nimWidth=4\n",
            r"seqinfo.ini: \[Sequence\] lacks the key 'imheight'",
        ),
        (
            "seqinfo.ini",
            ds.read_seqinfo,
            "[Sequence]\nname=a\nframeRate=ten\nseqLength=5\nimWidth=4\nimHeight=3\n",
            r"seqinfo.ini:3: field 'framerate' is not a float: 'ten'",
        ),
        (
            "seqinfo.ini",
            ds.read_seqinfo,
            "[Sequence]\nname=a\nframeRate=0\nseqLength=5\nimWidth=4\nimHeight=3\n",
            r"seqinfo.ini: SeqInfo.frame_rate must be positive",
        ),
        (
            "seqinfo.ini",
            ds.read_seqinfo,
            "[Other]\nname=a\n",
            r"seqinfo.ini: no \[Sequence\] section",
        ),
        ("tracks.csv", ds.read_tracks_csv, "frame,track_id\n", r"tracks.csv:1: header must be"),
        (
            "tracks.csv",
            ds.read_tracks_csv,
            ",".join(ds.TRACKS_CSV_HEADER) + "\n1,1,1,1,1,1,,0.5,detected,hidden,\n",
            r"tracks.csv:2: field 'state': unknown label 'hidden'",
        ),
        (
            "tracks.csv",
            ds.read_tracks_csv,
            ",".join(ds.TRACKS_CSV_HEADER) + "\n1,1,1,x,1,1,,0.5,detected,observed,\n",
            r"tracks.csv:2: field 'top' is not a number",
        ),
        (
            "tracks.csv",
            ds.read_tracks_csv,
            ",".join(ds.TRACKS_CSV_HEADER) + "\n1,1,1,1,1,1,far,0.5,detected,observed,\n",
            r"tracks.csv:2: field 'depth_m' is not a number: 'far'",
        ),
        (
            "tracks.csv",
            ds.read_tracks_csv,
            ",".join(ds.TRACKS_CSV_HEADER) + "\n1,1,1,1,1,1,,0.5,detected,observed\n",
            r"tracks.csv:2: row has 10 fields",
        ),
    ],
)
def test_bad_files(tmp_path: Path, name: str, reader, text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        reader(_write(tmp_path, name, text))


def test_missing_required_files(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="sequence folder not found"):
        ds.Sequence.open(tmp_path / "nope")
    with pytest.raises(FileNotFoundError, match="seqinfo.ini"):
        ds.Sequence.open(tmp_path)


def test_error_propagates_from_open_naming_the_file(tmp_path: Path) -> None:
    ds.write_sequence(tmp_path, ds.SeqInfo("b", 10, 3, 32, 24))
    _write(tmp_path, "gt/gt.txt", GT_OK * 1 + "2,1,10,20,30,40,1,1,nan\n")
    with pytest.raises(ValueError, match=r"gt/gt.txt:2: field 'visibility'"):
        ds.Sequence.open(tmp_path)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"frames": [0], "tlwh": [[0, 0, 1, 1]]}, "frames must be >= 1"),
        ({"frames": [1], "tlwh": [[0, 0, np.nan, 1]]}, r"tlwh\[0\] is not finite"),
        ({"frames": [1], "tlwh": [[0, 0, -1, 1]]}, "negative width or height"),
        ({"frames": [1, 2], "tlwh": [[0, 0, 1, 1]]}, r"frames must have shape \(1,\)"),
    ],
)
def test_gt_constructor_validation(kwargs: dict, message: str) -> None:
    n = len(kwargs["tlwh"])
    with pytest.raises(ValueError, match=message):
        ds.GroundTruth(kwargs["frames"], [1] * n, kwargs["tlwh"], [1] * n, [1] * n, [1.0] * n)


def test_no_warnings_on_clean_sequence(tmp_path: Path) -> None:
    ds.write_sequence(tmp_path, ds.SeqInfo("c", 10, 3, 32, 24), gt=_gt(8))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds.Sequence.open(tmp_path)


def test_gt_frame_index_matches_mask() -> None:
    gt = _gt(40)
    perm = np.random.default_rng(RNG_SEED).permutation(40)
    shuffled = gt.subset(perm)
    for k in range(0, 13):
        rows = shuffled.rows_of_frame(k)
        np.testing.assert_array_equal(np.sort(rows), np.flatnonzero(shuffled.frames == k))
        assert len(shuffled.frame(k)) == (gt.frames == k).sum()
    np.testing.assert_array_equal(shuffled.frame_numbers, np.arange(1, 11))
    info = ds.SeqInfo("t", 4, 9, 2, 2)
    assert info.frame_time(5) == 1.0
    np.testing.assert_array_equal(info.frame_time(np.array([1, 3])), [0.0, 0.5])


@pytest.mark.filterwarnings("ignore:Operation with tuple is deprecated")  # inside motmetrics 1.4
def test_motmetrics_reads_written_gt_and_ten_column_det(tmp_path: Path) -> None:
    """MOTChallenge meaning is kept: motmetrics' own loader reads what the writers write (the
    optional 11th det column shifts motmetrics' columns, so evaluate such files through
    read_mot_file / read_det instead)."""
    import motmetrics as mm

    gt = _gt(8)
    ds.write_gt(tmp_path / "gt.txt", gt)
    df = mm.io.loadtxt(str(tmp_path / "gt.txt"), fmt="mot15-2D")
    o = np.lexsort((gt.ids, gt.frames))
    np.testing.assert_allclose(df["Width"].to_numpy(), gt.tlwh[o, 2])
    np.testing.assert_array_equal(df.index.get_level_values("Id"), gt.ids[o])
    det = ds.DetectionTable([1, 2], [[1, 2, 3, 4], [5, 6, 7, 8]], [0.9, 0.8])
    ds.write_det(tmp_path / "det.txt", det)
    df = mm.io.loadtxt(str(tmp_path / "det.txt"), fmt="mot15-2D")
    np.testing.assert_allclose(df["Confidence"].to_numpy(), [0.9, 0.8])
    np.testing.assert_allclose(df["X"].to_numpy(), [0.0, 4.0])  # motmetrics subtracts 1


def test_tracks_nan_score(tmp_path: Path) -> None:
    t = Track(1, [1], [[5, 5, 4, 4, np.nan]], [np.nan], [0], [1])
    txt, csv = ds.write_tracks(tmp_path, [t], (10, 10))
    assert txt.read_text() == "1,1,3,3,4,4,-1,-1,-1,-1\n"
    assert np.isnan(ds.read_tracks_csv(csv)[0].scores[0])


@pytest.mark.parametrize(
    ("tracks", "message"),
    [
        (
            [
                Track(1, [1], np.ones((1, 5)), [1], [0], [0]),
                Track(1, [2], np.ones((1, 5)), [1], [0], [0]),
            ],
            "unique",
        ),
        ([Track(1, [1], np.ones((1, 5)), [1], [0], [0], "a,b")], "must not contain commas"),
        ([Track(1, [1], [[np.nan, 1, 1, 1, 1]], [1], [0], [0])], "must be finite"),
    ],
)
def test_write_tracks_rejects(tmp_path: Path, tracks: list[Track], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ds.write_tracks(tmp_path, tracks, (10, 10))
    assert not (tmp_path / "tracks.txt").exists()


def test_declared_video_missing_warns_and_falls_back_to_img1(tmp_path: Path) -> None:
    ds.write_seqinfo(
        tmp_path / "seqinfo.ini", ds.SeqInfo("m", 10, 2, 64, 48, im_ext=".png", video="video.mp4")
    )
    with pytest.warns(UserWarning, match="video=video.mp4 not found$"):
        assert not ds.Sequence.open(tmp_path).has_frames
    (tmp_path / "img1").mkdir()
    cv2.imwrite(str(tmp_path / "img1" / "000001.png"), _frame(1))
    with pytest.warns(UserWarning, match="reading frames from img1/"):
        seq = ds.Sequence.open(tmp_path)
    np.testing.assert_array_equal(seq.read_frame(1), _frame(1))


def test_camera_json_north_deg_round_trips_and_unknown_keys_are_named(tmp_path) -> None:
    p = tmp_path / "camera.json"
    ds.write_camera(
        p, ds.CameraModel(800, 800, 640, 360, height_m=4.0, pitch_deg=12.0, north_deg=275.5)
    )
    cam = ds.read_camera(p)
    assert cam.north_deg == 275.5 and cam.height_m == 4.0
    p.write_text('{"fx": 800, "fy": 800, "cx": 640, "cy": 360, "north": 3}')
    with pytest.raises(ValueError, match=r"camera.json: unknown field\(s\) \['north'\]"):
        ds.read_camera(p)
    p.write_text('{"fx": 800, "fy": 800, "cx": 640, "cy": 360, "north_deg": "east"}')
    with pytest.raises(ValueError, match="north_deg must be a finite number"):
        ds.read_camera(p)
