"""Phone ghosts (`trackfuse.relink`): dead reckoning of hidden phone owners and the young
tracks they re-link; `Tracker.relink` and the pipeline's use of it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trackfuse.geometry import CameraModel
from trackfuse.relink import GhostRelinker, RelinkConfig
from trackfuse.tracker import Tracker, TrackerConfig
from trackfuse.types import Detections

CAM = CameraModel(fx=1000.0, fy=1000.0, cx=640.0, cy=360.0, height_m=3.0, pitch_deg=8.0)
SIZE = (1280.0, 720.0)


def _box_at(rl: GhostRelinker, x: float, z: float) -> np.ndarray:
    """A layout whose feet land at ground (x, z): found by search over the image."""
    from trackfuse.geometry import ground_to_image

    u, v, _ = ground_to_image(np.array([x]), np.array([z]), np.array([0.0]), CAM)
    h = 1.7 * CAM.fy / z
    return np.array([float(u[0]), float(v[0]) - h / 2, 0.4 * h, h, z])


def _walking_ghost(bearing: float = 90.0, t_end: float = 5.0) -> GhostRelinker:
    rl = GhostRelinker(CAM, SIZE)
    # seen walking right at 1.2 m/s for 2 s, the last box (x = 6 m, z = 10 m) at the right
    # border
    ts = np.linspace(0.0, 2.0, 21)
    xs = 3.6 + 1.2 * ts
    seen = np.array([_box_at(rl, x, 10.0) for x in xs])
    assert rl.at_edge(seen[-1:])[0] and not rl.at_edge(seen[:1])[0]
    rl.start(7, "p1", 2.0, seen, ts)
    for t in np.arange(2.1, t_end + 1e-9, 0.1):
        rl.advance(float(t), {"p1": (bearing, 3.0)})
    return rl


def test_a_ghost_walks_along_the_bearing_and_grows_uncertain() -> None:
    rl = _walking_ghost(bearing=90.0, t_end=5.0)
    g = rl.ghosts[7]
    start = rl.ground(np.array([_box_at(rl, 6.0, 10.0)]))[0]
    assert g.speed == pytest.approx(1.2, abs=0.15)  # from the seen boxes
    # 3 s to the right at the seen speed, z unchanged
    assert g.pos[0] - start[0] == pytest.approx(3 * g.speed, abs=0.6)
    assert g.pos[1] == pytest.approx(start[1], abs=0.6)
    assert g.sigma > rl.config.sigma0_m
    assert g.blind_s == 0.0 and g.bearing == 90.0


def test_no_ghost_for_a_track_hidden_inside_the_image() -> None:
    rl = GhostRelinker(CAM, SIZE)
    box = _box_at(rl, 0.0, 10.0)  # image centre
    rl.start(3, "p1", 1.0, box[None], np.array([1.0]))
    assert rl.ghosts == {}


def test_no_ghost_for_a_track_whose_phone_evidence_is_weak() -> None:
    rl = _walking_ghost(t_end=2.0)
    seen = np.array([_box_at(rl, 6.0, 10.0)])
    rl.start(8, "p2", 2.0, seen, np.array([2.0]), evidence=rl.config.min_evidence - 1.0)
    assert 8 not in rl.ghosts
    rl.start(8, "p2", 2.0, seen, np.array([2.0]), evidence=rl.config.min_evidence + 1.0)
    assert rl.ghosts[8].evidence == rl.config.min_evidence + 1.0


def test_a_ghost_without_bearing_grows_as_a_disk_and_counts_blind_seconds() -> None:
    rl = _walking_ghost(bearing=90.0, t_end=2.0)
    rl.advance(4.0, {})
    g = rl.ghosts[7]
    assert g.blind_s == pytest.approx(2.0)
    assert g.sigma >= rl.config.sigma0_m + 2.0 * g.speed - 1e-9


def test_a_ghost_dies_after_max_age() -> None:
    rl = _walking_ghost(t_end=3.0)
    rl.advance(2.0 + rl.config.max_age_s + 0.1, {})
    assert rl.ghosts == {}


def _young_at(rl: GhostRelinker, x: float, z: float) -> np.ndarray:
    return _box_at(rl, x, z)[None]


def test_match_takes_the_one_young_track_in_the_gate() -> None:
    rl = _walking_ghost(bearing=-90.0, t_end=6.0)  # walked out right, then back left
    g = rl.ghosts[7]
    lay = _young_at(rl, float(g.pos[0]) + 0.3, float(g.pos[1]))
    args = (np.array([12]), np.array([5.5]), lay, [""], {7})
    assert rl.match(*args, young_heading_deg=np.array([-80.0])) == {12: 7}
    assert 7 not in rl.ghosts and len(rl.events) == 1
    assert rl.events[0][1:3] == (12, 7)


@pytest.mark.parametrize(
    "why",
    ["far", "born_before_exit", "other_phone", "not_candidate", "wrong_way", "unknown_way",
     "not_at_edge", "range", "ambiguous", "rival", "phone_margin", "pace"],
)  # fmt: skip
def test_match_refuses(why: str) -> None:
    rl = _walking_ghost(bearing=-90.0, t_end=6.0)
    g = rl.ghosts[7]
    x, z = float(g.pos[0]) + 0.3, float(g.pos[1])
    ids, first_t, phones, cands = np.array([12]), np.array([5.5]), [""], {7}
    lay = _young_at(rl, x, z)
    heading = np.array([-80.0])
    edge, rz, others, margin = None, None, None, {"p1": np.array([5.0])}
    speed = np.array([g.speed])
    if why == "far":
        lay = _young_at(rl, x - 6.0, z)
    elif why == "born_before_exit":
        first_t = np.array([1.0])
    elif why == "other_phone":
        phones = ["p2"]
    elif why == "not_candidate":
        cands = {8}
    elif why == "wrong_way":
        heading = np.array([90.0])
    elif why == "unknown_way":
        heading = np.array([math.nan])
    elif why == "not_at_edge":
        edge = np.array([False])
    elif why == "range":
        rz = {"p1": np.array([9.0])}
    elif why == "ambiguous":  # two young tracks in the gate: wait
        ids, first_t, phones = np.array([12, 13]), np.array([5.5, 5.6]), ["", ""]
        lay = np.concatenate([lay, _young_at(rl, x - 0.5, z)])
        heading = np.array([-80.0, -85.0])
    elif why == "rival":  # a track born after the exit, too old for a re-link, in the gate
        others = (np.array([12, 30]), np.array([5.5, 3.0]),
                  np.concatenate([lay, _young_at(rl, x + 0.5, z)]))  # fmt: skip
    elif why == "phone_margin":  # the phone does not favour the young track yet
        margin = {"p1": np.array([rl.config.min_margin - 0.5])}
    elif why == "pace":  # a stranger on the same path, at another speed
        speed = np.array([g.speed + 2 * rl.config.max_speed_diff_mps])
    if why == "ambiguous":
        margin = {"p1": np.array([5.0, 5.0])}
        speed = np.array([g.speed, g.speed])
    out = rl.match(ids, first_t, lay, phones, cands, edge, rz, heading, others, margin, speed)
    assert out == {}
    assert 7 in rl.ghosts  # kept for a later frame


def test_walking_follows_the_phone_bounce() -> None:
    rl = GhostRelinker(CAM, SIZE)
    imu = np.full((1, 19), np.nan)
    imu[0, 9:12] = [0.0, 0.0, 9.81]  # gravity up, no linear acceleration: standing
    imu[0, 12:15] = 0.0
    imu[0, 0:3] = [0.0, 0.0, 9.81]
    for k in range(20):
        rl.observe_phones(0.1 * k, ["p1"], imu)
    assert rl.walking("p1") == 0.0
    assert rl.walking("unknown") == 1.0


def test_relink_config_bounds() -> None:
    with pytest.raises(ValueError, match="gate_sigmas"):
        RelinkConfig(gate_sigmas=-1.0)


# -- Tracker.relink ---------------------------------------------------------------------------
def _det(x: float) -> Detections:
    box = np.array([[x - 20.0, 250.0, x + 20.0, 350.0]])
    return Detections(box, np.array([0.9]), np.array([0]), np.array([8.0]))


def test_tracker_relink_renames_a_young_track_and_checks_its_arguments() -> None:
    tr = Tracker(TrackerConfig(track_buffer_s=0.3), frame_rate=10.0, image_size=SIZE)
    for k in range(10):  # person A, then gone
        tr.update(_det(100.0 + 5 * k), None, 0.1 * k)
    old = int(tr.snapshot().ids[0])
    for k in range(10, 25):
        tr.update(Detections.empty(), None, 0.1 * k)
    for k in range(25, 29):  # someone at another place
        tr.update(_det(900.0), None, 0.1 * k)
    young = tr.young_tracks(1.0)
    assert len(young) == 1
    new = int(young.ids[0])
    assert old in set(tr.reid_candidates().ids.tolist())
    with pytest.raises(ValueError, match="not a candidate"):
        tr.relink({new: 999})
    with pytest.raises(ValueError, match="not a young track"):
        tr.relink({old: new})
    tr.relink({new: old}, 1.0)
    assert tr.resolve_id(new) == old
    ft = tr.update(_det(900.0), None, 2.9)
    assert ft.ids.tolist() == [old]
    assert len(tr.young_tracks(1.0)) == 0  # re-identified once


# -- the pipeline -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def returning_scene(tmp_path_factory: pytest.TempPathFactory):  # noqa: ANN201
    """(scene, folder): a simulated random-north campus scene (a tune-split seed, 45 s) where
    phone owners walk out of the image and come back."""
    import dataclasses

    from trackfuse.sim.corpus import north_offset_deg
    from trackfuse.sim.scene import SimConfig, simulate_scene, write_scene

    seed = 1_000_003
    base = SimConfig()
    cfg = dataclasses.replace(
        base, sensors=dataclasses.replace(base.sensors, north_offset_deg=north_offset_deg(seed))
    )
    scene = simulate_scene("campus", seed, 450, render=False, config=cfg)
    folder = tmp_path_factory.mktemp("relink") / "s"
    write_scene(scene, folder, video=False)
    return scene, folder


def test_a_person_back_in_view_takes_their_old_id_online(returning_scene) -> None:
    """A simulated random-north campus scene (a tune-split seed) where phone owners walk out
    of the image and come back: the ghosts re-link the right person (checked against the
    simulator's identities), and at least as many returning people carry their old id in
    the per-frame results as without them."""
    import warnings

    from trackfuse.experiments import outofview as ov
    from trackfuse.io.datasets import Sequence
    from trackfuse.run import build_pipeline, heading_camera

    scene, folder = returning_scene
    relinked = {}
    for on in (True, False):
        seq = Sequence.open(folder)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                pipe = build_pipeline(seq, detector="file", infill="pdr", calibrate="off",
                                      relink_ghosts=on)  # fmt: skip
                results, _ = ov.run_collect(pipe, seq)
            by_frame = ov._results_by_frame(results)
            spells = ov.score_run(scene, by_frame, heading_camera(seq))
        finally:
            seq.close()
        relinked[on] = sum(bool(s.get("relinked")) for s in spells["spells"])
        assert (pipe._relinker is not None) == on
        assert bool(pipe.ghost_relinks) == on
        if on:
            assert {"t", "young", "old", "distance_m"} <= set(pipe.ghost_relinks[0])
            assert pipe._relinker.events  # (time, young id, old id, metres, sigma, age)
            assert all(ev[2] < ev[1] for ev in pipe._relinker.events)  # an older id
            verdicts = [e["verdict"] for e in ov.relink_events(scene, by_frame,
                                                               pipe._relinker.events)]  # fmt: skip
            from trackfuse.types import State

            assert all(len(set(r.ids.tolist())) == len(r.ids) for r in results)  # one row per id
            for ev in pipe.ghost_relinks:  # the re-link frame shows the person, detected
                r = next(r for r in results if abs(r.t - ev["t"]) < 1e-6)
                j = r.ids.tolist().index(ev["old"])
                assert r.states[j] == State.OBSERVED
            assert verdicts and set(verdicts) == {"right"}
    assert relinked[True] >= max(1, relinked[False])


def test_track_sequence_writes_the_relinks(returning_scene, tmp_path) -> None:
    """`track_sequence(relink_ghosts=True)` (`trackfuse track --relink-ghosts`) writes
    relinks.json beside tracks.txt: `Pipeline.ghost_relinks`, each an old id in tracks.txt."""
    import json

    from trackfuse.run import track_sequence

    _, folder = returning_scene
    track_sequence(folder, tmp_path / "on", detector="file", infill="pdr", calibrate="off",
                   progress=False, relink_ghosts=True)  # fmt: skip
    doc = json.loads((tmp_path / "on" / "relinks.json").read_text())
    ids = {int(line.split(",")[1]) for line in (tmp_path / "on" / "tracks.txt").read_text().split()}
    assert doc["relinks"] and all(r["old"] in ids and r["young"] not in ids for r in doc["relinks"])
    track_sequence(folder, tmp_path / "off", detector="file", infill="pdr", calibrate="off",
                   progress=False)  # fmt: skip
    assert not (tmp_path / "off" / "relinks.json").exists()


class _ReidLater:
    """An identity hook that gives a young track the oldest candidate's id after `wait` calls
    (as the phone matcher does once the young track's evidence is in)."""

    def __init__(self, wait: int = 5) -> None:
        self.wait = wait

    def on_frame(self, snapshot, phones):  # noqa: ANN001, ANN201
        return None

    def reidentify(self, new_tracks, candidates):  # noqa: ANN001, ANN201
        ok = candidates.last_t < new_tracks.first_t[0]
        if not len(new_tracks) or not ok.any():
            return {}
        self.wait -= 1
        if self.wait > 0:
            return {}
        return {int(new_tracks.ids[0]): int(candidates.ids[np.flatnonzero(ok)[0]])}


def _run_returning_person(adopt: bool, wait: int = 5) -> tuple[set[int], set[int], list]:
    from trackfuse.pipeline import Pipeline, PipelineConfig

    tr = Tracker(TrackerConfig(track_buffer_s=0.3), frame_rate=10.0, image_size=SIZE)
    pipe = Pipeline(None, tr, _ReidLater(wait), None, config=PipelineConfig(lag_frames=10))
    if not adopt:
        pipe._adopt = lambda *a, **k: None  # type: ignore[method-assign]
    results = []
    for k in range(10):
        results.append(pipe.step(_det(100.0 + 5 * k), None, 0.1 * k))
    for k in range(10, 25):
        results.append(pipe.step(Detections.empty(), None, 0.1 * k))
    for k in range(25, 40):
        results.append(pipe.step(_det(900.0), None, 0.1 * k))
    results += pipe.flush()
    final = [r for r in results if r.final and r.frame > 0]
    first_ids = {int(i) for r in final if r.frame <= 10 for i in r.ids}
    back_ids = {int(i) for r in final if r.frame > 25 for i in r.ids}
    return first_ids, back_ids, final


def test_a_hook_reidentification_renames_the_frames_not_emitted_yet() -> None:
    """The matcher's (any hook's) re-identification of a young track within the lag renames
    its rows in the frames the pipeline has not emitted: the person's first boxes back carry
    the old id in the per-frame results (without the renaming, the young id would show)."""
    first_ids, back_ids, final = _run_returning_person(adopt=True)
    assert len(first_ids) == 1 and back_ids == first_ids
    assert all(len(set(r.ids.tolist())) == len(r.ids) for r in final)  # one row per id
    first_ids, back_ids, _ = _run_returning_person(adopt=False)
    assert back_ids != first_ids  # the young id was live for the frames the hook waited
