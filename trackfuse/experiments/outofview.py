"""The out-of-view task measured: a phone owner walks out of the image and (maybe) back in.

    python -m trackfuse.experiments.outofview --out DIR [--seeds 2000000-2000004]
        [--presets campus,crowd] [--frames 900] [--work DIR] [--infill pdr]

(the defaults: ten 90 s scenes, about 5 minutes on one core)

On simulated random-north test scenes (seeds >= 2000000, the test split's; each scene's phones
get their own north, `trackfuse.sim.corpus.north_offset_deg`, as `simulate-corpus
--random-north`) the whole pipeline runs with phones and `--infill pdr` (or `--infill`'s filler)
(`trackfuse.run.build_pipeline` on det.txt, as `trackfuse.compare.run_config`), in three rows:

- extension off: `PipelineConfig.extend_hidden=False` (no online extension; the offline
  stitching still fills the gap of a person re-identified after coming back);
- extension, no heading: `heading_bearing=False` (the PDR filler's gyroscope fit alone);
- extension + heading: `heading_bearing=True` (each matched window also carries its phone's
  calibrated direction of walking, `trackfuse.heading`, and extensions stop at the spread
  gate `heading_max_spread_frac`);
- extension + heading + ghosts: `relink_ghosts=True` as well (`trackfuse.relink`: a phone
  owner lost at the image's edge is dead-reckoned on the ground, and a track born where they
  come back takes their id at once). Each of its re-links is scored against the
  simulator's identities (`relink_events`: the person of the old id's boxes before the exit
  against the person of the young track's boxes after).

Truth is the simulator's own (`trackfuse.sim.simulate_scene` in memory; gt.txt has no rows
for people outside the image): each person's ground position (the body's centre, level frame
of the camera: x right, z forward, metres) and in-view flag per frame. For every phone owner
and every spell outside the image that follows a frame in view, the track that followed the
person when they left (the output track whose box overlaps the person's ground-truth box by
IoU >= 0.5 at the latest in-view frame of the last second before the spell) is scored:

- while out of view: its predicted boxes' feet through the ground plane (`trackfuse.heading.
  track_ground`, camera.json) against the truth, metres, by seconds since the person's last
  in-view frame; and the share of out-of-view frames that have a predicted box of that track
  (coverage; a detected box with that id is someone else, counted apart). A box's feet lie
  at the front of the body, so even a perfect box is off by about the body's radius (0.25 m);
- at re-entry (the first frame back in view): the IoU of that track's box with the person's
  ground-truth box there (0 without a box), and whether the person's first detected box
  after re-entry (IoU >= 0.5, within `RELINK_S`) carries the same track id (re-linked).

Also reported per row: the compare columns (`trackfuse.compare.evaluate_tracks`, combined over
the scenes as TrackEval does: HOTA, IDF1, IDSW, occluded recall and IoU on short and long
gaps) and the pipeline's frames per second; and for the heading row the end-of-run bearing's
error (`Pipeline.heading_calibration`) against the owner's true direction of walking over
the frames the owner walks (speed above 0.5 m/s).

Writes DIR/outofview.md, DIR/outofview.json (atomically) and DIR/outofview.png (error against
seconds out of view, per row). Scenes are cached under --work (default DIR/scenes).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from trackfuse import boxes as bx
from trackfuse.io.atomic import atomic_path, atomic_write_text

__all__ = [
    "BINS_S",
    "ROWS",
    "add_scene_arguments",
    "check_infill",
    "check_scene_options",
    "exit_spells",
    "level_positions",
    "main",
    "run_scene",
    "scene_folders",
    "summarise",
    "true_bearing_deg",
]

F64 = NDArray[np.float64]
PRESETS = ("campus", "crowd")
#: (name, PipelineConfig overrides) of the rows
ROWS: tuple[tuple[str, dict[str, bool]], ...] = (
    ("extension off", {"extend_hidden": False, "heading_bearing": False, "relink_ghosts": False}),
    (
        "extension, no heading",
        {"extend_hidden": True, "heading_bearing": False, "relink_ghosts": False},
    ),
    (
        "extension + heading",
        {"extend_hidden": True, "heading_bearing": True, "relink_ghosts": False},
    ),
    (
        "extension + heading + ghosts",
        {"extend_hidden": True, "heading_bearing": True, "relink_ghosts": True},
    ),
)
#: bins of seconds since the last in-view frame
BINS_S: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0, 5.0, 10.0, math.inf)
#: seconds after re-entry within which the person's first detected box decides re-linking
RELINK_S = 3.0
#: IoU for "this box is this person"
MATCH_IOU = 0.5
#: true speed (m/s) above which an owner counts as walking for the bearing error
WALK_MPS = 0.5
#: bins with fewer predicted boxes than this show no error (table) and no point (plot)
MIN_BOXES = 20


# -- truth -----------------------------------------------------------------------------------------
def level_positions(scene: Any) -> F64:  # noqa: ANN401
    """(F, N, 2) every person's ground position at the frame times in the (still) camera's
    level frame: x right, z forward, metres from the point below the camera."""
    cam = scene.world.camera
    if not cam.is_static:
        raise ValueError("level_positions needs a still camera (campus, crowd)")
    yaw = float(cam.yaw[0])
    d = scene.world.frame_positions() - cam.position[0, :2]
    right = np.array([math.sin(yaw), -math.cos(yaw)])
    fwd = np.array([math.cos(yaw), math.sin(yaw)])
    return np.stack([d @ right, d @ fwd], -1)


def true_bearing_deg(scene: Any, span_s: float = 0.5) -> tuple[F64, F64]:  # noqa: ANN401
    """(F, N) each person's true direction of walking (degrees clockwise from the optical axis,
    the track-bearing convention of trackfuse.heading) and speed (m/s), from the displacement
    over `span_s` centred on each frame; NaN bearing where the person stands."""
    pos = level_positions(scene)
    t = scene.world.frame_times()
    k = max(1, int(round(span_s / 2 * scene.world.frame_rate)))
    lo = np.clip(np.arange(len(t)) - k, 0, len(t) - 1)
    hi = np.clip(np.arange(len(t)) + k, 0, len(t) - 1)
    d = pos[hi] - pos[lo]
    dt = np.maximum(t[hi] - t[lo], 1e-9)[:, None]
    speed = np.hypot(d[..., 0], d[..., 1]) / dt
    with np.errstate(invalid="ignore"):
        bearing = np.where(speed > 0.05, np.degrees(np.arctan2(d[..., 0], d[..., 1])), np.nan)
    return bearing, speed


def exit_spells(in_view: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Spells out of view that follow an in-view frame: (a, b) 0-based frames, the person out
    of view on a..b-1 and in view at a-1; b is the re-entry frame, or len(in_view) when the
    person never comes back."""
    v = np.asarray(in_view, bool)
    d = np.diff(np.r_[1, v.astype(np.int8), 1])
    starts, ends = np.flatnonzero(d == -1), np.flatnonzero(d == 1)
    return [(int(a), int(b)) for a, b in zip(starts, ends) if a > 0 and v[:a].any()]


