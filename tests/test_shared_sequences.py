"""Every real MOTChallenge sequence in ../shared/data opens and reports the expected counts.

Expected values were counted independently of trackfuse with coreutils/awk
(`grep -c .`, `cut -d, -f2 | sort -u | wc -l`); the pedestrian counts of MOT17 are TrackEval's
GT_Dets (shared/data/PROVENANCE.md). Skipped, with a reason, when ../shared/data is absent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from trackfuse.io import datasets as ds

# name: (seqLength, gt rows, distinct gt ids, det rows or None)
EXPECTED = {
    "ADL-Rundle-6": (525, 5009, 24, None),
    "ADL-Rundle-8": (654, 6783, 28, None),
    "ETH-Bahnhof": (1000, 7670, 223, None),
    "ETH-Pedcross2": (837, 6758, 151, None),
    "ETH-Sunnyday": (354, 1901, 30, 1123),
    "KITTI-13": (340, 929, 42, 1040),
    "KITTI-17": (145, 782, 9, 552),
    "PETS09-S2L1": (795, 4650, 19, 5578),
    "TUD-Campus": (71, 359, 8, 322),
    "TUD-Stadtmitte": (179, 1156, 10, 1129),
    "Venice-2": (600, 7141, 26, 7313),
    "MOT17-02-FRCNN": (600, 30003, 83, None),
    "MOT17-04-FRCNN": (1050, 108005, 141, None),
    "MOT17-05-FRCNN": (837, 8013, 156, None),
    "MOT17-09-FRCNN": (525, 10411, 64, None),
    "MOT17-10-FRCNN": (654, 17450, 73, None),
    "MOT17-11-FRCNN": (900, 10617, 91, None),
    "MOT17-13-FRCNN": (750, 20202, 188, None),
    "MOT20-01": (429, 26647, 90, None),
}
# consider == 1 and class == 1 (TrackEval GT_Dets for MOT17; awk for MOT20-01)
PEDESTRIANS = {
    "MOT17-02-FRCNN": 18581,
    "MOT17-04-FRCNN": 47557,
    "MOT17-05-FRCNN": 6917,
    "MOT17-09-FRCNN": 5325,
    "MOT17-10-FRCNN": 12839,
    "MOT17-11-FRCNN": 9436,
    "MOT17-13-FRCNN": 11642,
    "MOT20-01": 19870,
}
# MOT15: rows with consider == 1 (awk '$7==1'; TrackEval's copies mark some rows 0)
MOT15_CONSIDERED = {
    "ADL-Rundle-6": 5009, "ADL-Rundle-8": 6783, "ETH-Bahnhof": 5415, "ETH-Pedcross2": 6263,
    "ETH-Sunnyday": 1858, "KITTI-13": 762, "KITTI-17": 683, "PETS09-S2L1": 4476,
    "TUD-Campus": 359, "TUD-Stadtmitte": 1156, "Venice-2": 7141,
}  # fmt: skip
# MOT15-SORT-FRCNN-det: rows of det/det.txt
SORT_DET_ROWS = {
    "ADL-Rundle-6": 4325, "ADL-Rundle-8": 5203, "ETH-Bahnhof": 6209, "ETH-Pedcross2": 4600,
    "ETH-Sunnyday": 2176, "KITTI-13": 945, "KITTI-17": 592, "PETS09-S2L1": 4359,
    "TUD-Campus": 321, "TUD-Stadtmitte": 951, "Venice-2": 5466,
}  # fmt: skip

BENCHMARKS = ("MOT15", "MOT17", "MOT20")


def _sequences(shared: Path) -> list[Path]:
    return sorted(p for b in BENCHMARKS for p in (shared / b / "train").glob("*") if p.is_dir())


def test_all_expected_sequences_present(shared_data: Path) -> None:
    names = {p.name for p in _sequences(shared_data)}
    assert set(EXPECTED) <= names, f"missing: {sorted(set(EXPECTED) - names)}"


def test_every_sequence_folder_opens(shared_data: Path) -> None:
    """Whatever else lies under the benchmarks' train folders opens too, with sane counts."""
    for path in _sequences(shared_data):
        seq = ds.Sequence.open(path)
        assert seq.num_frames > 0, path
        if seq.gt is not None:
            assert 0 < len(seq.gt) and seq.gt.frames.max() <= seq.num_frames, path


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_sequence_opens_with_expected_counts(shared_data: Path, name: str) -> None:
    path = next(p for p in _sequences(shared_data) if p.name == name)
    seq = ds.Sequence.open(path)
    seq_length, rows, n_ids, det_rows = EXPECTED[name]
    assert seq.info.name == name and seq.info.seq_length == seq_length
    assert seq.num_frames == seq_length and seq.info.frame_rate > 0
    gt = seq.gt
    assert gt is not None and len(gt) == rows
    assert len(np.unique(gt.ids)) == n_ids
    assert gt.frames.min() >= 1 and gt.frames.max() <= seq_length
    assert (gt.tlwh[:, 2:] > 0).all()
    if name in PEDESTRIANS:
        assert int((gt.consider & (gt.classes == 1)).sum()) == PEDESTRIANS[name]
        assert np.isfinite(gt.visibility).all() and gt.visibility.max() <= 1
    if path.parent.parent.name == "MOT15":  # 10-column MOT15 form
        assert (gt.classes == -1).all() and np.isnan(gt.visibility).all()
        assert int(gt.evaluated.sum()) == MOT15_CONSIDERED[name]
    if det_rows is None:
        assert seq.det is None
    else:
        assert seq.det is not None and len(seq.det) == det_rows
        assert seq.det.frames.max() <= seq_length and np.isnan(seq.det.depth).all()
        total = sum(len(seq.det.frame(k)) for k in range(1, seq_length + 1))
        assert total == det_rows
    assert seq.phones() is None and seq.owners is None
    assert not seq.has_frames  # annotations only: no img1/ in shared/data
    summary = seq.summary()
    assert (summary["frames"], summary["gt_boxes"], summary["gt_ids"]) == (seq_length, rows, n_ids)
    assert summary["det_boxes"] == (det_rows or 0) and summary["phones"] == 0
    assert repr(seq).startswith(f"Sequence({name!r}, frames={seq_length},")


