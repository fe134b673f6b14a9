"""A real-trajectory phone corpus: MOTChallenge pedestrian ground truth with synthetic phones.

Each sequence of `SEQUENCES` (MOT17, MOT15, MOT20 training ground truth under
shared/data) becomes a trackfuse sequence folder per FTM sensor model
(`trackfuse.sim.ftm_error.FTM_MODELS`):

- seqinfo.ini at the native frame rate; gt/gt.txt as given; camera.json with intrinsics only
  (`CameraModel.default`: fx = fy = image width, principal point at the centre; no height,
  no pitch: the tracker self-calibrates);
- det/det.txt from the evaluated gt boxes: missed with a probability that grows with
  occlusion, jittered (centre 3 % of the width / 2 % of the height, size 4 % log-normal),
  a few false positives; an 11th depth column = the person's true depth (fy x own height /
  box height, heights 1.7 +- 0.07 m per person) with `DepthErrorConfig`'s error (relative
  std 4 % + 0.5 % per metre); gt/depth.txt the true depths (evaluation and the
  ground-truth-track matcher stream, `gt_stream`, only);
- phones/imu.csv, wifi.csv, owners.csv: 5 owners per sequence, drawn (seeded) among the
  long-lived tracks (at least max(5 s, 30 % of the sequence), else the 5 longest), their
  phones synthesised from their lifted paths by `trackfuse.sim.realdata.phones_for_tracks`
  (IMU, timing, clock offsets up to 0.2 s) with the FTM readings replaced by the
  `ftm_error` model (NLOS episodes start 10x more often while the owner's visibility < 0.5).

Split by sequence (fixed; never tune on TEST): `TUNE` holds the sequences the issue that asked
for this corpus had already looked at (MOT17-02, -04, -09, PETS09-S2L1) plus TUD-Stadtmitte,
ETH-Bahnhof and ADL-Rundle-6; `TEST` holds the others.

    python -m trackfuse.experiments.realtraj --out /tmp/realtraj                # build
    python -m trackfuse.experiments.realtraj --out /tmp/realtraj --evaluate RUN  # baseline

`--evaluate RUN` tracks every sequence end to end (`trackfuse.run.track_sequence`,
detector "file", phones on, and camera-only) and writes RUN/results.json and RUN/results.md:
per sequence and sensor model phone_IDP and owner_phone_recall (owner coverage), and the
owners' ID switches, identity recall and IDF1 against camera-only, plus the whole IDF1.
`--matcher KEY=VALUE` overrides MatcherConfig fields for the run (tuning; offline.KEY the
OfflineConfig's, e.g. offline.margin, the abstention margin of the final phone assignment).

Results: docs/phone-identity.md holds the current figures with their commands (test split,
seed 0, "uncalibrated-correlated", the defaults: phone IDP 0.875 at owner coverage 0.524,
pooled). The first matcher this corpus measured, with the greedy whole-track assignment, gave
0.305 / 0.237 on test, and 0.701 / 0.469 with the uncalibrated-phone settings and its
abstaining margin.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np

from trackfuse.association.matcher import UNCALIBRATED_PHONES
from trackfuse.io import datasets as ds
from trackfuse.sim.ftm_error import (
    FTM_MODELS,
    DepthErrorConfig,
    FtmErrorConfig,
    noisy_depth,
    with_ftm_error,
)

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"

#: short name -> path under shared/data
SEQUENCES: dict[str, str] = {
    "MOT17-02": "MOT17/train/MOT17-02-FRCNN",
    "MOT17-04": "MOT17/train/MOT17-04-FRCNN",
    "MOT17-05": "MOT17/train/MOT17-05-FRCNN",
    "MOT17-09": "MOT17/train/MOT17-09-FRCNN",
    "MOT17-10": "MOT17/train/MOT17-10-FRCNN",
    "MOT17-11": "MOT17/train/MOT17-11-FRCNN",
    "MOT17-13": "MOT17/train/MOT17-13-FRCNN",
    "PETS09-S2L1": "MOT15/train/PETS09-S2L1",
    "TUD-Stadtmitte": "MOT15/train/TUD-Stadtmitte",
    "ETH-Bahnhof": "MOT15/train/ETH-Bahnhof",
    "ETH-Pedcross2": "MOT15/train/ETH-Pedcross2",
    "ETH-Sunnyday": "MOT15/train/ETH-Sunnyday",
    "ADL-Rundle-6": "MOT15/train/ADL-Rundle-6",
    "ADL-Rundle-8": "MOT15/train/ADL-Rundle-8",
    "Venice-2": "MOT15/train/Venice-2",
    "MOT20-01": "MOT20/train/MOT20-01",
}
TUNE: tuple[str, ...] = (
    "MOT17-02",
    "MOT17-04",
    "MOT17-09",
    "PETS09-S2L1",
    "TUD-Stadtmitte",
    "ETH-Bahnhof",
    "ADL-Rundle-6",
)
TEST: tuple[str, ...] = tuple(s for s in SEQUENCES if s not in TUNE)
#: the sensor models built by default
MODELS: tuple[str, ...] = ("calibrated-iid", "correlated", "uncalibrated-correlated")
N_OWNERS = 5


def _sensor_config(ftm_rate_hz: float | None = None):  # noqa: ANN202
    """The phones' sensor model (`ftm_rate_hz`: FTM readings per second, None: the
    simulator's 3 Hz)."""
    from trackfuse.sim.sensors import SensorConfig

    # FTM noise, NLOS and dropouts come from ftm_error instead (`build_sequence`): the
    # simulator's own FTM model is the legacy one, switched off
    return SensorConfig(
        ftm_model="legacy",
        smooth_s=0.5,
        ftm_sigma_m=0.0,
        ftm_nlos_prob=0.0,
        ftm_nlos_prob_blocked=0.0,
        ftm_dropout_prob=0.0,
        ftm_outage_prob=0.0,
        clock_offset_max_s=0.2,
        **({} if ftm_rate_hz is None else {"ftm_rate_hz": float(ftm_rate_hz)}),
    )