# -- one run ---------------------------------------------------------------------------------------
def _boxes_by_frame(tracks: list[Any]) -> dict[int, tuple[NDArray, F64, NDArray]]:  # noqa: ANN401
    """frame -> (track ids (K,), layouts (K, 5), sources (K,))."""
    if not tracks:
        return {}
    fr = np.concatenate([t.frames for t in tracks])
    ids = np.concatenate([np.full(len(t), t.id) for t in tracks])
    lay = np.concatenate([t.layouts for t in tracks])
    src = np.concatenate([t.sources for t in tracks])
    order = np.argsort(fr, kind="stable")
    fr, ids, lay, src = fr[order], ids[order], lay[order], src[order]
    cut = np.flatnonzero(np.diff(fr)) + 1
    return {
        int(f[0]): (i, la, s)
        for f, i, la, s in zip(
            np.split(fr, cut), np.split(ids, cut), np.split(lay, cut), np.split(src, cut)
        )  # fmt: skip
    }


def _best(by_frame: dict, frame: int, gt_tlwh: F64, detected_only: bool = False) -> int | None:
    """The track whose box at `frame` (1-based) overlaps the gt box most (IoU >= MATCH_IOU)."""
    got = by_frame.get(frame)
    if got is None or not np.isfinite(gt_tlwh).all():
        return None
    ids, lay, src = got
    if detected_only:
        from trackfuse.types import Source

        keep = src == Source.DETECTED
        ids, lay = ids[keep], lay[keep]
    if not len(ids):
        return None
    iou = bx.iou_matrix(bx.tlwh_to_xyxy(gt_tlwh[None]), bx.layout_to_xyxy(lay))[0]
    j = int(np.argmax(iou))
    return int(ids[j]) if iou[j] >= MATCH_IOU else None


def _box_of(by_frame: dict, frame: int, tid: int, predicted_only: bool = False) -> F64 | None:
    """Track `tid`'s layout at `frame` (1-based), None without one (or, `predicted_only`,
    where it is not a predicted box)."""
    from trackfuse.types import Source

    got = by_frame.get(frame)
    if got is None:
        return None
    hit = np.flatnonzero(got[0] == tid)
    if not len(hit) or (predicted_only and got[2][hit[0]] != Source.PREDICTED):
        return None
    return got[1][hit[0]]


def _results_by_frame(results: list[Any]) -> dict[int, tuple[NDArray, F64, NDArray]]:  # noqa: ANN401
    """frame -> (ids, layouts, sources) of the pipeline's final per-frame results."""
    return {int(r.frame): (r.ids, r.layouts, r.sources) for r in results if r.frame > 0}


