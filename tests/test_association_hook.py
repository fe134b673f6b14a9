"""PhoneMatcher as the tracker's identity hook: phones ride along with tracks, and a person
hidden far longer than the track buffer comes back under the old id."""

from __future__ import annotations

import numpy as np
from test_association_matcher import CAM, FPS, synth_scene

from trackfuse import boxes as bx
from trackfuse.association.matcher import MatcherConfig, PhoneMatcher
from trackfuse.tracker import IdentityHook, Tracker, TrackerConfig
from trackfuse.types import Detections


def test_phone_matcher_is_an_identity_hook():
    m = PhoneMatcher(MatcherConfig(), camera=CAM, image_size=(1280, 720), frame_rate=FPS)
    assert isinstance(m, IdentityHook)


def test_tracker_with_phone_matcher_reidentifies_after_long_occlusion():
    """The mechanism, at a low evidence threshold: the default `reid_score` (20) is reached
    here only after the tracker's 2 s re-identification window, and leaves the join to the
    offline phone stitching (docs/phone-identity.md, "Joins")."""
    scene = synth_scene(n_people=3, seconds=30, seed=21)
    scene.visible[:] = True
    gap = (100, 200)  # person 0 hidden for 10 s; the track buffer is 1 s
    matcher = PhoneMatcher(
        MatcherConfig(reid_score=3.0), camera=CAM, image_size=(1280, 720), frame_rate=FPS
    )
    tracker = Tracker(
        TrackerConfig(track_buffer_s=1.0),
        image_size=(1280, 720),
        frame_rate=FPS,
        identity_hook=matcher,
    )
    id_of_person0 = []
    phone_of_id: dict[int, str] = {}
    for k in range(len(scene.t)):
        people = [i for i in range(3) if not (i == 0 and gap[0] <= k < gap[1])]
        lay = scene.layouts[people, k]
        dets = Detections(bx.layout_to_xyxy(lay), np.full(len(people), 0.9), depth=lay[:, 4])
        out = tracker.update(dets, scene.phone_frame(k), t=scene.t[k])
        for tid, pid in zip(out.ids.tolist(), out.phone_ids.tolist()):
            if pid:
                phone_of_id[tid] = pid
        if 0 in people and len(out):
            # the track whose box is person 0's
            obs = out.observed
            d = np.linalg.norm(obs.layouts[:, :2] - scene.layouts[0, k, :2], axis=1)
            if len(d) and d.min() < 5:
                id_of_person0.append((k, int(obs.ids[np.argmin(d)])))
    before = {tid for k, tid in id_of_person0 if k < gap[0]}
    after = {tid for k, tid in id_of_person0 if k >= gap[1] + 25}
    assert len(before) == 1
    assert after == before  # the same id after a 10 s absence
    assert phone_of_id[before.pop()] == "phone00"