def choose_owners(gt: ds.GroundTruth, frame_rate: float, rng: np.random.Generator) -> list[int]:
    """N_OWNERS long-lived gt ids (evaluated rows): among tracks of at least max(5 s, 30 % of
    the sequence's span) frames, else the N_OWNERS longest."""
    uniq, counts = np.unique(gt.ids, return_counts=True)
    span = int(gt.frames.max() - gt.frames.min() + 1)
    need = max(5.0 * frame_rate, 0.3 * span)
    long = uniq[counts >= need]
    if len(long) >= N_OWNERS:
        return sorted(int(x) for x in rng.choice(long, size=N_OWNERS, replace=False))
    return sorted(int(x) for x in uniq[np.argsort(-counts, kind="stable")[:N_OWNERS]])


def _detections(
    gt: ds.GroundTruth,
    heights: Mapping[int, float],
    fy: float,
    size: tuple[int, int],
    n_frames: int,
    rng: np.random.Generator,
    depth_cfg: DepthErrorConfig,
) -> ds.DetectionTable:
    vis = np.where(np.isfinite(gt.visibility), gt.visibility, 0.8)
    p_det = np.clip((vis - 0.1) / 0.4, 0.0, 1.0) * 0.96
    keep = rng.random(len(gt.frames)) < p_det
    f, b = gt.frames[keep], gt.tlwh[keep].copy()
    h_person = np.array([heights[int(i)] for i in gt.ids[keep]])
    true_depth = fy * h_person / b[:, 3]
    n = len(f)
    cx = b[:, 0] + b[:, 2] / 2 + rng.normal(0, 0.03, n) * b[:, 2]
    cy = b[:, 1] + b[:, 3] / 2 + rng.normal(0, 0.02, n) * b[:, 3]
    w = b[:, 2] * np.exp(rng.normal(0, 0.04, n))
    h = b[:, 3] * np.exp(rng.normal(0, 0.04, n))
    score = np.clip(0.55 + 0.4 * vis[keep] + rng.normal(0, 0.08, n), 0.05, 1.0)
    depth = noisy_depth(true_depth, rng, depth_cfg)
    # false positives: about one per 4 frames, person-sized, low scores
    n_fp = int(rng.poisson(0.25 * n_frames))
    fw, fh = size
    med_h = float(np.median(b[:, 3])) if n else fh / 5
    hh = np.minimum(med_h * np.exp(rng.normal(0, 0.3, n_fp)), 0.9 * fh)
    ww = hh * 0.4
    fp = np.stack([rng.uniform(0, fw - ww), rng.uniform(0, fh - hh), ww, hh], -1)
    tlwh = np.concatenate([np.stack([cx - w / 2, cy - h / 2, w, h], -1), fp])
    frames = np.concatenate([f, rng.integers(1, n_frames + 1, n_fp)])
    scores = np.concatenate([score, rng.uniform(0.1, 0.6, n_fp)])
    depths = np.concatenate([depth, noisy_depth(fy * 1.7 / hh, rng, depth_cfg)])
    order = np.argsort(frames, kind="stable")
    return ds.DetectionTable(
        frames[order], np.round(tlwh[order], 2), np.round(scores[order], 3),
        np.round(depths[order], 3),
    )  # fmt: skip