def score_run(scene: Any, by_frame: dict, camera: Any) -> dict[str, Any]:  # noqa: ANN401
    """The out-of-view figures of one run's boxes `by_frame` (frame -> (ids, layouts,
    sources)), module docstring: per spell its samples (seconds, error m or None where no
    box), the re-entry IoU and re-link."""
    from trackfuse.heading import track_ground

    gt = scene.gt
    pos = level_positions(scene)
    t = scene.world.frame_times()
    rate = scene.world.frame_rate
    back = max(1, int(round(rate)))  # the exit's last second
    spells = []
    for _, gid in sorted(scene.owners.items()):
        n = gid - 1
        for a, b in exit_spells(gt.in_view[:, n]):
            tid = None
            for f in range(a - 1, max(a - 1 - back, -1), -1):  # latest matched in-view frame
                tid = _best(by_frame, f + 1, gt.tlwh[f, n])
                if tid is not None:
                    break
            spell: dict[str, Any] = {"gt_id": gid, "exit_frame": a, "reentry_frame": b,
                                     "seconds": round(float(t[min(b, len(t) - 1)] - t[a - 1]), 2),
                                     "tracked_at_exit": tid is not None}  # fmt: skip
            if tid is None:
                spells.append(spell)
                continue
            secs, errs, other = [], [], 0
            for f in range(a, b):
                lay = _box_of(by_frame, f + 1, tid, predicted_only=True)
                secs.append(round(float(t[f] - t[a - 1]), 3))
                if lay is None:
                    errs.append(None)
                    other += _box_of(by_frame, f + 1, tid) is not None  # the id on someone else
                    continue
                g = track_ground(lay[None], camera)[0]
                e = float(np.hypot(*(g - pos[f, n])))
                errs.append(round(e, 3) if math.isfinite(e) else None)
            spell["s"], spell["err_m"], spell["detected_elsewhere"] = secs, errs, other
            if b < len(t):  # back in view
                lay = _box_of(by_frame, b + 1, tid)
                iou = 0.0
                if lay is not None and np.isfinite(gt.tlwh[b, n]).all():
                    iou = float(bx.iou_matrix(bx.tlwh_to_xyxy(gt.tlwh[b, n][None]),
                                              bx.layout_to_xyxy(lay[None]))[0, 0])  # fmt: skip
                spell["reentry_iou"] = round(iou, 4)
                spell["reentry_box"] = lay is not None
                later = None
                for f in range(b, min(len(t), b + int(round(RELINK_S * rate)) + 1)):
                    if not gt.in_view[f, n]:
                        break
                    later = _best(by_frame, f + 1, gt.tlwh[f, n], detected_only=True)
                    if later is not None:
                        break
                spell["redetected"] = later is not None
                spell["relinked"] = later is not None and later == tid
            spells.append(spell)
    return {"spells": spells}


def _person_of(scene: Any, by_frame: dict, tid: int, frames: range) -> int | None:  # noqa: ANN401
    """The ground-truth person (1-based id) most of track `tid`'s detected boxes on 0-based
    `frames` overlap (IoU >= MATCH_IOU), or None."""
    from collections import Counter

    from trackfuse.types import Source

    gt = scene.gt
    votes: Counter[int] = Counter()
    for f in frames:
        got = by_frame.get(f + 1)
        if got is None:
            continue
        ids, lay, src = got
        j = np.flatnonzero((ids == tid) & (src == Source.DETECTED))
        ok = np.isfinite(gt.tlwh[f]).all(axis=1)
        if not len(j) or not ok.any():
            continue
        iou = bx.iou_matrix(bx.layout_to_xyxy(lay[j[:1]]), bx.tlwh_to_xyxy(gt.tlwh[f][ok]))[0]
        if iou.max() >= MATCH_IOU:
            votes[int(np.flatnonzero(ok)[int(np.argmax(iou))]) + 1] += 1
    return votes.most_common(1)[0][0] if votes else None


def relink_events(scene: Any, by_frame: dict, events: list[tuple]) -> list[dict[str, Any]]:  # noqa: ANN401
    """Each ghost re-link (`GhostRelinker.events`) scored against the simulator: the person
    of the old id's detected boxes in the 2 s before its ghost's exit against the person of
    its boxes in the 2 s from the re-link on (the online results `by_frame`); "right" when
    both are known and equal, "wrong" when both are known and differ, else "unknown"."""
    t = scene.world.frame_times()
    rate = scene.world.frame_rate
    n, k = len(t), int(round(2.0 * rate))
    out = []
    for ev in events:
        t_ev, new, old, d, sigma, age = ev[:6]
        f = int(np.searchsorted(t, t_ev - 1e-6))
        f_exit = int(np.searchsorted(t, t_ev - age - 1e-6))
        before = _person_of(scene, by_frame, old, range(max(0, f_exit - k), f_exit + 1))
        after = _person_of(scene, by_frame, old, range(f, min(n, f + k)))
        verdict = "unknown" if before is None or after is None else (
            "right" if before == after else "wrong"
        )  # fmt: skip
        out.append({"t": round(float(t_ev), 2), "young": int(new), "old": int(old),
                    "distance_m": d, "sigma_m": sigma, "age_s": age, "person_before": before,
                    "person_after": after, "verdict": verdict})  # fmt: skip
    return out


