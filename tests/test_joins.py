"""The join log (`Pipeline.joins`, joins.json) and its scoring (`trackfuse.metrics.joins`)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from trackfuse.io.joins import read_joins, write_joins
from trackfuse.metrics.joins import JoinCounts, score_joins
from trackfuse.metrics.mot import MatchTable
from trackfuse.stitch import stitch_by_phone
from trackfuse.types import Join, Source, State, Track


def _matches(rows: list[tuple[int, int, int]]) -> MatchTable:
    """MatchTable from (frame, track id, gt id) rows."""
    a = np.array(rows, np.int64).reshape(-1, 3)
    return MatchTable(frames=a[:, 0], track_ids=a[:, 1], gt_ids=a[:, 2], iou=np.ones(len(a)))


def test_score_joins_right_wrong_and_unknown() -> None:
    """Track 1 is person 7 on frames 1-10 and 21-30 (a right join at 10 -> 21), track 2 is
    person 8 then person 9 (a wrong join), track 3's later piece matches nobody (unknown)."""
    rows = [(f, 1, 7) for f in range(1, 11)] + [(f, 1, 7) for f in range(21, 31)]
    rows += [(f, 2, 8) for f in range(1, 11)] + [(f, 2, 9) for f in range(21, 31)]
    rows += [(f, 3, 5) for f in range(1, 11)]
    joins = [Join("reid", 1, 11, 10, 21, "p"), Join("phone", 2, 12, 10, 21, "q"),
             Join("motion", 3, 13, 10, 21)]  # fmt: skip
    c = score_joins(joins, _matches(rows), frame_rate=10.0)
    assert c.counts == {"reid": (1, 0, 0), "phone": (0, 1, 0), "motion": (0, 0, 1)}
    s = c.summary()
    assert (s["joins_reid"], s["joins_reid_wrong"]) == (1, 0)
    assert (s["joins_phone"], s["joins_phone_wrong"]) == (1, 1)
    assert (s["joins_motion"], s["joins_motion_unknown"]) == (0, 1)
    assert (s["joins_phone_all"], s["joins_phone_all_wrong"]) == (2, 1)
    assert (c + c).counts["phone"] == (0, 2, 0)


def test_score_joins_follows_later_offline_joins_to_the_final_id() -> None:
    """A re-identification under id 5, whose track an offline phone join later put under id
    2: the re-identification is judged on track 2 of the output. Only `piece_s` seconds of
    each piece decide it (a swap long before the join does not)."""
    rows = [(f, 2, 4) for f in range(1, 11)]  # person 4, then (the offline join) person 6
    rows += [(f, 2, 6) for f in range(21, 61)] + [(f, 2, 6) for f in range(71, 90)]
    joins = [Join("reid", 5, 9, 60, 71, "p"), Join("phone", 2, 5, 10, 21, "p")]
    c = score_joins(joins, _matches(rows), frame_rate=10.0, piece_s=3.0)
    assert c.counts == {"reid": (1, 0, 0), "phone": (0, 1, 0)}


def test_a_piece_is_judged_only_up_to_the_neighbouring_joins() -> None:
    """Person 7, then a 0.5 s piece of person 8, then person 7 again, all under one id through
    two joins: both joins are wrong (the short piece is judged on its own frames, not on the
    person 7 frames beyond the next join); a piece matched to two people equally is unknown."""
    rows = [(f, 1, 7) for f in range(1, 31)] + [(f, 1, 8) for f in range(41, 46)]
    rows += [(f, 1, 7) for f in range(51, 101)]
    joins = [Join("phone", 1, 2, 30, 41, "p"), Join("motion", 1, 3, 45, 51)]
    c = score_joins(joins, _matches(rows), frame_rate=10.0)
    assert c.counts == {"phone": (0, 1, 0), "motion": (0, 1, 0)}
    tie = [(f, 4, 1) for f in range(1, 11)] + [(f, 4, 1) for f in range(21, 23)]
    tie += [(f, 4, 2) for f in range(23, 25)]
    c = score_joins([Join("reid", 4, 5, 10, 21)], _matches(tie), frame_rate=10.0)
    assert c.counts == {"reid": (0, 0, 1)}