def build_sequence(
    name: str,
    out: Path,
    models: Sequence[str] = MODELS,
    *,
    seed: int = 0,
    data: Path = DATA,
    ftm_configs: Mapping[str, FtmErrorConfig] | None = None,
    ftm_rate_hz: float | None = None,
) -> dict[str, Path]:
    """Write OUT/<model>/<name>/ for each model; returns {model: folder} (`ftm_rate_hz`: the
    phones' FTM readings per second, default the simulator's 3 Hz)."""
    from trackfuse.sim.realdata import phones_for_tracks
    from trackfuse.sim.scene import phone_tables

    src = ds.Sequence.open(data / SEQUENCES[name])
    info = src.info
    gt_all = src.gt
    if gt_all is None:
        raise ValueError(f"{src.path}: no ground truth")
    gt = gt_all.subset(gt_all.evaluated)
    w, h = info.image_size
    camera = ds.CameraModel.default(w, h)
    rng = np.random.default_rng([seed, sum(name.encode())])
    owners_gt = choose_owners(gt, info.frame_rate, rng)
    heights = {int(i): float(np.clip(rng.normal(1.7, 0.07), 1.5, 1.95)) for i in np.unique(gt.ids)}
    det = _detections(gt, heights, camera.fy, (w, h), info.seq_length, rng, DepthErrorConfig())
    sensor = _sensor_config(ftm_rate_hz)
    base: dict[str, object] = {}
    for gid in owners_gt:
        base[f"phone_{gid}"] = phones_for_tracks(
            gt.frames, gt.ids, gt.tlwh, info.frame_rate, camera, [gid],
            np.random.default_rng([seed, 7, gid]), sensor, person_height_m=heights[gid],
        )[gid]  # fmt: skip
    gt_depth = ds.DepthTable(
        gt.frames, gt.ids, np.array([camera.fy * heights[int(i)] for i in gt.ids]) / gt.tlwh[:, 3]
    )
    out_info = ds.SeqInfo(name, info.frame_rate, info.seq_length, w, h)
    cfgs = {**FTM_MODELS, **(ftm_configs or {})}
    # each model's FTM error is seeded by the model's place in `cfgs` (`FTM_MODELS` first), not
    # by its place in `models`: a corpus built with one model equals that model's folder of a
    # corpus built with all of them
    index = {m: i for i, m in enumerate(cfgs)}
    written: dict[str, Path] = {}
    for model in models:
        mi = index[model]
        phones = {}
        for pid, sig in base.items():
            gid = int(pid.split("_")[1])
            rows = np.flatnonzero(gt.ids == gid)
            ft = (gt.frames[rows] - 1) / info.frame_rate
            order = np.argsort(ft)
            t_true = np.asarray(sig.wifi_t) + sig.clock_offset_s
            v = gt.visibility[rows][order]
            blocked = None
            if np.isfinite(v).all():
                blocked = np.interp(t_true, ft[order], v) < 0.5
            phones[pid] = with_ftm_error(
                sig, np.random.default_rng([seed, 11, gid, mi]), cfgs[model], blocked=blocked
            )
        imu, wifi = phone_tables(phones)
        written[model] = ds.write_sequence(
            out / model / name, out_info, camera=camera, gt=gt_all, gt_depth=gt_depth, det=det, imu=imu,
            wifi=wifi, owners={pid: int(pid.split("_")[1]) for pid in phones},
        )  # fmt: skip
    src.close()
    return written