def bearing_error(
    scene: Any,  # noqa: ANN401
    pipe: Any,  # noqa: ANN401
    series: Any,  # noqa: ANN401
    trusted_only: bool = False,
) -> list[float]:
    """|end-of-run bearing - true direction of walking| (degrees) of every phone over the frames
    its owner walks (`WALK_MPS`), from `pipe.heading_calibration(trusted_only=...)` (trusted:
    the phones the offline fills get a bearing for) and the phone's quaternion."""
    from trackfuse.channels import QUAT
    from trackfuse.heading import wrap_deg

    cal = pipe.heading_calibration(trusted_only=trusted_only)
    if cal is None:
        return []
    true_b, speed = true_bearing_deg(scene)
    ids = [str(p) for p in series.phone_ids.tolist()]
    out: list[float] = []
    for j, pid in enumerate(ids):
        n = scene.owners[pid] - 1
        b, _ = cal.direction(pid, series.imu[:, j, QUAT])
        walk = speed[:, n] > WALK_MPS
        e = np.abs(wrap_deg(b[walk] - true_b[walk, n]))
        out += np.round(e[np.isfinite(e)], 2).tolist()
    return out


class _Fixed:
    """A stand-in for a pipeline that only answers `heading_calibration` with `cal`: its phones
    with fewer than 5 walking seconds or a std above 10 degrees (the pipeline's defaults) have
    no offset when `trusted_only`."""

    def __init__(self, cal: Any) -> None:  # noqa: ANN401
        self.cal = cal

    def heading_calibration(self, *, trusted_only: bool = False) -> Any:  # noqa: ANN401
        from trackfuse.pipeline import PipelineConfig

        if not trusted_only:
            return self.cal
        c = PipelineConfig()
        ok = (self.cal.walking_s >= c.heading_min_walk_s) & (
            self.cal.std_deg <= c.heading_max_std_deg
        )
        return replace(self.cal, offset_deg=np.where(ok, self.cal.offset_deg, np.nan))


def run_collect(pipe: Any, seq: Any) -> tuple[list[Any], list[Any]]:  # noqa: ANN401
    """`trackfuse.run.run_sequence` for a detection file, keeping the per-frame results: the
    final `FrameResult` of every frame (what the pipeline outputs online, `lag_frames` late)
    and `finish()`'s tracks."""
    n = seq.info.seq_length
    times = seq.frame_times()[:n]
    series = seq.phone_series() if pipe.matcher is not None else None
    results = []
    for k in range(1, n + 1):
        pf = series.frame(k - 1) if series is not None else None
        results.append(pipe.step(None, pf, float(times[k - 1])))
    results += pipe.flush()
    return [r for r in results if r.final and r.frame > 0], pipe.finish()


def scene_folder(work: Path, preset: str, seed: int, frames: int) -> tuple[Any, Path]:
    """(scene, folder): the random-north scene `preset`/`seed` (compass north from the seed,
    `trackfuse.sim.corpus.north_offset_deg`) of `frames` frames, written under `work` once
    (WORK/PRESET-SEED-FRAMES-rn) and simulated again (deterministic) for its ground truth."""
    from trackfuse.sim.corpus import north_offset_deg
    from trackfuse.sim.scene import SimConfig, simulate_scene, write_scene

    base = SimConfig()
    config = replace(base, sensors=replace(base.sensors, north_offset_deg=north_offset_deg(seed)))
    scene = simulate_scene(preset, seed, frames, render=False, config=config)
    folder = work / f"{preset}-{seed:07d}-{frames}-rn"
    if not (folder / "sim.json").is_file():
        write_scene(scene, folder, video=False)
    return scene, folder


def add_scene_arguments(ap: argparse.ArgumentParser, *, seeds: str = "2000000-2000004") -> None:
    """The options of the experiments on simulated random-north scenes (`scene_folders`):
    --out, --work, --seeds (default `seeds`), --tune, --presets, --frames."""
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    ap.add_argument("--work", type=Path, default=None, help="scene cache (default OUT/scenes)")
    ap.add_argument("--seeds", default=seeds, help="simulated test seeds (>= 2000000)")
    ap.add_argument("--presets", default=",".join(PRESETS), help="campus and/or crowd")
    ap.add_argument("--frames", type=int, default=900, help="frames per simulated scene (10 Hz)")
    ap.add_argument("--tune", action="store_true",
                    help="allow val seeds (1000000-1999999), the split the defaults were chosen on")  # fmt: skip


def check_scene_options(
    ap: argparse.ArgumentParser, args: argparse.Namespace
) -> tuple[list[int], list[str]]:
    """(seeds, presets) of --seeds / --presets, checked with --tune and --frames; a bad one
    exits through `ap.error` (test seeds only unless --tune, known presets, >= 100 frames)."""
    from trackfuse.experiments.calibration import parse_seeds

    presets = [p for p in args.presets.split(",") if p]
    bad = sorted(set(presets) - set(PRESETS))
    if bad or not presets:
        ap.error(f"--presets: expected some of {list(PRESETS)} (still cameras), got {bad}")
    seeds = parse_seeds(args.seeds)
    lowest = 1_000_000 if args.tune else 2_000_000
    if not seeds or min(seeds) < lowest:
        ap.error(f"--seeds must be {'val or test' if args.tune else 'test'} seeds >= {lowest}, "
                 f"got {args.seeds}")  # fmt: skip
    if args.frames < 100:
        ap.error(f"--frames must be at least 100, got {args.frames}")
    return seeds, presets