def test_joins_json_round_trip_and_bad_files(tmp_path) -> None:
    joins = [Join("reid", 3, 8, 40, 52, "phone_1"), Join("motion", 1, 4, 10, 30)]
    path = write_joins(tmp_path / "out" / "joins.json", joins)
    assert read_joins(path) == joins
    assert json.loads(path.read_text())[1]["phone_id"] == ""
    bad = {
        "not JSON": "[{",
        "expected a list": '{"kind": "reid"}',
        "missing field 'end_frame'": '[{"kind": "reid", "track_id": 1, "joined_id": 2, '
        '"start_frame": 5}]',
        "field 'kind'": '[{"kind": "swap", "track_id": 1, "joined_id": 2, "end_frame": 4, '
        '"start_frame": 5}]',
        "not after": '[{"kind": "reid", "track_id": 1, "joined_id": 2, "end_frame": 5, '
        '"start_frame": 5}]',
        "field 'track_id': 'a' is not an integer": '[{"kind": "reid", "track_id": "a", '
        '"joined_id": 2, "end_frame": 4, "start_frame": 5}]',
        "field 'end_frame': inf": '[{"kind": "reid", "track_id": 1, "joined_id": 2, '
        '"end_frame": Infinity, "start_frame": 5}]',
        "field 'joined_id': True": '[{"kind": "reid", "track_id": 1, "joined_id": true, '
        '"end_frame": 4, "start_frame": 5}]',
        "field 'end_frame': frames start at 1": '[{"kind": "reid", "track_id": 1, '
        '"joined_id": 2, "end_frame": 0, "start_frame": 5}]',
        "field 'phone_id'": '[{"kind": "reid", "track_id": 1, "joined_id": 2, "end_frame": 4, '
        '"start_frame": 5, "phone_id": ["a"]}]',
    }
    for why, text in bad.items():
        p = tmp_path / "bad.json"
        p.write_text(text)
        with pytest.raises(ValueError, match=why) as err:
            read_joins(p)
        assert str(p) in str(err.value)
    p.write_bytes(b"[\xff\xfe]")
    with pytest.raises(ValueError, match="not JSON") as err:
        read_joins(p)
    assert str(p) in str(err.value)


def _track(tid: int, frames: range | list[int], phone: str | None) -> Track:
    f = np.array(list(frames), np.int64)
    lay = np.column_stack([100.0 + f, np.full(len(f), 200.0), np.full(len(f), 40.0),
                           np.full(len(f), 90.0), np.full(len(f), 8.0)])  # fmt: skip
    return Track(tid, f, lay, np.ones(len(f)), np.full(len(f), State.OBSERVED, np.int8),
                 np.full(len(f), Source.DETECTED, np.int8), phone_id=phone)  # fmt: skip


def test_stitch_by_phone_logs_each_join() -> None:
    times = np.arange(200) / 10.0
    tracks = [_track(1, range(1, 21), "p"), _track(2, range(31, 51), "p"),
              _track(3, range(5, 40), None)]  # fmt: skip
    log: list = []
    out, joined = stitch_by_phone(tracks, times, 10.0, log)
    assert joined == {1} and log == [(1, 2, 20, 31)]
    assert sorted(t.id for t in out) == [1, 3]
    # a track inside the other's hidden span: two junctions, into it and out of it
    inside = [_track(1, [*range(1, 21), *range(61, 80)], "p"), _track(2, range(31, 51), "p")]
    log = []
    stitch_by_phone(inside, times, 10.0, log)
    assert log == [(1, 2, 20, 31), (1, 2, 50, 61)]


@pytest.mark.parametrize("wait", [1, 5])
def test_pipeline_logs_a_hook_reidentification(wait: int) -> None:
    """The phone matcher's (any hook's) re-identification is logged as a "reid" join: the old
    id, the young one, the old track's last observed frame and the young one's first; also
    when it comes on the very frame the young track is confirmed (wait 1)."""
    from test_relink import _run_returning_person

    from trackfuse.pipeline import Pipeline

    captured: list[Pipeline] = []
    orig = Pipeline.__init__

    def init(self, *a, **k):  # noqa: ANN001, ANN002, ANN003, ANN202
        orig(self, *a, **k)
        captured.append(self)

    Pipeline.__init__ = init  # type: ignore[method-assign]
    try:
        first, back, _ = _run_returning_person(adopt=True, wait=wait)
    finally:
        Pipeline.__init__ = orig  # type: ignore[method-assign]
    (pipe,) = captured
    (j,) = pipe.joins
    # last seen at frame 10, back (born) at frame 26
    assert (j.kind, j.track_id, j.end_frame, j.start_frame) == ("reid", next(iter(first)), 10, 26)
    assert j.joined_id != j.track_id