def build_corpus(
    out: str | Path,
    names: Sequence[str] | None = None,
    models: Sequence[str] = MODELS,
    *,
    seed: int = 0,
    data: Path = DATA,
    ftm_rate_hz: float | None = None,
) -> list[Path]:
    """Build every sequence (default: all of `SEQUENCES` present under `data`; `ftm_rate_hz`
    as `build_sequence`)."""
    outp = Path(out)
    names = [n for n in (names or SEQUENCES) if (data / SEQUENCES[n]).is_dir()]
    paths: list[Path] = []
    for n in names:
        paths.extend(
            build_sequence(n, outp, models, seed=seed, data=data, ftm_rate_hz=ftm_rate_hz).values()
        )
    split = {"tune": [n for n in names if n in TUNE], "test": [n for n in names if n in TEST]}
    (outp / "split.json").write_text(json.dumps(split, indent=1) + "\n")
    return paths


@contextlib.contextmanager
def matcher_overrides(overrides: Mapping[str, object]) -> Iterator[None]:
    """Within the block, a PhoneMatcher built without a config gets MatcherConfig(**overrides)
    (keys "offline.FIELD" go to the `association.offline.OfflineConfig` the pipeline builds,
    "paths.FIELD" to its `association.phone_paths.PathConfig`, "pipeline.FIELD" to the
    `PipelineConfig` that `trackfuse.run.build_pipeline` makes)."""
    from trackfuse.association import matcher as M
    from trackfuse.association import offline as O
    from trackfuse.association import phone_paths as PP

    off = {k.split(".", 1)[1]: v for k, v in overrides.items() if k.startswith("offline.")}
    pth = {k.split(".", 1)[1]: v for k, v in overrides.items() if k.startswith("paths.")}
    pip = {k.split(".", 1)[1]: v for k, v in overrides.items() if k.startswith("pipeline.")}
    mat = {k: v for k, v in overrides.items()
           if not k.startswith(("offline.", "paths.", "pipeline."))}  # fmt: skip
    cfg = M.MatcherConfig(**mat)  # fails early on a bad field
    O.OfflineConfig(**off)
    PP.PathConfig(**pth)
    import trackfuse.run as RUN

    RUN.PipelineConfig(**pip)
    orig, orig_off, orig_path = M.PhoneMatcher.__init__, O.OfflineConfig, PP.PathConfig
    orig_pipe = RUN.PipelineConfig

    def init(self, config=None, **kw):  # noqa: ANN001, ANN003, ANN202
        orig(self, config if config is not None else cfg, **kw)

    def offline_config(**kw):  # noqa: ANN003, ANN202
        return orig_off(**{**off, **kw})

    if mat:
        M.PhoneMatcher.__init__ = init  # type: ignore[method-assign]

    def path_config(**kw):  # noqa: ANN003, ANN202
        return orig_path(**{**pth, **kw})

    if off:
        O.OfflineConfig = offline_config  # type: ignore[assignment,misc]

    def pipeline_config(**kw):  # noqa: ANN003, ANN202
        return orig_pipe(**{**kw, **pip})

    if pth:
        PP.PathConfig = path_config  # type: ignore[assignment,misc]
    if pip:
        RUN.PipelineConfig = pipeline_config  # type: ignore[assignment,misc]
    try:
        yield
    finally:
        RUN.PipelineConfig = orig_pipe  # type: ignore[misc]
        M.PhoneMatcher.__init__ = orig  # type: ignore[method-assign]
        O.OfflineConfig = orig_off  # type: ignore[misc]
        PP.PathConfig = orig_path  # type: ignore[misc]


def _owner_metrics(seq_dir: Path, tracks_dir: Path) -> dict[str, float]:
    """IDSW, IDR, IDF1 of the phone owners' gt boxes only."""
    from trackfuse.io.datasets import read_mot_file
    from trackfuse.metrics.evaluate import evaluate_sequence

    seq = ds.Sequence.open(seq_dir)
    gt, owners = seq.gt, seq.owners or {}
    m = np.isin(gt.ids, list(owners.values()))
    frames, ids, tlwh, _ = read_mot_file(tracks_dir / "tracks.txt")
    ev = evaluate_sequence(
        gt.frames[m], gt.ids[m], gt.tlwh[m], frames, ids, tlwh,
        num_frames=seq.info.seq_length, frame_rate=seq.info.frame_rate,
        gt_consider=gt.consider[m].astype(np.int64), gt_classes=gt.classes[m],
    ).metrics()  # fmt: skip
    out = {k: float(ev[k]) for k in ("IDSW", "IDR", "IDF1") if k in ev}
    out["frames"] = float((m & gt.evaluated).sum())  # the coverage's denominator
    return out