def check_infill(ap: argparse.ArgumentParser, spec: str) -> None:
    """`ap.error` unless `spec` names a filler or a checkpoint file (`trackfuse.run.
    resolve_infill`), before any scene is simulated."""
    from trackfuse.run import resolve_infill

    try:
        resolve_infill(spec, None, True)
    except FileNotFoundError as exc:
        ap.error(str(exc))


def scene_folders(ap: argparse.ArgumentParser, args: argparse.Namespace) -> tuple[list[Path], str]:
    """(folders, description) of the scenes `add_scene_arguments`' options name, written
    under --work once; a bad option exits through `ap.error` (test seeds only, unless
    --tune; known presets)."""
    seeds, presets = check_scene_options(ap, args)
    work = args.work or args.out / "scenes"
    work.mkdir(parents=True, exist_ok=True)
    folders = [scene_folder(work, p, s, args.frames)[1] for p in presets for s in seeds]
    return folders, f"simulated random-north {', '.join(presets)}, seeds {args.seeds}"


def run_scene(
    work: Path, preset: str, seed: int, frames: int, lag_frames: int = 10, infill: str = "pdr"
) -> dict[str, Any]:
    """Simulate one random-north scene (cached under `work`) and run and score every row
    (`lag_frames`: `PipelineConfig.lag_frames`, how late the per-frame results are final)."""
    from trackfuse.compare import evaluate_tracks
    from trackfuse.heading import calibrate_tracks
    from trackfuse.io.datasets import Sequence
    from trackfuse.run import build_pipeline, heading_camera

    scene, folder = scene_folder(work, preset, seed, frames)
    out: dict[str, Any] = {"preset": preset, "seed": seed, "frames": frames, "infill": infill,
                           "rows": {}}  # fmt: skip
    for name, over in ROWS:
        seq = Sequence.open(folder)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                pipe = build_pipeline(seq, detector="file", infill=infill, calibrate="off",
                                      lag_frames=lag_frames,
                                      **over)  # fmt: skip
                t0 = time.perf_counter()
                results, tracks = run_collect(pipe, seq)
                secs = time.perf_counter() - t0
            ev = evaluate_tracks(seq, tracks)
            cam = heading_camera(seq)
            row = {"online": score_run(scene, _results_by_frame(results), cam),
                   "offline": score_run(scene, _boxes_by_frame(tracks), cam)}  # fmt: skip
            row["_evaluation"] = ev["_evaluation"]
            row["seconds"], row["frames"] = secs, pipe.frame
            rl = getattr(pipe, "_relinker", None)
            if rl is not None:
                row["relinks"] = relink_events(scene, _results_by_frame(results), rl.events)
            hm = pipe.heading_ms
            row["heading_ms_per_frame"] = float(np.mean(hm)) if hm else None
            if over["heading_bearing"]:
                series = seq.phone_series()
                row["bearing_err_deg"] = bearing_error(scene, pipe, series)
                row["bearing_err_trusted_deg"] = bearing_error(scene, pipe, series, True)
                # the alternative: calibrate_tracks over the finished tracks (heading.json's)
                ref = calibrate_tracks(tracks, series.times, series.phone_ids.tolist(),
                                       series.imu, cam)  # fmt: skip
                row["bearing_err_final_tracks_deg"] = bearing_error(
                    scene, _Fixed(ref), series, True
                )
        finally:
            seq.close()
        out["rows"][name] = row
    return out


# -- summary ---------------------------------------------------------------------------------------
VIEWS = ("online", "offline")
COMPARE_COLUMNS = (
    "HOTA", "IDF1", "IDSW", "occluded_recall_short", "occluded_recall_long",
    "occluded_iou_short", "occluded_iou_long",
)  # fmt: skip


def _q(x: list[float], q: float) -> float | None:
    return round(float(np.quantile(x, q)), 3) if len(x) else None


def _mean(x: list[float]) -> float | None:
    return round(float(np.mean(x)), 3) if len(x) else None


def _spell_summary(spells: list[dict[str, Any]]) -> dict[str, Any]:
    """Error and coverage by seconds out of view, and the re-entries (all, and those after at
    most 5 s out of view: `PipelineConfig.max_extend_s`)."""
    tracked = [sp for sp in spells if sp["tracked_at_exit"]]
    bins = []
    for lo, hi in zip(BINS_S[:-1], BINS_S[1:]):
        errs, frames = [], 0
        for sp in tracked:
            for sec, e in zip(sp["s"], sp["err_m"]):
                if lo < sec <= hi:
                    frames += 1
                    if e is not None:
                        errs.append(e)
        bins.append({"lo": lo, "hi": hi, "frames": frames, "boxes": len(errs),
                     "coverage": round(len(errs) / frames, 3) if frames else None,
                     "median_m": _q(errs, 0.5), "p90_m": _q(errs, 0.9)})  # fmt: skip
    back = [sp for sp in tracked if "reentry_iou" in sp]
    re: dict[str, Any] = {}
    for key, group in (("all", back), ("<=5s", [sp for sp in back if sp["seconds"] <= 5.0])):
        red = [sp for sp in group if sp["redetected"]]
        re[key] = {"n": len(group), "iou_mean": _mean([sp["reentry_iou"] for sp in group]),
                   "with_box": _mean([float(sp["reentry_box"]) for sp in group]),
                   "redetected": len(red),
                   "relinked": _mean([float(sp["relinked"]) for sp in red])}  # fmt: skip
    frames = sum(len(sp["s"]) for sp in tracked)
    elsewhere = sum(sp["detected_elsewhere"] for sp in tracked)
    return {"spells": len(spells), "tracked_at_exit": len(tracked), "bins": bins, "reentry": re,
            "out_frames": frames, "detected_elsewhere": elsewhere}  # fmt: skip