def test_tud_campus_details(shared_data: Path) -> None:
    seq = ds.Sequence.open(shared_data / "MOT15" / "train" / "TUD-Campus")
    assert seq.info == ds.SeqInfo("TUD-Campus", 25, 71, 640, 480, "img1", ".jpg")
    first = seq.gt.frame(1)
    np.testing.assert_array_equal(first.tlwh[0], [399, 182, 121, 229])
    d1 = seq.det.frame(1)
    assert len(d1) == 7 and d1.scores[0] == pytest.approx(42.848)  # MOT15 scores are 0-100
    assert seq.frame_time(26) == pytest.approx(1.0)


@pytest.mark.parametrize("name", sorted(SORT_DET_ROWS))
def test_sort_frcnn_detections(shared_data: Path, name: str) -> None:
    det = ds.read_det(shared_data / "MOT15-SORT-FRCNN-det" / "train" / name / "det" / "det.txt")
    seq_length = EXPECTED[name][0]
    assert len(det) == SORT_DET_ROWS[name]
    assert det.frames.min() >= 1 and det.frames.max() <= seq_length
    assert ((det.scores >= 0) & (det.scores <= 1)).all()


def test_read_mot_file_on_tracker_output_and_motmetrics_files(shared_data: Path) -> None:
    ref = shared_data / "TrackEval-reference-MOT17" / "trackers" / "mot_challenge" / "MOT17-train"
    files = sorted(ref.glob("*/data/MOT17-02-FRCNN.txt"))
    assert files, f"no tracker output under {ref}"
    frames, ids, tlwh, scores = ds.read_mot_file(files[0])
    assert len(frames) == 16688 and frames.max() <= 600 and tlwh.shape == (16688, 4)
    for seq in ("TUD-Campus", "TUD-Stadtmitte"):
        for f in ("gt.txt", "test.txt"):
            fr, i, b, s = ds.read_mot_file(shared_data / "py-motmetrics" / seq / f)
            assert len(fr) > 0 and fr.min() >= 1


def test_real_video_as_sequence_frames(shared_data: Path, tmp_path: Path) -> None:
    """A sequence folder whose video.mp4 is a real clip (linked, not copied): random access
    equals sequential decoding, and seqLength larger than the clip is clamped with a warning."""
    clip = shared_data / "videos" / "mmtracking_demo_8f.mp4"
    (tmp_path / "video.mp4").symlink_to(clip)
    ds.write_seqinfo(
        tmp_path / "seqinfo.ini", ds.SeqInfo("demo", 3, 10, 1920, 1080, video="video.mp4")
    )
    with pytest.warns(UserWarning, match="video has 8 frames but seqinfo.ini says seqLength=10"):
        seq = ds.Sequence.open(tmp_path)
    assert seq.num_frames == 8
    frames = list(ds.read_video_frames(clip))
    assert len(frames) == 8 and frames[0].shape == (1080, 1920, 3)
    for k in (8, 1, 5, 6):
        np.testing.assert_array_equal(seq.read_frame(k), frames[k - 1])
    with pytest.raises(IndexError, match="video.mp4: frame 9 out of range 1..8"):
        seq.read_frame(9)