CALIBRATE = "auto"  # the tracker's self-calibration (`--calibrate`)
#: the matcher settings for phones that may be uncalibrated (the online matcher's FTM offset
#: interval and depth std growth; chosen on TUNE), used by `trackfuse experiments association
#: --real` unless overridden
REAL_MATCHER: dict[str, object] = {
    k: list(v) if isinstance(v, tuple) else v for k, v in UNCALIBRATED_PHONES.items()
}
#: the IDP-vs-coverage curve's values of the operating point (`curve_knob`; the default,
#: PathConfig.window_accept 0.98, is the main run)
CURVE_ACCEPTS: tuple[float, ...] = (0.6, 0.8, 0.9, 0.95, 0.97, 0.99)


def _knob(results: Mapping) -> tuple[str, float]:
    """The curve's knob as `evaluate` recorded it (older results: `curve_knob()` now)."""
    got = results.get("curve_knob")
    return (str(got[0]), float(got[1])) if got else curve_knob()


def curve_knob() -> tuple[str, float]:
    """(override key, default value) of the curve's operating point: PathConfig's
    `window_accept` with window labels (the default), else its track-wide `accept`."""
    from trackfuse.association.phone_paths import PathConfig

    cfg = PathConfig()
    if cfg.label_windows:
        return "paths.window_accept", cfg.window_accept
    return "paths.accept", cfg.accept


def run_one(seq_dir: Path, out_dir: Path, *, phones: bool = True) -> dict[str, float]:
    """Track one sequence end to end and evaluate it (whole and owners-only metrics)."""
    from trackfuse.run import track_sequence

    t0 = time.perf_counter()
    track_sequence(
        seq_dir, out_dir, detector="file", phones=phones, progress=False, calibrate=CALIBRATE
    )
    res = score_one(seq_dir, out_dir)
    res["seconds"] = time.perf_counter() - t0
    return res


def curve_one(
    seq_dir: Path, out_dir: Path, accepts: Sequence[float]
) -> tuple[dict[str, float], dict[float, dict[str, float]]]:
    """Track one sequence end to end with phones once, then re-decide the phones (and the
    stitching) at each value in `accepts` of `curve_knob()` (`Pipeline.finish` again); returns
    (the default operating point's metrics, {accept: metrics}). Outputs go to out_dir (the
    default) and out_dir/accept-A/."""
    from trackfuse.io.datasets import Sequence as Seq
    from trackfuse.io.datasets import write_tracks
    from trackfuse.io.joins import write_joins
    from trackfuse.run import build_pipeline, run_sequence

    t0 = time.perf_counter()
    seq = Seq.open(seq_dir)
    try:
        pipe = build_pipeline(seq, detector="file", phones=True, calibrate=CALIBRATE)
        tracks = run_sequence(pipe, seq)
        write_tracks(out_dir, tracks, seq.info.image_size)
        write_joins(out_dir / "joins.json", pipe.joins)
        res = score_one(seq_dir, out_dir)
        res["seconds"] = time.perf_counter() - t0
        curve: dict[float, dict[str, float]] = {}
        knob, _ = curve_knob()
        for a in accepts:
            with matcher_overrides({knob: float(a)}):
                tr = pipe.finish()
            d = out_dir / f"accept-{a:g}"
            write_tracks(d, tr, seq.info.image_size)
            write_joins(d / "joins.json", pipe.joins)
            curve[float(a)] = score_one(seq_dir, d)
    finally:
        seq.close()
    return res, curve


_KEYS = ("IDF1", "IDSW", "HOTA", "MOTA", "phone_IDP", "owner_phone_recall",
         "owner_phone_recall_tracked", "phone_assigned_track_frames",
         "phone_correct_track_frames", "phone_owner_frames", "phone_owner_frames_tracked",
         "joins_phone_all", "joins_phone_all_wrong", "joins_motion", "joins_motion_wrong")  # fmt: skip


def score_one(seq_dir: Path, out_dir: Path) -> dict[str, float]:
    """Evaluate one tracker output (whole-sequence and owners-only metrics)."""
    from trackfuse.metrics.evaluate import evaluate_folder

    ev = evaluate_folder(seq_dir, out_dir).metrics()
    res = {k: float(ev[k]) for k in _KEYS if k in ev and ev[k] is not None}
    res.update({f"owner_{k}": v for k, v in _owner_metrics(seq_dir, out_dir).items()})
    return res