def summarise(scenes: list[dict[str, Any]]) -> dict[str, Any]:
    """Per row: `_spell_summary` of the online results and of the offline tracks, the compare
    columns (combined as TrackEval does), frames per second and the bearing error."""
    from trackfuse.metrics import combine

    summ: dict[str, Any] = {}
    for name, _ in ROWS:
        rows = [sc["rows"][name] for sc in scenes]
        ev = combine([r["_evaluation"] for r in rows]).metrics()
        secs = sum(r["seconds"] for r in rows)
        n_frames = sum(r["frames"] for r in rows)
        hm = [r["heading_ms_per_frame"] for r in rows if r.get("heading_ms_per_frame") is not None]
        berr = [e for r in rows for e in r.get("bearing_err_deg", [])]
        btru = [e for r in rows for e in r.get("bearing_err_trusted_deg", [])]
        bfin = [e for r in rows for e in r.get("bearing_err_final_tracks_deg", [])]
        summ[name] = {
            **{v: _spell_summary([sp for r in rows for sp in r[v]["spells"]]) for v in VIEWS},
            "compare": {c: ev.get(c) for c in COMPARE_COLUMNS},
            "ms_per_frame": round(1e3 * secs / n_frames, 3) if n_frames else None,
            "heading_ms_per_frame": round(float(np.mean(hm)), 3) if hm else None,
            "bearing_err_deg": {"n": len(berr), "median": _q(berr, 0.5), "p90": _q(berr, 0.9)}
            if berr else None,
            "bearing_err_trusted_deg": {"n": len(btru), "median": _q(btru, 0.5),
                                        "p90": _q(btru, 0.9)} if btru else None,
            "bearing_err_final_tracks_deg": {"n": len(bfin), "median": _q(bfin, 0.5),
                                             "p90": _q(bfin, 0.9)} if bfin else None,
        }  # fmt: skip
        if any("relinks" in r for r in rows):
            verdicts = [e["verdict"] for r in rows for e in r.get("relinks", [])]
            summ[name]["ghost_relinks"] = {v: verdicts.count(v)
                                           for v in ("right", "wrong", "unknown")}  # fmt: skip
    summ["heading_changed"] = changed_frames(scenes, ROWS[1][0], ROWS[2][0])
    return summ


def changed_frames(scenes: list[dict[str, Any]], a: str, b: str) -> dict[str, Any]:
    """Per view: of the out-of-view frames both rows score, those where `b` gives the leaving
    track a box and `a` none (added), the reverse (removed), and a box in both that `b` has
    closer to / farther from the truth."""
    out: dict[str, Any] = {}
    for view in VIEWS:
        n = {"frames": 0, "added": 0, "removed": 0, "closer": 0, "farther": 0}
        for sc in scenes:
            sa = {(sp["gt_id"], sp["exit_frame"]): sp for sp in sc["rows"][a][view]["spells"]}
            for sp in sc["rows"][b][view]["spells"]:
                other = sa.get((sp["gt_id"], sp["exit_frame"]))
                if other is None or "err_m" not in sp or "err_m" not in other:
                    continue
                for ea, eb in zip(other["err_m"], sp["err_m"]):
                    n["frames"] += 1
                    if (ea is None) != (eb is None):
                        n["added" if ea is None else "removed"] += 1
                    elif ea is not None and eb != ea:
                        n["closer" if eb < ea else "farther"] += 1
        out[view] = n
    return out


def _f(v: Any, nd: int = 3) -> str:  # noqa: ANN401
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{float(v):.{nd}f}"


def _cell(b: dict[str, Any]) -> str:
    """'median / p90 (coverage)', the error left out (n boxes) below MIN_BOXES boxes."""
    cov = _f(b["coverage"], 2)
    if b["boxes"] < MIN_BOXES:
        return f"({b['boxes']} boxes) ({cov})"
    return f"{_f(b['median_m'], 2)} / {_f(b['p90_m'], 2)} ({cov})"


def _bin_name(b: dict[str, Any]) -> str:
    return f"{b['lo']:g}-{b['hi']:g} s" if math.isfinite(b["hi"]) else f"> {b['lo']:g} s"


