"""Heading calibration measured on random-north simulated scenes:

    python -m trackfuse.experiments.heading --out runs/heading [--seeds 100-105] [--frames 1200]

For each preset (campus, street, crowd) and seed it simulates a scene whose phones have their
own north (`trackfuse.sim.corpus.north_offset_deg`, as `simulate-corpus --random-north`), with the
simulator's random holding poses (hand: yaw within about +-15 degrees of the walking direction;
pocket: the back camera forward or backward; bag: any orientation), reads it as a sequence
folder and runs `trackfuse.heading.calibrate_tracks` on

- gt-match: det.txt detections (the detector model's noisy boxes and depth) linked into tracks
  by the ground-truth box they overlap, each phone matched to its owner's track (owners.csv);
- e2e: the tracker's tracks (`trackfuse.run.build_pipeline`, det.txt detections, phones on)
  with the matcher's own phone assignment (`--no-e2e` skips it);
- jump: gt-match with every phone "put away" at a random time (30-70 % of the run): its
  orientation and phone-frame channels after that time turned by a newly drawn holding pose
  (R_hold^-1 R_hold'), so the offset jumps by whatever the two poses differ by.

Truth. The offset is north_deg + holding_yaw (trackfuse.heading's convention). north_deg =
90 + north_offset - camera yaw (degrees; the camera's optical axis on the ground against the
phones' north). The holding yaw is that of the simulator's own holding pose R_hold, redrawn from
the phone's generator exactly as trackfuse.sim.sensors draws it (checked against sim.json's
holding and step frequency): the bearing of R_hold applied to the pointing vector of the pose's
posture, relative to the body's forward axis. The phone's fusion error (a 3-degree AR(1)
wander of its heading) and the gait's sway are not in the truth: they are noise.

Scored: each phone's |offset error| (degrees) when its segment first reaches 5, 10, 20, 30, 60 s
of matched walking (median, 90th percentile, share within 10 degrees, share within 2 reported
std), the camera north error (the hand-held phones' consensus), and for the jumps: the share detected
within 10 s of the true time, the delay, false restarts per matched walking minute in the
runs without jumps, and the error 30 s after the jump. Tuning used seeds 0-2 (`--seeds 0-2`); the
reported seeds are 100-105.

Writes OUT/heading.json (every phone's numbers), OUT/heading.md (the tables) and OUT/heading.png.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from trackfuse.experiments.calibration import parse_seeds
from trackfuse.heading import (
    HeadingConfig,
    calibrate_tracks,
    pointing_axis,
    wrap_deg,
)
from trackfuse.io.atomic import atomic_write_text

PRESETS = ("campus", "street", "crowd")
WALK_S = (5.0, 10.0, 20.0, 30.0, 60.0)
F64 = NDArray[np.float64]


# -- truth -----------------------------------------------------------------------------------------
def holding_pose(scene: Any, j: int) -> Rotation:  # noqa: ANN401
    """The simulator's holding pose R_body<-phone of phone j (redrawn as sim.sensors draws it).

    Raises:
        RuntimeError: the redrawn pose disagrees with the scene (the simulator changed).
    """
    from trackfuse.sim.sensors import holding_rotation
    from trackfuse.sim.world import PRESETS as SIM_PRESETS

    key = SIM_PRESETS.index(scene.world.preset)
    rng = np.random.default_rng([scene.world.seed, key, 3, j])
    cfg = scene.config.sensors
    f_base = float(rng.uniform(*cfg.step_freq_hz))
    kind, r_hold = holding_rotation(rng, cfg)
    sig = scene.phones[f"phone_{j + 1}"]
    if kind != sig.holding or not math.isclose(f_base, sig.step_freq_hz):
        raise RuntimeError("trackfuse.sim.sensors no longer draws the holding pose as expected")
    return r_hold


def holding_yaw_deg(r_hold: Rotation) -> float:
    """Holding yaw (degrees clockwise from the direction of walking) of a pose: the bearing of
    its pointing vector (`trackfuse.heading.pointing_axis` of its posture) in the body frame."""
    up = r_hold.apply([0.0, 0.0, 1.0], inverse=True)
    a = r_hold.apply(pointing_axis(up))
    return float(-math.degrees(math.atan2(a[1], a[0])))


def north_truth_deg(scene: Any) -> float:  # noqa: ANN401
    """The camera's north_deg: 90 + phones' north offset - camera yaw (degrees)."""
    yaw = math.degrees(float(scene.world.camera.yaw[0]))
    return float(wrap_deg(90.0 + scene.config.sensors.north_offset_deg - yaw))


def camera_odometry(scene: Any, times: F64) -> F64:  # noqa: ANN401
    """(K, 2) the simulated camera's ground position at the frame times in its own level axes
    (x right, z forward), metres from the first frame (its yaw is constant in every preset)."""
    cam = scene.world.camera
    yaw = float(cam.yaw[0])
    if np.ptp(cam.yaw) > 1e-9:
        raise ValueError("camera_odometry needs a camera that does not turn")
    ft = scene.world.frame_times()
    d = np.stack(
        [np.interp(times, ft, cam.position[:, j] - cam.position[0, j]) for j in range(2)], -1
    )
    right = np.array([math.sin(yaw), -math.cos(yaw)])
    fwd = np.array([math.cos(yaw), math.sin(yaw)])
    return np.stack([d @ right, d @ fwd], -1)


# -- data ------------------------------------------------------------------------------------------
@dataclass
class _Track:
    """The fields of trackfuse.types.Track that calibrate_tracks reads."""

    id: int
    frames: NDArray[np.int64]
    layouts: F64
    states: NDArray[np.int8]
    phone_id: str | None


def gt_match_tracks(seq: Any, owners: dict[str, int]) -> list[_Track]:  # noqa: ANN401
    """det.txt detections linked by the ground-truth box they overlap, phones by owners.csv."""
    from trackfuse.experiments.calibration import match_gt_ids

    det = seq.det
    ids = match_gt_ids(seq)
    phone_of = {g: p for p, g in owners.items()}
    out = []
    for g in np.unique(ids[ids >= 0]).tolist():
        m = ids == g
        order = np.argsort(det.frames[m], kind="stable")
        fr = det.frames[m][order]
        keep = np.concatenate([[True], np.diff(fr) > 0])
        tlwh = det.tlwh[m][order][keep]
        lay = np.column_stack(
            [tlwh[:, 0] + tlwh[:, 2] / 2, tlwh[:, 1] + tlwh[:, 3] / 2, tlwh[:, 2], tlwh[:, 3],
             det.depth[m][order][keep]]
        )  # fmt: skip
        out.append(
            _Track(int(g), fr[keep], lay, np.zeros(int(keep.sum()), np.int8), phone_of.get(g))
        )
    return out


def inject_jumps(
    scene: Any,
    imu: F64,
    times: F64,
    phone_ids: list[str],
    seed: int,  # noqa: ANN401
) -> tuple[F64, dict[str, tuple[float, Rotation]]]:
    """Every phone put away at a random time: after it, its quaternion q -> q M and its
    phone-frame 3-vectors v -> M^T v, M = R_hold^-1 R_hold' with R_hold' newly drawn.

    Returns:
        the new (K, P, 19) IMU and, per phone, (jump time s, R_hold').
    """
    from trackfuse.sim.sensors import holding_rotation

    out = imu.copy()
    info = {}
    span = times[-1] - times[0]
    for i, pid in enumerate(phone_ids):
        j = int(pid.split("_")[1]) - 1
        rng = np.random.default_rng([seed, 99, j])
        t_jump = float(times[0] + rng.uniform(0.3, 0.7) * span)
        _, r_new = holding_rotation(rng, scene.config.sensors)
        m = holding_pose(scene, j).inv() * r_new
        after = times >= t_jump
        q = out[after, i, 15:19]
        ok = np.isfinite(q).all(-1)
        rq = Rotation.from_quat(q[ok][:, [1, 2, 3, 0]]) * m
        qn = rq.as_quat()[:, [3, 0, 1, 2]]
        q[ok] = qn
        out[after, i, 15:19] = q
        for sl in (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)):
            v = out[after, i, sl]
            good = np.isfinite(v).all(-1)
            v[good] = m.apply(v[good], inverse=True)
            out[after, i, sl] = v
        info[pid] = (t_jump, r_new)
    return out, info


def e2e_tracks(folder: Path) -> list[Any]:
    """The tracker's tracks of a sequence folder, phones on, the matcher's assignment."""
    from trackfuse.io.datasets import Sequence
    from trackfuse.run import build_pipeline, run_sequence

    seq = Sequence.open(folder)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pipe = build_pipeline(seq, detector="file", infill="linear", calibrate="off")
            return run_sequence(pipe, seq)
    finally:
        seq.close()


def single_box_pdr(
    seq_gt: Any,
    camera: Any,
    tracks: list[Any],
    cal: Any,
    times: F64,
    imu: F64,  # noqa: ANN401
    horizon_s: float = 5.0,
    every_s: float = 5.0,
) -> dict[str, Any]:
    """Phone dead reckoning from one seen box (`PhoneBridgeInfiller.fill_with_heading` with the
    run's calibrated offsets) against holding the box, every `every_s` seconds of each matched,
    detected track of a phone with 10 s of walking: the ground error (metres, the feet through
    the ground plane) of the box against the person's ground-truth box 1, 3 and 5 s later."""
    from trackfuse.fill.base import InfillBatch
    from trackfuse.fill.pdr import HEADING, PhoneBridgeInfiller
    from trackfuse.geometry import foot_to_ground

    fr_rate = 1.0 / float(np.median(np.diff(times)))
    n = int(round(horizon_s * fr_rate)) + 1
    step = int(round(every_s * fr_rate))
    gt_xy = {}
    ev = seq_gt.evaluated
    for g in np.unique(seq_gt.ids).tolist():
        m = (seq_gt.ids == g) & ev
        tl = seq_gt.tlwh[m]
        x, z, _ = foot_to_ground(tl[:, 0] + tl[:, 2] / 2, tl[:, 1] + tl[:, 3], camera)
        arr = np.full((len(times), 2), np.nan)
        arr[seq_gt.frames[m] - 1] = np.stack([x, z], -1)
        gt_xy[g] = arr
    ids = cal.phone_ids
    rows, truth, phones = [], [], []
    for tr in tracks:
        if tr.phone_id is None or tr.phone_id not in ids:
            continue
        j = ids.index(tr.phone_id)
        if cal.walking_s[j] < 10 or tr.id not in gt_xy:
            continue
        for a in range(0, len(tr.frames), step):
            k = int(tr.frames[a]) - 1
            if k + n > len(times):
                break
            lay = np.full((n, 5), np.nan)
            lay[0] = tr.layouts[a]
            rows.append(
                (lay, np.r_[True, np.zeros(n - 1, bool)], times[k : k + n], imu[k : k + n, j])
            )
            truth.append(gt_xy[tr.id][k : k + n])
            phones.append(tr.phone_id)
    if not rows:
        return {"n": 0}
    batch = InfillBatch.pack(rows, phone_channels=imu.shape[2])
    bearing = cal.bearings(phones, batch.phone)
    pdr = PhoneBridgeInfiller(camera=camera, heading_max_s=horizon_s)
    out, _, method = pdr.fill_with_heading(batch, bearing)
    held = np.broadcast_to(batch.layouts[:, :1], out.shape)
    tru = np.stack(truth)
    res: dict[str, Any] = {
        "n": len(rows),
        "heading_share": round(float((method[:, 1:] == HEADING).mean()), 3),
    }
    for name, lay in (("heading", out), ("hold", held)):
        x, z, _ = foot_to_ground(lay[..., 0], lay[..., 1] + lay[..., 3] / 2, camera)
        err = np.hypot(x - tru[..., 0], z - tru[..., 1])
        res[name] = {f"{h:g}s": round(float(np.nanmedian(err[:, int(round(h * fr_rate))])), 3)
                     for h in (1.0, 3.0, 5.0) if int(round(h * fr_rate)) < n}  # fmt: skip
        res[name + "_errors_5s"] = np.round(err[:, n - 1], 3).tolist()
    return res


# -- scoring ---------------------------------------------------------------------------------------
def curve(
    history: list[tuple[float, F64, F64, F64]], i: int, truth: F64, times: F64
) -> dict[str, Any]:
    """Phone i's error and std when its segment first reaches each of WALK_S walking seconds.
    `truth` (K,) is the true offset at every frame (times (K,))."""
    res: dict[str, Any] = {}
    for w in WALK_S:
        for t, off, sd, ws in history:
            if ws[i] >= w and np.isfinite(off[i]):
                tr = float(truth[np.searchsorted(times, t, side="right") - 1])
                res[f"{w:g}"] = {"t": round(t, 2), "err": round(float(wrap_deg(off[i] - tr)), 3),
                                 "std": round(float(sd[i]), 3)}  # fmt: skip
                break
    return res


def run_scene(
    work: Path, preset: str, seed: int, frames: int, cfg: HeadingConfig, e2e: bool
) -> dict[str, Any]:
    """Simulate one random-north scene and score every variant on it."""
    from trackfuse.io.datasets import Sequence
    from trackfuse.sim.corpus import north_offset_deg
    from trackfuse.sim.scene import SimConfig, simulate_scene, write_scene

    north_off = north_offset_deg(seed)
    base = SimConfig()
    config = replace(base, sensors=replace(base.sensors, north_offset_deg=north_off))
    scene = simulate_scene(preset, seed, frames, render=False, config=config)
    folder = work / f"{preset}-{seed}-{frames}-rn"
    if not (folder / "sim.json").is_file():
        write_scene(scene, folder, video=False)
    north = north_truth_deg(scene)
    seq = Sequence.open(folder)
    try:
        times = seq.frame_times()
        series = seq.phone_series()
        owners = dict(seq.owners or {})
        gt_table = seq.gt
        gt_tracks = gt_match_tracks(seq, owners)
        camera = seq.camera
    finally:
        seq.close()
    ids = [str(p) for p in series.phone_ids.tolist()]
    hold = {pid: holding_yaw_deg(holding_pose(scene, int(pid.split("_")[1]) - 1)) for pid in ids}
    truth = {pid: np.full(len(times), wrap_deg(north + hold[pid])) for pid in ids}
    kinds = {pid: scene.phones[pid].holding for pid in ids}
    out: dict[str, Any] = {"preset": preset, "seed": seed, "north_true": round(north, 3),
                           "phones": {pid: {"holding": kinds[pid], "holding_yaw_true": round(hold[pid], 3)}
                                      for pid in ids}, "variants": {}}  # fmt: skip

    def score(
        name: str, tracks: list[Any], imu: F64, tr: dict[str, F64], cam_xz: F64 | None = None
    ) -> None:
        hist: list[tuple[float, F64, F64, F64]] = []
        t0 = time.perf_counter()
        cal = calibrate_tracks(tracks, times, ids, imu, camera, config=cfg, history=hist,
                               camera_xz=cam_xz)  # fmt: skip
        secs = time.perf_counter() - t0
        v: dict[str, Any] = {"seconds": round(secs, 3), "north": cal.north.to_dict(),
                             "north_err": None if cal.north.north_deg is None
                             else round(float(wrap_deg(cal.north.north_deg - north)), 3),
                             "phones": {}}  # fmt: skip
        matched = {t.phone_id for t in tracks if t.phone_id}
        for i, pid in enumerate(ids):
            segs = cal.segments[i]
            v["phones"][pid] = {
                "matched": pid in matched,
                "walking_s": round(float(cal.walking_s[i]), 2),
                "final_err": None if not np.isfinite(cal.offset_deg[i])
                else round(float(wrap_deg(cal.offset_deg[i] - tr[pid][-1])), 3),
                "final_std": None if not np.isfinite(cal.std_deg[i]) else round(float(cal.std_deg[i]), 3),
                "curve": curve(hist, i, tr[pid], times),
                "restarts_s": [round(s.start_s, 2) for s in segs if s.reason != "start"],
                "total_walk_s": round(sum(s.walking_s for s in segs), 2),
            }  # fmt: skip
        out["variants"][name] = v
        if name == "gt-match" and scene.world.camera.is_static:
            out["pdr_single_box"] = single_box_pdr(gt_table, camera, tracks, cal, times, imu)

    score("gt-match", gt_tracks, series.imu, truth)
    if not scene.world.camera.is_static:  # the moving camera's own motion, as odometry
        score("gt-match+odometry", gt_tracks, series.imu, truth, camera_odometry(scene, times))
    imu_j, info = inject_jumps(scene, series.imu, times, ids, seed)
    truth_j = {}
    for pid in ids:
        t_jump, r_new = info[pid]
        after = wrap_deg(north + holding_yaw_deg(r_new))
        truth_j[pid] = np.where(times >= t_jump, after, truth[pid])
        out["phones"][pid]["jump_s"] = round(t_jump, 2)
        out["phones"][pid]["jump_deg"] = round(float(wrap_deg(after - truth[pid][0])), 3)
    score("jump", gt_tracks, imu_j, truth_j)
    if e2e:
        t0 = time.perf_counter()
        tracks = e2e_tracks(folder)
        out["e2e_tracking_s"] = round(time.perf_counter() - t0, 2)
        score("e2e", tracks, series.imu, truth)
        # the matcher's assignment against the owners
        gt_of = {}
        for tr in tracks:
            if tr.phone_id:
                gt_of.setdefault(tr.phone_id, []).append(tr.id)
        out["variants"]["e2e"]["assigned_tracks"] = {k: len(v) for k, v in gt_of.items()}
    return out


# -- tables ----------------------------------------------------------------------------------------
def _stats(errs: list[float], stds: list[float] | None = None) -> dict[str, Any]:
    if not errs:
        return {"n": 0}
    a = np.abs(np.asarray(errs))
    d: dict[str, Any] = {"n": len(a), "median": round(float(np.median(a)), 2),
                         "p90": round(float(np.percentile(a, 90)), 2),
                         "within10": round(float((a <= 10).mean()), 3)}  # fmt: skip
    if stds is not None:
        d["within2std"] = round(float((a <= 2 * np.asarray(stds)).mean()), 3)
    return d


def _jump_stats(scenes: list[dict[str, Any]]) -> dict[str, Any]:
    """Jump detection over scenes: jumps of 45 degrees or more on phones with 10 s of matched
    walking, detected within 10 s; restarts in the runs without jumps."""
    det, delays, big, small, err_after = 0, [], 0, 0, []
    false_n, walk_min = 0, 0.0
    for s in scenes:
        vj = s["variants"]["jump"]
        for pid, ph in vj["phones"].items():
            meta = s["phones"][pid]
            tj, dj = meta["jump_s"], abs(meta["jump_deg"])
            if ph["total_walk_s"] < 10:
                continue
            if dj >= 45:
                big += 1
                hits = [r for r in ph["restarts_s"] if abs(r - tj) <= 10]
                if hits:
                    det += 1
                    delays.append(min(hits, key=lambda r: abs(r - tj)) - tj)
                if ph["final_err"] is not None:
                    err_after.append(ph["final_err"])
            else:
                small += 1
        for ph in s["variants"]["gt-match"]["phones"].values():
            false_n += len(ph["restarts_s"])
            walk_min += ph["total_walk_s"] / 60.0
    return {
        "jumps_ge45": big, "detected_within10s": det,
        "detected_share": round(det / big, 3) if big else None,
        "median_abs_time_err_s": round(float(np.median(np.abs(delays))), 2) if delays else None,
        "final_err_after_jump": _stats(err_after), "jumps_lt45": small,
        "false_restarts": false_n, "walking_min": round(walk_min, 1),
        "false_restarts_per_walking_min": round(false_n / walk_min, 4) if walk_min else None,
    }  # fmt: skip


def summarise(scenes: list[dict[str, Any]]) -> dict[str, Any]:
    """Pooled statistics per variant, walking seconds and preset."""
    summ: dict[str, Any] = {}
    for var in ("gt-match", "gt-match+odometry", "e2e"):
        rows: dict[str, Any] = {}
        for preset in (*PRESETS, "all"):
            sc = [s for s in scenes if var in s["variants"] and preset in (s["preset"], "all")]
            row: dict[str, Any] = {}
            for w in WALK_S:
                e, sd = [], []
                for s in sc:
                    for ph in s["variants"][var]["phones"].values():
                        c = ph["curve"].get(f"{w:g}")
                        if c is not None:
                            e.append(c["err"])
                            sd.append(c["std"])
                row[f"{w:g}"] = _stats(e, sd)
            ne = [
                s["variants"][var]["north_err"]
                for s in sc
                if s["variants"][var]["north_err"] is not None
            ]
            row["north"] = {**_stats(ne), "of": len(sc)}
            rows[preset] = row
        if any(var in s["variants"] for s in scenes):
            summ[var] = rows
    pb: dict[str, Any] = {}
    for g in ("campus", "crowd", "all"):
        sc = [s for s in scenes if "pdr_single_box" in s and g in (s["preset"], "all")]
        sc = [s["pdr_single_box"] for s in sc if s["pdr_single_box"]["n"]]
        if sc:
            pb[g] = {"windows": sum(x["n"] for x in sc)}
            for name in ("heading", "hold"):
                e = np.concatenate([x[name + "_errors_5s"] for x in sc])
                pb[g][name + "_5s_median_m"] = round(float(np.nanmedian(e)), 3)
                pb[g][name + "_5s_p90_m"] = round(float(np.nanpercentile(e, 90)), 3)
    summ["pdr_single_box"] = pb
    summ["jump"] = {g: _jump_stats([s for s in scenes if g in (s["preset"], "all")])
                    for g in (*PRESETS, "all")}  # fmt: skip
    return summ


def markdown(summ: dict[str, Any], args: argparse.Namespace) -> str:
    lines = ["# Heading calibration on random-north simulated scenes", "",
             f"`python -m trackfuse.experiments.heading --out {args.out} --seeds {args.seeds} "
             f"--frames {args.frames}{'' if args.e2e else ' --no-e2e'}`", "",
             "|offset error| in degrees when a phone's segment first reaches W seconds of matched "
             "walking: median / 90th percentile (share within 10 deg; share within 2 reported std; "
             "phones)", ""]  # fmt: skip
    for var, rows in summ.items():
        if var in ("jump", "pdr_single_box"):
            continue
        lines += [f"## {var}", "", "| preset | " + " | ".join(f"{w:g} s" for w in WALK_S) + " | north err |",
                  "|---" * (len(WALK_S) + 2) + "|"]  # fmt: skip
        for preset, row in rows.items():
            cells = []
            for w in WALK_S:
                st = row[f"{w:g}"]
                cells.append(
                    "-"
                    if st["n"] == 0
                    else f"{st['median']} / {st['p90']} ({st['within10']:.0%}; {st['within2std']:.0%}; {st['n']})"
                )
            no = row["north"]
            cells.append(
                "-" if no["n"] == 0 else f"{no['median']} / {no['p90']} ({no['n']} of {no['of']})"
            )
            lines.append(f"| {preset} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["## offset jumps (every phone put away at 30-70 % of the run; phones with 10 s of "
              "matched walking)", "",
              "| preset | jumps >= 45 deg | detected within 10 s | median time error | "
              "final error after (median / p90, within 10) | jumps < 45 deg | false restarts "
              "without jumps (per walking minute) |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for g, j in summ["jump"].items():
        fe = j["final_err_after_jump"]
        fe_s = "-" if not fe["n"] else f"{fe['median']} / {fe['p90']}, {fe['within10']:.0%}"
        lines.append(
            f"| {g} | {j['jumps_ge45']} | {j['detected_within10s']} ({j['detected_share']}) | "
            f"{j['median_abs_time_err_s']} s | {fe_s} | {j['jumps_lt45']} | "
            f"{j['false_restarts']} in {j['walking_min']} min ({j['false_restarts_per_walking_min']}) |"
        )
    lines.append("")
    lines += ["## dead reckoning from one seen box (static presets, gt-match, run's offsets)", "",
              "ground error of the feet 5 s after the one seen box (metres, median / 90th "
              "percentile): along the calibrated heading at 1.3 m/s while the gait walks "
              "(`PhoneBridgeInfiller.fill_with_heading`) against holding the box", "",
              "| preset | windows | heading | hold |", "|---|---|---|---|"]  # fmt: skip
    for g, r in summ["pdr_single_box"].items():
        lines.append(f"| {g} | {r['windows']} | {r['heading_5s_median_m']} / {r['heading_5s_p90_m']} | "
                     f"{r['hold_5s_median_m']} / {r['hold_5s_p90_m']} |")  # fmt: skip
    lines.append("")
    return "\n".join(lines)


def plot(summ: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for var, rows in summ.items():
        if var in ("jump", "pdr_single_box"):
            continue
        for preset, row in rows.items():
            xs = [w for w in WALK_S if row[f"{w:g}"]["n"]]
            ys = [row[f"{w:g}"]["median"] for w in xs]
            if not xs:
                continue
            ax.plot(
                xs, ys, marker="o", ls="-" if var == "gt-match" else "--", label=f"{var} {preset}"
            )
    ax.axhline(10, color="k", lw=0.8, ls=":")
    ax.set_xlabel("matched walking seconds")
    ax.set_ylabel("median |offset error| (deg)")
    if len(ax.get_lines()) > 1:  # some curve besides the 10-degree line
        ax.set_xscale("log")
        ax.set_xticks(list(WALK_S), [f"{w:g}" for w in WALK_S])
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "no phone reached 5 s of matched walking", ha="center",
                transform=ax.transAxes)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m trackfuse.experiments.heading", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--out", type=Path, default=Path("runs/heading"))
    ap.add_argument("--work", type=Path, default=None, help="scene cache (default OUT/scenes)")
    ap.add_argument("--seeds", default="100-105", help="report seeds (tuning used 0-2)")
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--frames", type=int, default=1200, help="frames per scene (10 Hz)")
    ap.add_argument("--no-e2e", dest="e2e", action="store_false", help="skip the tracker runs")
    args = ap.parse_args(argv)
    presets = [p for p in args.presets.split(",") if p]
    bad = sorted(set(presets) - set(PRESETS))
    if bad:
        ap.error(f"unknown presets {bad}; expected some of {list(PRESETS)}")
    if args.frames < 50:
        ap.error(f"--frames must be at least 50, got {args.frames}")
    work = args.work or args.out / "scenes"
    work.mkdir(parents=True, exist_ok=True)
    cfg = HeadingConfig()
    scenes = []
    for preset in presets:
        for seed in parse_seeds(args.seeds):
            t0 = time.perf_counter()
            scenes.append(run_scene(work, preset, seed, args.frames, cfg, args.e2e))
            print(f"{preset} {seed}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    summ = summarise(scenes)
    doc = {"args": {k: str(v) for k, v in vars(args).items()}, "summary": summ, "scenes": scenes}
    atomic_write_text(args.out / "heading.json", json.dumps(doc, indent=1) + "\n")
    md = markdown(summ, args)
    atomic_write_text(args.out / "heading.md", md + "\n")
    plot(summ, args.out / "heading.png")
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