def test_track_writes_joins_and_evaluate_scores_them(tmp_path) -> None:
    """`trackfuse track` on a simulated campus scene with phones writes joins.json (the
    pipeline's joins, every id in it an id of the output or one it absorbed), and `trackfuse
    evaluate` scores them: the joins_* keys."""
    from trackfuse.metrics.evaluate import evaluate_folder
    from trackfuse.run import track_sequence
    from trackfuse.sim.scene import simulate_scene, write_scene

    scene = simulate_scene("campus", 1_000_006, 300, render=False)  # phone and motion joins
    folder = tmp_path / "s"
    write_scene(scene, folder, video=False)
    out = tmp_path / "run"
    track_sequence(folder, out, detector="file", infill="pdr", calibrate="off", progress=False)
    joins = read_joins(out / "joins.json")
    assert joins, "a 30 s campus scene with phones has joins"
    kinds = {j.kind for j in joins}
    assert kinds <= {"reid", "phone", "motion"}
    ids = {int(line.split(",")[1]) for line in (out / "tracks.txt").read_text().split()}
    assert all(j.end_frame < j.start_frame for j in joins)
    absorbed = {j.joined_id for j in joins if j.kind in ("phone", "motion")}
    assert {j.track_id for j in joins} <= ids | absorbed  # every id kept or absorbed
    m = evaluate_folder(folder, out).metrics()
    scored = sum(m[f"joins_{k}"] + m[f"joins_{k}_unknown"] for k in ("reid", "ghost", "phone",
                                                                          "motion"))  # fmt: skip
    assert scored == len(joins)
    assert all(isinstance(m[f"joins_{k}_wrong"], int) for k in ("reid", "phone", "motion"))
    # a stale joins.json is replaced, never left: the camera-only run's has no phone joins
    assert kinds & {"reid", "phone"}
    track_sequence(folder, out, detector="file", calibrate="off", progress=False, phones=False)
    assert all(j.kind == "motion" for j in read_joins(out / "joins.json"))


def test_join_counts_start_empty() -> None:
    s = JoinCounts().summary()
    assert s["joins_phone_all"] == 0 and set(s) >= {"joins_reid", "joins_motion_wrong"}


def test_joins_experiment_table_and_arguments(tmp_path, capsys) -> None:
    """`python -m trackfuse.experiments.joins`: the rows' table, and clear errors for seeds
    outside the test split and sequence folders without ground truth."""
    from trackfuse.experiments import joins as J

    m = {"HOTA": 0.5, "IDF1": 0.6, "IDSW": 12, "phone_IDP": 0.8, "owner_phone_recall": 0.4,
         "joins_reid": 5, "joins_reid_wrong": 2, "joins_phone": 3, "joins_phone_wrong": 0,
         "joins_motion": 4, "joins_motion_wrong": 1}  # fmt: skip
    md = J.markdown({"before": m, "default": m}, "python -m trackfuse.experiments.joins", "x")
    assert "| before | 0.5000 | 0.6000 | 12 | 0.8000 | 0.4000 | 3 / 2 | 3 / 0 | 3 / 1 |" in md
    assert [name for name, _ in J.ROWS] == ["before", "default"]
    with pytest.raises(SystemExit):
        J.main(["--out", str(tmp_path), "--seeds", "5-6"])
    assert "seeds >= 2000000" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        J.main(["--out", str(tmp_path), "--sequences", str(tmp_path)])
    assert "no gt/gt.txt" in capsys.readouterr().err


def test_joins_experiment_rows_from_repeated_set(tmp_path) -> None:
    """`--set` repeated: the defaults plus one row per --set, each in its own folder; the
    phone labels' rule changes the identity figures, not the tracking."""
    import json

    from trackfuse.experiments import joins as J
    from trackfuse.experiments.outofview import scene_folder

    _, folder = scene_folder(tmp_path / "w", "campus", 1000000, 200)
    out = tmp_path / "out"
    assert J.main(["--out", str(out), "--sequences", str(folder),
                   "--set", "paths.label_windows=false",
                   "--set", "paths.window_track_accept=0"]) == 0  # fmt: skip
    rows = json.loads((out / "joins.json").read_text())["rows"]
    assert list(rows) == ["default", "paths.label_windows=false", "paths.window_track_accept=0"]
    assert {
        (out / d / folder.name / "tracks.txt").is_file() for d in ("default", "set", "set-2")
    } == {True}
    a, b = rows["default"], rows["paths.label_windows=false"]
    assert a["HOTA"] == b["HOTA"] and a["IDSW"] == b["IDSW"]