VIEW_TITLES = {
    "online": "online (the per-frame results `Pipeline.step` emits, `lag_frames` late: the "
    "extension while the person is out; a gap the lag bridges is filled between its ends)",
    "offline": "offline (`Pipeline.finish`: a person re-identified after coming back has "
    "the gap filled between both ends, whatever the row)",
}


def markdown(summ: dict[str, Any], scenes: list[dict[str, Any]], command: str) -> str:
    """The report: per view the error / coverage table and the re-entry table, then the
    whole-run compare columns."""
    names = [n for n, _ in ROWS]
    first = summ[names[0]]["online"]
    listing = ", ".join(str(sc["preset"]) + " " + str(sc["seed"]) for sc in scenes)
    lines = [
        "# Out of view: phone owners outside the image, and back\n",
        f"`{command}`\n",
        f"Scenes: {listing} ({scenes[0]['frames'] if scenes else 0} frames each, 10 Hz, "
        f"random north), `--infill {scenes[0].get('infill', 'pdr') if scenes else 'pdr'}`, "
        f"phones on; {first['spells']} exits of phone owners "
        f"from the image, {first['tracked_at_exit']} with a track on the person when they "
        f"left (row {names[0]!r}, online).\n",
    ]  # fmt: skip
    for view in VIEWS:
        bins = summ[names[0]][view]["bins"]
        lines += [
            f"## {VIEW_TITLES[view]}\n",
            "Ground error of the feet of the leaving track's predicted boxes against the "
            "person's true position while out of view, metres, by seconds since the last "
            "in-view frame: median / p90 (coverage: share of those frames with a predicted "
            f"box of that track; below {MIN_BOXES} boxes only their count)\n",
            "| row | " + " | ".join(_bin_name(b) for b in bins) + " |",
            "|---|" + "---|" * len(bins),
        ]  # fmt: skip
        for n in names:
            cells = [_cell(b) for b in summ[n][view]["bins"]]
            lines.append(f"| {n} | " + " | ".join(cells) + " |")
        elsewhere = "; ".join(
            f"{n}: {summ[n][view]['detected_elsewhere']} of {summ[n][view]['out_frames']}"
            for n in names
        )
        lines += [
            "",
            f"Out-of-view frames where the leaving id sits on someone else's detected box: "
            f"{elsewhere}.\n",
            "Re-entry: IoU of the leaving track's box with the person's ground-truth box at "
            "the first frame back in view (0 without a box; share with a box), and the share "
            f"of the re-entries re-detected within {RELINK_S:g} s whose first detected box "
            "carries the id the person left with (re-linked; re-detected count); all "
            "re-entries, and those after at most 5 s out of view\n",
            "| row | n | IoU | with box | re-linked | n (<= 5 s) | IoU | with box | re-linked |",
            "|---|---|---|---|---|---|---|---|---|",
        ]  # fmt: skip
        for n in names:
            a, s5 = summ[n][view]["reentry"]["all"], summ[n][view]["reentry"]["<=5s"]
            lines.append(
                f"| {n} | {a['n']} | {_f(a['iou_mean'])} | {_f(a['with_box'], 2)} | "
                f"{_f(a['relinked'])} ({a['redetected']}) | {s5['n']} | {_f(s5['iou_mean'])} | "
                f"{_f(s5['with_box'], 2)} | {_f(s5['relinked'])} ({s5['redetected']}) |"
            )
        lines.append("")
    lines += [
        "## Whole runs (trackfuse.compare columns, combined over the scenes)\n",
        "| row | " + " | ".join(COMPARE_COLUMNS) + " | ms/frame | heading ms/frame |",
        "|---|" + "---|" * (len(COMPARE_COLUMNS) + 2),
    ]
    for n in names:
        c = summ[n]["compare"]
        lines.append(f"| {n} | " + " | ".join(_f(c[k]) for k in COMPARE_COLUMNS)
                     + f" | {_f(summ[n]['ms_per_frame'], 2)} | "
                     f"{_f(summ[n]['heading_ms_per_frame'], 2)} |")  # fmt: skip
    for n in names:
        g = summ[n].get("ghost_relinks")
        if g is not None:
            lines += ["", f"{n!r}: the ghosts re-linked {sum(g.values())} young tracks: "
                      f"{g['right']} to the same person, {g['wrong']} to another "
                      f"({g['unknown']} unknown: a side without a matched detected box)."]  # fmt: skip
    ch = summ.get("heading_changed")
    if ch:
        lines += [
            "",
            f"{names[2]!r} against {names[1]!r}, out-of-view frames: "
            + "; ".join(f"{v}: of {ch[v]['frames']}, a box added in {ch[v]['added']}, "
                        f"removed in {ch[v]['removed']}, closer in {ch[v]['closer']}, "
                        f"farther in {ch[v]['farther']}" for v in VIEWS)
            + ".",
        ]  # fmt: skip
    be = summ[names[-1]].get("bearing_err_deg")
    bt = summ[names[-1]].get("bearing_err_trusted_deg")
    if be:
        lines += [
            "",
            f"The heading row's end-of-run bearing against the owners' true direction of "
            f"walking, over the frames they walk: every phone {be['n']} frames, median "
            f"{_f(be['median'], 1)} degrees, p90 {_f(be['p90'], 1)}"
            + (f"; the phones trusted (`heading_min_walk_s`, `heading_max_std_deg`: those "
               f"the offline fills get a bearing for) {bt['n']} frames, median "
               f"{_f(bt['median'], 1)}, p90 {_f(bt['p90'], 1)}" if bt else "")
            + ".",
        ]  # fmt: skip
    bf = summ[names[-1]].get("bearing_err_final_tracks_deg")
    if bf:
        lines.append(
            f"The same for `calibrate_tracks` over the finished tracks (heading.json's "
            f"estimate, the same trust thresholds): {bf['n']} frames, median "
            f"{_f(bf['median'], 1)}, p90 {_f(bf['p90'], 1)}."
        )
    return "\n".join(lines) + "\n"