def evaluate(
    corpus: str | Path,
    run: str | Path,
    *,
    models: Sequence[str] = MODELS,
    split: str = "tune",
    camera_only: bool = True,
    overrides: Mapping[str, object] | None = None,
    names: Sequence[str] | None = None,
    accepts: Sequence[float] = (),
) -> dict:
    """Track and evaluate `split` ("tune", "test" or "all") of a built corpus; write
    RUN/results.json and RUN/results.md and return the results. With `accepts`, also the
    IDP-vs-coverage curve over those values of `curve_knob()` (results["curves"])."""
    corpus, run = Path(corpus), Path(run)
    sel = names or {"tune": TUNE, "test": TEST, "all": tuple(SEQUENCES)}[split]
    results: dict = {"split": split, "overrides": dict(overrides or {}), "models": {}}
    if accepts:
        results["curves"] = {}
    with matcher_overrides(overrides or {}):
        if accepts:  # the knob under these overrides (label_windows may be off)
            results["curve_knob"] = list(curve_knob())
        for model in models:
            per = results["models"].setdefault(model, {})
            for n in sel:
                sd = corpus / model / n
                if not sd.is_dir():
                    continue
                if accepts:
                    per[n], cv = curve_one(sd, run / model / n, accepts)
                    results["curves"].setdefault(model, {})[n] = {str(a): v for a, v in cv.items()}
                else:
                    per[n] = run_one(sd, run / model / n)
                print(model, n, json.dumps({k: round(v, 3) for k, v in per[n].items()}),
                      flush=True)  # fmt: skip
    if camera_only:
        per = results["camera_only"] = {}
        for n in sel:
            sd = corpus / models[0] / n
            if sd.is_dir():
                per[n] = run_one(sd, run / "camera" / n, phones=False)
                print("camera", n, json.dumps({k: round(v, 3) for k, v in per[n].items()}),
                      flush=True)  # fmt: skip
    run.mkdir(parents=True, exist_ok=True)
    (run / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    (run / "results.md").write_text(results_table(results))
    return results


def rescore(corpus: str | Path, run: str | Path) -> dict:
    """Re-evaluate the tracker outputs of an earlier `evaluate` run (RUN/results.json) without
    tracking again; rewrites RUN/results.json and results.md."""
    corpus, run = Path(corpus), Path(run)
    results = json.loads((run / "results.json").read_text())
    models = list(results["models"])
    for model, per in results["models"].items():
        for n in per:
            per[n] = {**per[n], **score_one(corpus / model / n, run / model / n)}
    for n in results.get("camera_only", {}):
        results["camera_only"][n] = {
            **results["camera_only"][n],
            **score_one(corpus / models[0] / n, run / "camera" / n),
        }
    (run / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    (run / "results.md").write_text(results_table(results))
    return results


def summarize(per: Mapping[str, Mapping[str, float]]) -> dict[str, float]:
    """Pooled (frame-weighted-free) means over sequences: IDP, coverage and owners' metrics."""
    keys = ("phone_IDP", "owner_phone_recall", "owner_IDSW", "owner_IDR", "IDF1", "owner_IDF1")
    out: dict[str, float] = {}
    for k in keys:
        v = [float(r[k]) for r in per.values() if k in r and np.isfinite(r[k])]
        out[k] = (
            float(np.sum(v)) if k == "owner_IDSW" else (float(np.mean(v)) if v else float("nan"))
        )
    a = sum(r.get("phone_assigned_track_frames", 0.0) for r in per.values())
    c = sum(r.get("phone_correct_track_frames", 0.0) for r in per.values())
    o = sum(r.get("phone_owner_frames", r.get("owner_frames", 0.0)) for r in per.values())
    oc = sum(r.get("phone_owner_frames", 0.0) * np.nan_to_num(r.get("owner_phone_recall", 0.0))
             for r in per.values())  # fmt: skip
    ot = sum(r.get("phone_owner_frames_tracked", 0.0) for r in per.values())
    out["pooled_IDP"] = c / a if a else float("nan")
    out["pooled_coverage"] = oc / o if o else float("nan")
    out["pooled_coverage_tracked"] = oc / ot if ot else float("nan")
    idp = [float(r.get("phone_IDP", 0.0)) if np.isfinite(r.get("phone_IDP", np.nan)) else 0.0
           for r in per.values()]  # fmt: skip
    out["min_IDP"] = float(min(idp)) if idp else float("nan")
    for k in ("joins_phone_all", "joins_phone_all_wrong", "joins_motion", "joins_motion_wrong"):
        out[k] = float(sum(r.get(k, 0.0) for r in per.values()))
    return out


def results_table(results: Mapping) -> str:
    lines = [f"# real-trajectory corpus, split {results['split']}", ""]
    if results.get("overrides"):
        lines += [f"matcher overrides: {results['overrides']}", ""]
    cols = ("phone_IDP", "owner_phone_recall", "owner_IDSW", "owner_IDR", "IDF1")
    lines += ["| model | sequence | " + " | ".join(cols) + " |",
              "|---|---|" + "---|" * len(cols)]  # fmt: skip
    groups = dict(results["models"])
    if "camera_only" in results:
        groups["camera-only"] = results["camera_only"]
    for model, per in groups.items():
        for n, r in per.items():
            vals = [f"{r.get(c, float('nan')):.3f}" if c != "owner_IDSW" else
                    f"{r.get(c, float('nan')):.0f}" for c in cols]  # fmt: skip
            lines.append(f"| {model} | {n} | " + " | ".join(vals) + " |")
        s = summarize(per)
        vals = [f"{s.get(c, float('nan')):.3f}" if c != "owner_IDSW" else
                f"{s.get(c, float('nan')):.0f}" for c in cols]  # fmt: skip
        lines.append(
            f"| {model} | **mean** (min IDP {s['min_IDP']:.3f}) | " + " | ".join(vals) + " |"
        )
        if np.isfinite(s["pooled_IDP"]):
            lines.append(
                f"| {model} | pooled: IDP {s['pooled_IDP']:.3f}, coverage "
                f"{s['pooled_coverage']:.3f} (of tracked owner frames "
                f"{s['pooled_coverage_tracked']:.3f}); phone joins right / wrong "
                f"{s['joins_phone_all'] - s['joins_phone_all_wrong']:.0f} / "
                f"{s['joins_phone_all_wrong']:.0f} (trackfuse.metrics.joins) | | | | | |"
            )
    for model, per_seq in results.get("curves", {}).items():
        lines += ["", f"IDP against owner coverage, {model} (pooled over the split; "
                  f"PathConfig.{_knob(results)[0].split('.')[1]} from high coverage to high "
                  "precision):", "",
                  "| accept | phone IDP | owner coverage | of tracked owner frames | "
                  "min IDP over sequences |", "|---:|---:|---:|---:|---:|"]  # fmt: skip
        for a, s in curve_summary(per_seq).items():
            lines.append(f"| {a:g} | {s['pooled_IDP']:.3f} | {s['pooled_coverage']:.3f} | "
                         f"{s['pooled_coverage_tracked']:.3f} | {s['min_IDP']:.3f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def curve_summary(per_seq: Mapping[str, Mapping[str, Mapping[str, float]]]) -> dict[float, dict]:
    """{accept: `summarize` over sequences} from results["curves"][model]."""
    accepts = sorted({float(a) for cv in per_seq.values() for a in cv})
    return {a: summarize({n: cv[str(a)] for n, cv in per_seq.items() if str(a) in cv})
            for a in accepts}  # fmt: skip


def plot_curves(
    results: Mapping, path: str | Path, *, target: tuple[float, float] = (0.6, 0.85)
) -> Path:
    """IDP against owner coverage (one line per sensor model, `curve_knob()`'s value at each
    point; the default operating point filled) with the target corner; PNG at `path`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.2, 4.0))
    _, default = _knob(results)
    for model, per_seq in results.get("curves", {}).items():
        cs = curve_summary(per_seq)
        main = summarize(results["models"][model])
        pts = sorted([(a, s["pooled_coverage"], s["pooled_IDP"]) for a, s in cs.items()]
                     + [(default, main["pooled_coverage"], main["pooled_IDP"])])  # fmt: skip
        (ln,) = ax.plot([p[1] for p in pts], [p[2] for p in pts], "o-", ms=4, label=model)
        ax.plot(main["pooled_coverage"], main["pooled_IDP"], "o", ms=9, color=ln.get_color())
        for a, x, y in pts:
            ax.annotate(f"{a:g}", (x, y), textcoords="offset points", xytext=(4, 3), fontsize=7)
    ax.axvline(target[0], color="grey", lw=0.8, ls="--")
    ax.axhline(target[1], color="grey", lw=0.8, ls="--")
    ax.fill_between([target[0], 1.0], target[1], 1.0, color="green", alpha=0.07, label="target")
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(0.0, 1.02)
    ax.set_xlabel("owner coverage (owner frames carrying their phone)")
    ax.set_ylabel("phone IDP")
    ax.set_title(f"real-trajectory corpus, {results.get('split', '')} split", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _parse_value(v: str) -> object:
    try:
        return json.loads(v)
    except json.JSONDecodeError:
        return v


def parse_overrides(pairs: Sequence[str]) -> dict[str, object]:
    """KEY=VALUE strings -> `matcher_overrides` keys and values (JSON where it parses,
    else the string). Raises ValueError naming the pairs without "="."""
    bad = [kv for kv in pairs if "=" not in kv]
    if bad:
        raise ValueError(f"expected KEY=VALUE, got {' '.join(bad)}")
    return {k: _parse_value(v) for k, v in (kv.split("=", 1) for kv in pairs)}


def split_folders(corpus: Path, split: str, model: str = "uncalibrated-correlated") -> list[Path]:
    """The sequence folders of `split` ("tune" or "test") for one sensor model of a corpus,
    building the corpus (every default model) there first when it is absent."""
    if not (corpus / "split.json").is_file():
        build_corpus(corpus)
    names = TUNE if split == "tune" else TEST
    return [f for f in (corpus / model / n for n in names) if f.is_dir()]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m trackfuse.experiments.realtraj", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--out", required=True, help="corpus folder (written unless it exists)")
    p.add_argument("--data", default=str(DATA), help="shared/data")
    p.add_argument("--models", nargs="+", default=list(MODELS), choices=sorted(FTM_MODELS))
    p.add_argument("--sequences", nargs="+", default=None, choices=sorted(SEQUENCES))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--ftm-rate-hz", type=float, default=None,
                   help="FTM readings per second of the phones built (default 3)")  # fmt: skip
    p.add_argument("--rebuild", action="store_true", help="rebuild an existing corpus")
    p.add_argument("--evaluate", metavar="RUN", help="track + evaluate into RUN")
    p.add_argument("--split", default="tune", choices=("tune", "test", "all"))
    p.add_argument("--no-camera-only", action="store_true")
    p.add_argument(
        "--calibrate",
        default="auto",
        choices=("auto", "off"),
        help="the tracker's self-calibration (default auto)",
    )
    p.add_argument("--rescore", metavar="RUN", help="re-evaluate an earlier RUN's outputs")
    p.add_argument("--matcher", nargs="*", default=[], metavar="KEY=VALUE")
    p.add_argument(
        "--curve",
        nargs="*",
        type=float,
        default=[],
        metavar="ACCEPT",
        help="also the IDP-vs-coverage curve at these values of the operating point "
        "(PathConfig.window_accept, or accept when label_windows is off)",
    )
    a = p.parse_args(argv)
    out = Path(a.out)
    global CALIBRATE
    CALIBRATE = a.calibrate
    if a.ftm_rate_hz is not None:
        if not 0.1 <= a.ftm_rate_hz <= 100.0:
            p.error(f"--ftm-rate-hz must be in [0.1, 100], got {a.ftm_rate_hz}")
        if (out / "split.json").is_file() and not a.rebuild:
            p.error(f"--ftm-rate-hz builds a corpus, but {out} already holds one; give --rebuild")
    if a.rebuild or not (out / "split.json").is_file():
        paths = build_corpus(out, a.sequences, a.models, seed=a.seed, data=Path(a.data),
                             ftm_rate_hz=a.ftm_rate_hz)  # fmt: skip
        print(f"wrote {len(paths)} sequence folders under {out}")
    if a.rescore:
        print(results_table(rescore(out, a.rescore)))
    if a.evaluate:
        try:
            over = parse_overrides(a.matcher)
        except ValueError as e:
            p.error(f"--matcher: {e}")
        res = evaluate(out, a.evaluate, models=a.models, split=a.split,
                       camera_only=not a.no_camera_only, overrides=over,
                       names=a.sequences, accepts=a.curve)  # fmt: skip
        print(results_table(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