def plot(summ: dict[str, Any], path: Path) -> Path:
    """Median (solid) and p90 (dashed) ground error against seconds out of view, one line per
    row, online and offline, and the online coverage; written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for ax, view in zip(axes, VIEWS):
        for name, _ in ROWS:
            bins = summ[name][view]["bins"]
            x = [(b["lo"] + min(b["hi"], b["lo"] + 5.0)) / 2 for b in bins]
            few = [b["boxes"] < MIN_BOXES for b in bins]
            med = [
                np.nan if f or b["median_m"] is None else b["median_m"] for b, f in zip(bins, few)
            ]
            p90 = [np.nan if f or b["p90_m"] is None else b["p90_m"] for b, f in zip(bins, few)]
            (line,) = ax.plot(x, med, marker="o", label=name)
            ax.plot(x, p90, ls="--", color=line.get_color(), lw=0.8)
        ax.set_xlabel("seconds since the person's last in-view frame")
        ax.set_ylabel("ground error of the box's feet (m)")
        ax.set_title(f"{view}: median (solid), p90 (dashed)")
    for name, _ in ROWS:
        bins = summ[name]["online"]["bins"]
        x = [(b["lo"] + min(b["hi"], b["lo"] + 5.0)) / 2 for b in bins]
        axes[2].plot(x, [b["coverage"] or 0.0 for b in bins], marker="o", label=name)
    axes[2].set_xlabel("seconds since the person's last in-view frame")
    axes[2].set_ylabel("share of frames with a predicted box")
    axes[2].set_ylim(0, 1)
    axes[2].set_title("online coverage")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return path


def _json_ready(scenes: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [
        {**s, "rows": {n: {k: v for k, v in r.items() if not k.startswith("_")}
                       for n, r in s["rows"].items()}}
        for s in scenes
    ]  # fmt: skip


def main(argv: list[str] | None = None) -> int:

    ap = argparse.ArgumentParser(
        prog="python -m trackfuse.experiments.outofview",
        description=__doc__.split("\n")[0],
    )
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    ap.add_argument("--work", type=Path, default=None, help="scene cache (default OUT/scenes)")
    ap.add_argument("--seeds", default="2000000-2000004",
                    help="test seeds (>= 2000000), e.g. 2000000-2000002 or 2000000,2000005")  # fmt: skip
    ap.add_argument("--presets", default=",".join(PRESETS), help="campus and/or crowd")
    ap.add_argument("--frames", type=int, default=900, help="frames per scene (10 Hz)")
    ap.add_argument("--infill", default="pdr",
                    help="the gap filler of every row (`trackfuse track --infill`; default pdr)")  # fmt: skip
    ap.add_argument("--lag-frames", type=int, default=10,
                    help="frames each per-frame result waits before it is final (10 Hz frames; "
                         "a re-identification within the lag renames the frames still waiting)")  # fmt: skip
    ap.add_argument("--tune", action="store_true",
                    help="allow val seeds (1000000-1999999): the split the relink thresholds "
                         "were picked on (figures to report come from test seeds)")  # fmt: skip
    args = ap.parse_args(argv)
    seeds, presets = check_scene_options(ap, args)
    if args.lag_frames < 0:
        ap.error(f"--lag-frames must be at least 0, got {args.lag_frames}")
    check_infill(ap, args.infill)
    work = args.work or args.out / "scenes"
    work.mkdir(parents=True, exist_ok=True)
    scenes = []
    for preset in presets:
        for seed in seeds:
            t0 = time.perf_counter()
            scenes.append(run_scene(work, preset, seed, args.frames, args.lag_frames, args.infill))
            print(f"{preset} {seed}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    summ = summarise(scenes)
    command = "python -m trackfuse.experiments.outofview " + " ".join(
        argv if argv is not None else sys.argv[1:]
    )
    md = markdown(summ, scenes, command)
    doc = {"args": {k: str(v) for k, v in vars(args).items()}, "summary": summ,
           "scenes": _json_ready(scenes)}  # fmt: skip
    atomic_write_text(args.out / "outofview.json", json.dumps(doc, indent=1) + "\n")
    atomic_write_text(args.out / "outofview.md", md)
    plot(summ, args.out / "outofview.png")
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
