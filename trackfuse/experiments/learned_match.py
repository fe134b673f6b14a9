"""Train the small learned matching function and compare it with the physics matcher.

`--train` fits `association.learned_match.LearnedMatch` (a tiny MLP over transferable window
features) on the simulator's train seeds (campus, crowd, street) and on the real-trajectory
corpus' TUNE sequences (every FTM model built), never on TEST. Each training row is one
(track, phone, window of `window_s`) with ground-truth tracks: the phone's owner is the
positive, and the negatives come from the same scene and window: the `k_hard` people whose
ranges fit the phone best (people near each other in range) plus `k_rand` others. The
simulator's val seeds are held out to report the fit.

`--compare` scores ground-truth tracks (cut into `segment_s` pieces, as a tracker would
fragment them) of every real-trajectory sequence against every phone three ways: physics
(`association.offline.track_phone_scores`), learned (`LearnedMatch.track_scores`) and
physics + lambda x learned (lambda chosen on TUNE), assigns phones with
`association.offline.assign_phones` while sweeping the acceptance margin, and reports IDP
against owner coverage on TEST per FTM model, plus a per-sequence table at the operating
point (margin, and lambda) chosen on TUNE.

`--cv` chooses the model size without TEST: leave one TUNE sequence out (all FTM models),
fit on the rest plus the simulator, score the held-out sequence, pool the folds
(`cross_validate`).

    python -m trackfuse.experiments.learned_match --train --out DIR [--corpus /tmp/realtraj]
    python -m trackfuse.experiments.learned_match --cv --out DIR
    python -m trackfuse.experiments.learned_match --compare --out DIR [--weights FILE]

Writes DIR/learned_match.json (weights: DIR/learned_match_weights.json with --train),
DIR/learned_match.md and DIR/learned_match.png. `compare(corpus, out)` is the function the
`trackfuse experiments association` suite can call.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from trackfuse import geometry as geo
from trackfuse.association.learned_match import (
    FEATURES,
    LearnedMatch,
    PairSeries,
    pair_series,
    window_features,
)
from trackfuse.association.streams import SceneStream
from trackfuse.types import Source, State, Track

F64 = NDArray[np.float64]

__all__ = [
    "CompareProtocol",
    "TrainProtocol",
    "compare",
    "fit",
    "stream_rows",
    "train",
]

VARIANTS = ("physics", "learned", "physics+learned")
#: the physics matcher's settings for the real-trajectory corpus (trackfuse.experiments.realtraj:
#: an unknown FTM offset in [-0.3, 3] m and depth error growing with range)
PHYSICS_MATCHER = {"ftm_offset_range_m": (-0.3, 3.0), "depth_rel_std_per_m": 0.005}
#: acceptance margins swept (score units: LLR for learned, the matcher's evidence for physics)
MARGINS = (0.0, *(float(f"{v:.3g}") for v in np.geomspace(0.1, 1000.0, 29)))
LAMBDAS = (1.0, 3.0, 10.0, 20.0, 30.0, 50.0, 100.0)


# -- streams as arrays -----------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class StreamArrays:
    """A SceneStream on its frame grid: people (gt ids) x frames and phones x frames."""

    name: str
    person_ids: NDArray[np.int64]  # (N,)
    layouts: F64  # (N, F, 5), NaN where not shown
    phone_ids: list[str]
    tables: object  # offline.PhoneTables
    owners: dict[str, int]
    camera: object
    frame_rate: float


def stream_arrays(stream: SceneStream) -> StreamArrays:
    """People x frames layouts and the phone tables of a SceneStream."""
    from trackfuse.association.offline import phone_frame_tables

    f = len(stream.times)
    pid = np.unique(
        np.concatenate([np.asarray(i, np.int64) for i in stream.ids] or [np.zeros(0, np.int64)])
    )
    row = {int(p): k for k, p in enumerate(pid.tolist())}
    lay = np.full((len(pid), f, 5), np.nan)
    for k in range(f):
        ids = np.asarray(stream.ids[k]).tolist()
        if ids:
            lay[[row[int(i)] for i in ids], k] = stream.layouts[k]
    tables = phone_frame_tables(stream.phones, stream.times)
    return StreamArrays(stream.name, pid, lay, list(tables.ids), tables, dict(stream.owners),
                        stream.camera, float(stream.frame_rate))  # fmt: skip


def _series(sa: StreamArrays, lm: LearnedMatch) -> PairSeries:
    rng = geo.track_range(sa.layouts, sa.camera)
    pos = geo.ground_positions(sa.layouts, sa.camera)
    lag = max(1, round(lm.motion_s * sa.frame_rate))
    return pair_series(sa.tables.times, rng, pos, sa.tables.imu, sa.tables.ftm[..., 0], lag)


# -- training rows ---------------------------------------------------------------------------
def stream_rows(
    stream: SceneStream,
    lm: LearnedMatch,
    rng: np.random.Generator,
    *,
    stride_s: float = 2.5,
    k_hard: int = 4,
    k_rand: int = 2,
) -> tuple[F64, F64]:
    """Training rows of one scene: features (M, K) and labels (M,) 1 = owner, 0 = other.

    Windows of `lm.window_s` every `stride_s`; per phone and window, the owner (when shown
    with enough readings) and up to `k_hard` + `k_rand` other people: the hard ones are
    those whose ranges fit the phone's best (smallest offset excess + MAD + slope x window:
    people near each other in range), the others drawn at random."""
    sa = stream_arrays(stream)
    s = _series(sa, lm)
    f = len(s.times)
    nwin = max(2, round(lm.window_s * sa.frame_rate))
    stride = max(1, round(stride_s * sa.frame_rate))
    owner_row = {p: int(np.flatnonzero(sa.person_ids == g)[0]) for p, g in sa.owners.items()
                 if p in sa.phone_ids and (sa.person_ids == g).any()}  # fmt: skip
    ix = {n: i for i, n in enumerate(FEATURES)}
    xs, ys = [], []
    for a in range(0, max(1, f - nwin + 1), stride):
        sub = s.window(slice(a, a + nwin))
        feats, ok = window_features(
            sub, offset_prior_m=lm.offset_prior_m, min_readings=lm.min_readings
        )
        for j, pid in enumerate(sa.phone_ids):
            own = owner_row.get(pid)
            if own is not None and ok[own, j]:
                xs.append(feats[own, j])
                ys.append(1.0)
            others = np.flatnonzero(
                ok[:, j] & (np.arange(len(ok)) != (own if own is not None else -1))
            )
            if len(others) == 0:
                continue
            fo = feats[others, j]
            d = (np.nan_to_num(fo[:, ix["offset_excess"]], nan=9.0)
                 + np.exp(np.nan_to_num(fo[:, ix["log_mad"]], nan=2.0))
                 + np.nan_to_num(fo[:, ix["abs_slope"]], nan=1.0) * lm.window_s)  # fmt: skip
            order = np.argsort(d, kind="stable")
            hard = others[order[:k_hard]]
            rest = others[order[k_hard:]]
            pick = list(hard) + list(rng.permutation(rest)[:k_rand])
            for i in pick:
                xs.append(feats[i, j])
                ys.append(0.0)
    if not xs:
        return np.zeros((0, len(FEATURES))), np.zeros(0)
    return np.asarray(xs), np.asarray(ys)


def fit(
    x: F64,
    y: F64,
    *,
    hidden: int = 16,
    epochs: int = 800,
    lr: float = 0.01,
    weight_decay: float = 1e-3,
    seed: int = 0,
    template: LearnedMatch | None = None,
) -> LearnedMatch:
    """Fit the MLP (hidden 0: logistic regression) with class-balanced binary cross-entropy
    (full batch, Adam, L2 `weight_decay`), so the logit estimates the LLR. x (M, K), y (M,)."""
    import torch

    if x.ndim != 2 or x.shape[1] != len(FEATURES) or len(y) != len(x):
        raise ValueError(f"fit needs x (M, {len(FEATURES)}) and y (M,), got {x.shape}, {y.shape}")
    if not (0 < y.sum() < len(y)):
        raise ValueError("fit needs both positive and negative rows")
    torch.manual_seed(seed)
    with np.errstate(invalid="ignore"):
        mean = np.nanmean(x, axis=0)
        scale = np.nanstd(x, axis=0)
    mean = np.nan_to_num(mean)
    scale = np.where(np.isfinite(scale) & (scale > 1e-6), scale, 1.0)
    z = np.clip(np.nan_to_num((x - mean) / scale, nan=0.0), -6.0, 6.0)
    zt = torch.tensor(z, dtype=torch.float32)
    yt = torch.tensor(y, dtype=torch.float32)
    npos, nneg = float(y.sum()), float(len(y) - y.sum())
    wt = torch.where(yt > 0.5, 0.5 / npos, 0.5 / nneg) * len(y)
    k = len(FEATURES)
    gen = torch.Generator().manual_seed(seed)
    if hidden > 0:
        w1 = torch.nn.Parameter(torch.randn(k, hidden, generator=gen) / math.sqrt(k))
        b1 = torch.nn.Parameter(torch.zeros(hidden))
        w2 = torch.nn.Parameter(torch.randn(hidden, generator=gen) / math.sqrt(hidden))
        params = [w1, b1, w2]
    else:
        w2 = torch.nn.Parameter(torch.zeros(k))
        params = [w2]
    b2 = torch.nn.Parameter(torch.zeros(()))
    params.append(b2)
    opt = torch.optim.Adam(params, lr=lr)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a few hundred parameters: threads only contend
    try:
        _adam(opt, params, zt, yt, wt, hidden, epochs, weight_decay)
    finally:
        torch.set_num_threads(threads)
    t = template or LearnedMatch(
        np.zeros(k), np.ones(k), np.zeros((k, 0)), np.zeros(0), np.zeros(k), 0.0
    )
    np_ = lambda p: p.detach().numpy().astype(np.float64)  # noqa: E731
    return dataclasses.replace(
        t, mean=mean, scale=scale,
        w1=np_(w1) if hidden > 0 else np.zeros((k, 0)), b1=np_(b1) if hidden > 0 else np.zeros(0),
        w2=np_(w2), b2=float(b2.detach()),
    )  # fmt: skip


def _adam(opt, params, zt, yt, wt, hidden: int, epochs: int, weight_decay: float) -> None:  # noqa: ANN001
    """Full-batch steps of the MLP (params w1, b1, w2, b2; or w2, b2 without hidden)."""
    import torch

    for _ in range(epochs):
        opt.zero_grad()
        if hidden > 0:
            w1, b1, w2, b2 = params
            logit = torch.tanh(zt @ w1 + b1) @ w2 + b2
        else:
            w2, b2 = params
            logit = zt @ w2 + b2
        loss = torch.nn.functional.binary_cross_entropy_with_logits(logit, yt, weight=wt)
        reg = sum((p * p).sum() for p in params[:-1])
        (loss + weight_decay * reg).backward()
        opt.step()


def auc(score: F64, y: F64) -> float:
    """Area under the ROC curve (ties counted half); NaN without both classes."""
    pos, neg = score[y > 0.5], score[y <= 0.5]
    if len(pos) == 0 or len(neg) == 0:
        return math.nan
    order = np.argsort(np.concatenate([pos, neg]), kind="stable")
    ranks = np.empty(len(order))
    allv = np.concatenate([pos, neg])[order]
    # average ranks of ties
    _, inv, cnt = np.unique(allv, return_inverse=True, return_counts=True)
    csum = np.cumsum(cnt)
    avg = csum - (cnt - 1) / 2.0
    ranks[order] = avg[inv]
    return float((ranks[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg)))


@dataclass(frozen=True)
class TrainProtocol:
    """Sizes of `train`.

    Attributes:
        presets: simulator presets; n_sim train seeds each (`corpus_seeds("train")`), n_val
            val seeds each (held out, reported).
        frames: frames per simulated scene (None: 600).
        models: real-trajectory FTM models whose TUNE sequences are used.
        window_s, stride_s, k_hard, k_rand: rows (`stream_rows`).
        hidden, epochs, weight_decay, seed: the fit.
    """

    presets: tuple[str, ...] = ("campus", "crowd", "street")
    n_sim: int = 8
    n_val: int = 2
    frames: int | None = None
    models: tuple[str, ...] = ("calibrated-iid", "correlated", "uncalibrated-correlated")
    window_s: float = 5.0
    stride_s: float = 2.5
    k_hard: int = 4
    k_rand: int = 2
    hidden: int = 4  # chosen by --cv (leave-one-TUNE-sequence-out): 0, 4, 16 -> 4
    epochs: int = 800
    weight_decay: float = 1e-3
    seed: int = 0


def _sim_streams(
    split: str, presets: Sequence[str], n: int, frames: int | None
) -> list[SceneStream]:
    from trackfuse.association.streams import main_streams

    if n <= 0:
        return []
    return [s for ss in main_streams(split, presets, n, frames).values() for s in ss]


def _real_streams(corpus: Path, names: Sequence[str], models: Sequence[str]) -> list[SceneStream]:
    from trackfuse.association.streams import stream_from_sequence
    from trackfuse.io.datasets import Sequence as Seq

    out = []
    for model in models:
        for n in names:
            d = corpus / model / n
            if d.is_dir():
                seq = Seq.open(d)
                st = stream_from_sequence(seq)
                out.append(dataclasses.replace(st, name=f"{model}/{n}"))
    return out


def train(
    corpus: str | Path | None,
    out: str | Path,
    protocol: TrainProtocol = TrainProtocol(),
    *,
    extra_corpora: Sequence[str | Path] = (),
    log: Callable[[str], None] = print,
) -> dict:
    """Train on the simulator's train seeds and the corpus' TUNE sequences (and those of
    `extra_corpora`, e.g. the same sequences built at other FTM rates); write
    OUT/learned_match_weights.json and OUT/learned_match_train.json; returns the summary."""
    from trackfuse.experiments.realtraj import TUNE

    t0 = time.monotonic()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tmpl = LearnedMatch(np.zeros(len(FEATURES)), np.ones(len(FEATURES)), np.zeros((len(FEATURES), 0)),
                        np.zeros(0), np.zeros(len(FEATURES)), 0.0, window_s=protocol.window_s)  # fmt: skip
    rng = np.random.default_rng([protocol.seed, 41])
    groups: dict[str, tuple[list, list]] = {"sim-train": ([], []), "real-tune": ([], []),
                                            "sim-val": ([], [])}  # fmt: skip
    sim = _sim_streams("train", protocol.presets, protocol.n_sim, protocol.frames)
    log(f"simulated {len(sim)} training scenes: {time.monotonic() - t0:.0f} s")
    real = _real_streams(Path(corpus), TUNE, protocol.models) if corpus else []
    for extra in extra_corpora:
        real += _real_streams(Path(extra), TUNE, protocol.models)
    val = _sim_streams("val", protocol.presets, protocol.n_val, protocol.frames)
    for name, streams in (("sim-train", sim), ("real-tune", real), ("sim-val", val)):
        for st in streams:
            x, y = stream_rows(st, tmpl, rng, stride_s=protocol.stride_s, k_hard=protocol.k_hard,
                               k_rand=protocol.k_rand)  # fmt: skip
            groups[name][0].append(x)
            groups[name][1].append(y)
    log(f"rows: {time.monotonic() - t0:.0f} s")
    cat = {k: (np.concatenate(v[0]) if v[0] else np.zeros((0, len(FEATURES))),
               np.concatenate(v[1]) if v[1] else np.zeros(0)) for k, v in groups.items()}  # fmt: skip
    xtr = np.concatenate([cat["sim-train"][0], cat["real-tune"][0]])
    ytr = np.concatenate([cat["sim-train"][1], cat["real-tune"][1]])
    lm = fit(xtr, ytr, hidden=protocol.hidden, epochs=protocol.epochs,
             weight_decay=protocol.weight_decay, seed=protocol.seed, template=tmpl)  # fmt: skip
    report = {}
    for k, (x, y) in cat.items():
        if len(y) == 0:
            continue
        s = lm.llr(x)
        report[k] = {"rows": int(len(y)), "positives": int(y.sum()), "auc": round(auc(s, y), 4),
                     "mean_llr_owner": round(float(s[y > 0.5].mean()), 3),
                     "mean_llr_other": round(float(s[y <= 0.5].mean()), 3)}  # fmt: skip
    lm.meta = {
        "trained_on": {"sim_train_seeds": protocol.n_sim, "presets": list(protocol.presets),
                       "real_tune": list(TUNE), "real_models": list(protocol.models),
                       **({"extra_corpora": [Path(c).name for c in extra_corpora]}
                          if extra_corpora else {})},
        "fit": report,
        "parameters": lm.n_parameters,
        "protocol": dataclasses.asdict(protocol),
    }  # fmt: skip
    path = lm.save(out / "learned_match_weights.json")
    summary = {"weights": str(path), "parameters": lm.n_parameters, "fit": report,
               "seconds": round(time.monotonic() - t0, 1)}  # fmt: skip
    (out / "learned_match_train.json").write_text(json.dumps(summary, indent=1) + "\n")
    log(f"trained {lm.n_parameters} parameters in {summary['seconds']} s: {json.dumps(report)}")
    return summary


# -- comparison ------------------------------------------------------------------------------
def gt_segments(sa: StreamArrays, segment_s: float) -> tuple[list[Track], NDArray[np.int64]]:
    """Ground-truth tracks cut into pieces of `segment_s` seconds of frames (0: whole), and
    the person (gt id) of each. Frames where a person was not shown are not observed."""
    f = sa.layouts.shape[1]
    seg = f if segment_s <= 0 else max(1, round(segment_s * sa.frame_rate))
    tracks, person = [], []
    for i, gid in enumerate(sa.person_ids.tolist()):
        shown = np.flatnonzero(np.isfinite(sa.layouts[i, :, 0]))
        for a in range(0, f, seg):
            fr = shown[(shown >= a) & (shown < a + seg)]
            if len(fr) == 0:
                continue
            tracks.append(Track(len(tracks) + 1, fr + 1, sa.layouts[i, fr], np.ones(len(fr)),
                                np.full(len(fr), State.OBSERVED, np.int8),
                                np.full(len(fr), Source.DETECTED, np.int8)))  # fmt: skip
            person.append(gid)
    return tracks, np.asarray(person, dtype=np.int64)


@dataclass(eq=False)
class SeqScores:
    """Whole-track scores of one sequence's gt segments (rows) against its phones (columns)."""

    name: str
    model: str
    tracks: list[Track]
    person: NDArray[np.int64]
    phone_ids: list[str]
    owners: dict[str, int]
    frame_rate: float
    physics: F64
    learned: F64


def score_sequence(seq_dir: Path, lm: LearnedMatch, physics_cfg, segment_s: float) -> SeqScores:
    """Physics and learned whole-track scores of one corpus sequence's gt segments."""
    from trackfuse.association.offline import track_phone_scores
    from trackfuse.association.streams import stream_from_sequence
    from trackfuse.io.datasets import Sequence as Seq

    st = stream_from_sequence(Seq.open(seq_dir))
    sa = stream_arrays(st)
    tracks, person = gt_segments(sa, segment_s)
    phys = track_phone_scores(
        tracks, sa.tables, sa.camera, config=physics_cfg, frame_rate=sa.frame_rate
    )
    learned = lm.track_scores(tracks, sa.tables, sa.camera, frame_rate=sa.frame_rate)
    return SeqScores(seq_dir.name, seq_dir.parent.name, tracks, person, sa.phone_ids, sa.owners,
                     sa.frame_rate, phys, learned)  # fmt: skip


def assignment_counts(sc: SeqScores, scores: F64, margin: float, base_offline) -> dict[str, int]:
    """Assign with `margin` and count track-frames: assigned, correct, owner frames."""
    from trackfuse.association.offline import assign_phones

    cfg = dataclasses.replace(base_offline, margin=float(margin), accept_score=0.0)
    a = assign_phones(sc.tracks, scores, sc.phone_ids, config=cfg, frame_rate=sc.frame_rate)
    owners = set(sc.owners.values())
    n_obs = {t.id: int((t.states == State.OBSERVED).sum()) for t in sc.tracks}
    pers = {t.id: int(p) for t, p in zip(sc.tracks, sc.person)}
    assigned = sum(n_obs[t] for t in a)
    correct = sum(n_obs[t] for t, p in a.items() if sc.owners.get(p) == pers[t])
    owner_frames = sum(n_obs[t.id] for t in sc.tracks if pers[t.id] in owners)
    return {"assigned": assigned, "correct": correct, "owner_frames": owner_frames}


def _pool(counts: Sequence[dict[str, int]]) -> dict[str, float]:
    a = sum(c["assigned"] for c in counts)
    c_ = sum(c["correct"] for c in counts)
    o = sum(c["owner_frames"] for c in counts)
    return {"idp": c_ / a if a else math.nan, "coverage": c_ / o if o else math.nan}


def _variant_scores(sc: SeqScores, variant: str, lam: float) -> F64:
    if variant == "physics":
        return sc.physics
    if variant == "learned":
        return sc.learned
    return sc.physics + lam * sc.learned


def _f1(r: dict) -> float:
    i, c = r["idp"], r["coverage"]
    return 2 * i * c / (i + c) if np.isfinite(i) and np.isfinite(c) and i + c > 0 else 0.0


def _pick(curve: list[dict], target: float | None) -> dict:
    """The operating point of a curve: target None: the best harmonic mean of IDP and owner
    coverage; else the most coverage with IDP >= target (else the best IDP)."""
    if target is None:
        return max(curve, key=lambda r: (_f1(r), r["coverage"]))
    ok = [r for r in curve if np.isfinite(r["idp"]) and r["idp"] >= target]
    if ok:
        return max(ok, key=lambda r: (r["coverage"], r["idp"]))
    fin = [r for r in curve if np.isfinite(r["idp"])]
    return max(fin, key=lambda r: (r["idp"], r["coverage"])) if fin else curve[0]


@dataclass(frozen=True)
class CompareProtocol:
    """Settings of `compare`.

    Attributes:
        models: FTM models of the corpus compared.
        segment_s: ground-truth tracks cut into pieces this long (0: whole tracks).
        margins, lambdas: the sweeps (margin: `OfflineConfig.margin`, acceptance 0;
            lambda: the learned score's weight in physics + learned).
        target_idp: None (default): the operating point on TUNE is the margin with the best
            harmonic mean of pooled IDP and owner coverage; a number: the margin with the
            most owner coverage whose pooled TUNE IDP reaches it (else the best IDP). (TUNE
            holds MOT17-04 and -02, far harder than TEST: with 0.85 the TUNE rule keeps
            coverage near 0.1-0.2 everywhere.)
    """

    models: tuple[str, ...] = ("calibrated-iid", "correlated", "uncalibrated-correlated")
    segment_s: float = 10.0
    margins: tuple[float, ...] = MARGINS
    lambdas: tuple[float, ...] = LAMBDAS
    target_idp: float | None = None


def compare(
    corpus: str | Path,
    out: str | Path,
    *,
    weights: str | Path | None = None,
    protocol: CompareProtocol = CompareProtocol(),
    physics_matcher: dict | None = None,
    operating_from: str | Path | None = None,
    log: Callable[[str], None] = print,
) -> dict:
    """Physics vs learned vs physics + learned phone matching on the real-trajectory corpus.

    Args:
        corpus: the corpus folder (`trackfuse.experiments.realtraj`: CORPUS/<model>/<seq>/).
        out: output folder: learned_match.json, learned_match.md, learned_match.png.
        weights: LearnedMatch weights (default the shipped ones).
        protocol: models, segment length, sweeps, target IDP.
        physics_matcher: MatcherConfig fields of the physics scores (default
            `PHYSICS_MATCHER`).
        operating_from: an earlier run's learned_match.json whose lambda and margins to use
            instead of choosing them on this corpus' TUNE split (an unseen FTM model).
    Returns:
        the JSON document (curves per split, model and variant; the TUNE operating points;
        per-sequence TEST rows at them).
    """
    from trackfuse.association.matcher import MatcherConfig
    from trackfuse.association.offline import OfflineConfig
    from trackfuse.experiments.realtraj import TEST, TUNE

    t0 = time.monotonic()
    corpus, out = Path(corpus), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lm = LearnedMatch.load(weights)
    mcfg = MatcherConfig(**(PHYSICS_MATCHER if physics_matcher is None else physics_matcher))
    base_off = OfflineConfig(matcher=mcfg)
    scores: dict[str, dict[str, list[SeqScores]]] = {"tune": {}, "test": {}}
    for split, names in (("tune", TUNE), ("test", TEST)):
        for model in protocol.models:
            lst = scores[split].setdefault(model, [])
            for n in names:
                d = corpus / model / n
                if d.is_dir():
                    lst.append(score_sequence(d, lm, base_off, protocol.segment_s))
            log(f"scored {split} {model}: {len(lst)} sequences, {time.monotonic() - t0:.0f} s")

    def curve(seqs: list[SeqScores], variant: str, lam: float) -> list[dict]:
        rows = []
        for m in protocol.margins:
            pooled = _pool([assignment_counts(s, _variant_scores(s, variant, lam), m, base_off)
                            for s in seqs])  # fmt: skip
            rows.append({"margin": float(m), **pooled})
        return rows

    tune_all = [s for ss in scores["tune"].values() for s in ss]
    # lambda of physics + learned, then every variant's margin: on TUNE, all models pooled
    if operating_from is not None:
        # the operating point of an earlier run (e.g. another FTM model's): nothing tuned here
        prev = json.loads(Path(operating_from).read_text())
        lam, lam_rows = float(prev["lambda"]), []
        operating = {v: dict(prev["operating_points"][v], source=str(operating_from))
                     for v in VARIANTS}  # fmt: skip
    else:
        lam_rows = []
        for lam in protocol.lambdas:
            op = _pick(curve(tune_all, "physics+learned", lam), protocol.target_idp)
            lam_rows.append({"lambda": lam, **op})
        if protocol.target_idp is None:
            best_lam = max(lam_rows, key=lambda r: (_f1(r), r["coverage"]))
        else:
            best_lam = max(
                lam_rows, key=lambda r: (r["idp"] >= protocol.target_idp, r["coverage"], r["idp"])
            )
        lam = float(best_lam["lambda"])
        operating = {}
        for v in VARIANTS:
            op = _pick(curve(tune_all, v, lam), protocol.target_idp)
            operating[v] = {
                "margin": op["margin"],
                "tune_idp": op["idp"],
                "tune_coverage": op["coverage"],
            }
    curves: dict = {"tune": {}, "test": {}}
    for split in ("tune", "test"):
        for model, seqs in scores[split].items():
            curves[split][model] = {v: curve(seqs, v, lam) for v in VARIANTS}
    per_seq: dict = {}
    summary: dict = {}
    for model, seqs in scores["test"].items():
        per_seq[model] = {}
        summary[model] = {}
        for v in VARIANTS:
            m = operating[v]["margin"]
            cs = []
            for s in seqs:
                c = assignment_counts(s, _variant_scores(s, v, lam), m, base_off)
                cs.append(c)
                p = _pool([c])
                per_seq[model].setdefault(s.name, {})[v] = {**p, **c}
            summary[model][v] = _pool(cs)
    doc = {
        "description": "phone IDP vs owner coverage with ground-truth tracks cut into "
        f"{protocol.segment_s} s segments, real-trajectory corpus; operating points chosen on TUNE",
        "corpus": str(corpus),
        "weights": str(weights or "shipped"),
        "learned_parameters": lm.n_parameters,
        "learned_window_s": lm.window_s,
        "physics_matcher": {
            k: list(v) if isinstance(v, tuple) else v
            for k, v in (physics_matcher or PHYSICS_MATCHER).items()
        },  # fmt: skip
        "protocol": dataclasses.asdict(protocol),
        "lambda": lam,
        "lambda_sweep_tune": lam_rows,
        "operating_from": None if operating_from is None else str(operating_from),
        "operating_points": operating,
        "test_summary": summary,
        "test_per_sequence": per_seq,
        "curves": curves,
        "seconds": round(time.monotonic() - t0, 1),
    }
    doc = json.loads(json.dumps(doc, default=float).replace("NaN", "null"))
    from trackfuse.io.atomic import atomic_write_text

    atomic_write_text(out / "learned_match.json", json.dumps(doc, indent=1) + "\n")
    atomic_write_text(out / "learned_match.md", markdown(doc))
    plot(doc, out / "learned_match.png")
    log(f"compare: {doc['seconds']} s -> {out}/learned_match.md")
    return doc


def cross_validate(
    corpus: str | Path,
    out: str | Path,
    *,
    hiddens: Sequence[int] = (0, 4, 16),
    protocol: TrainProtocol = TrainProtocol(),
    segment_s: float = 10.0,
    physics_matcher: dict | None = None,
    log: Callable[[str], None] = print,
) -> dict:
    """Choose the model size on TUNE without TEST: leave one TUNE sequence out.

    For each hidden size and each TUNE sequence, the model is fitted on the simulator's train
    rows and the other TUNE sequences' rows (all FTM models) and scores the held-out
    sequence (under every FTM model); the held-out scores of all folds are pooled and
    evaluated like `compare` (margin and lambda chosen by the best harmonic mean of IDP and
    owner coverage). Writes OUT/learned_match_cv.json; returns it.
    """
    from trackfuse.association.matcher import MatcherConfig
    from trackfuse.association.offline import OfflineConfig, track_phone_scores
    from trackfuse.experiments.realtraj import TUNE

    t0 = time.monotonic()
    corpus, out = Path(corpus), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    k = len(FEATURES)
    tmpl = LearnedMatch(np.zeros(k), np.ones(k), np.zeros((k, 0)), np.zeros(0), np.zeros(k), 0.0,
                        window_s=protocol.window_s)  # fmt: skip
    rng = np.random.default_rng([protocol.seed, 41])
    kw = {"stride_s": protocol.stride_s, "k_hard": protocol.k_hard, "k_rand": protocol.k_rand}
    sim = [stream_rows(st, tmpl, rng, **kw)
           for st in _sim_streams("train", protocol.presets, protocol.n_sim, protocol.frames)]  # fmt: skip
    real = {st.name: (st, stream_rows(st, tmpl, rng, **kw))
            for st in _real_streams(corpus, TUNE, protocol.models)}  # fmt: skip
    log(f"cv rows: {time.monotonic() - t0:.0f} s")
    base_off = OfflineConfig(
        matcher=MatcherConfig(**(PHYSICS_MATCHER if physics_matcher is None else physics_matcher))
    )
    held: dict[str, tuple[StreamArrays, list[Track], NDArray[np.int64], F64]] = {}
    for name, (st, _) in real.items():
        sa = stream_arrays(st)
        tracks, person = gt_segments(sa, segment_s)
        phys = track_phone_scores(tracks, sa.tables, sa.camera, config=base_off,
                                  frame_rate=sa.frame_rate)  # fmt: skip
        held[name] = (sa, tracks, person, phys)
    log(f"cv physics scores: {time.monotonic() - t0:.0f} s")
    results = {}
    for hidden in hiddens:
        seqs: list[SeqScores] = []
        for seq in TUNE:
            tr_rows = sim + [r for n, (_, r) in real.items() if n.split("/", 1)[1] != seq]
            x = np.concatenate([r[0] for r in tr_rows])
            y = np.concatenate([r[1] for r in tr_rows])
            lm = fit(x, y, hidden=hidden, epochs=protocol.epochs,
                     weight_decay=protocol.weight_decay, seed=protocol.seed, template=tmpl)  # fmt: skip
            for n, (sa, tracks, person, phys) in held.items():
                if n.split("/", 1)[1] != seq:
                    continue
                learned = lm.track_scores(tracks, sa.tables, sa.camera, frame_rate=sa.frame_rate)
                seqs.append(SeqScores(n, n.split("/")[0], tracks, person, sa.phone_ids, sa.owners,
                                      sa.frame_rate, phys, learned))  # fmt: skip

        def curve(variant: str, lam: float, seqs: list[SeqScores] = seqs) -> list[dict]:
            return [{"margin": float(m), **_pool([assignment_counts(
                s, _variant_scores(s, variant, lam), m, base_off) for s in seqs])}
                for m in MARGINS]  # fmt: skip

        ops = {v: _pick(curve(v, 1.0), None) for v in ("physics", "learned")}
        lam_ops = [{"lambda": lam, **_pick(curve("physics+learned", lam), None)} for lam in LAMBDAS]
        ops["physics+learned"] = max(lam_ops, key=lambda r: (_f1(r), r["coverage"]))
        results[str(hidden)] = {
            "parameters": int(k * hidden + 2 * hidden + 1 if hidden else k + 1),
            "operating_points": ops,
            "f1": {v: round(_f1(r), 4) for v, r in ops.items()},
        }
        log(f"cv hidden {hidden}: {json.dumps(results[str(hidden)]['f1'])}, "
            f"{time.monotonic() - t0:.0f} s")  # fmt: skip
    doc = {
        "description": "leave-one-TUNE-sequence-out: held-out TUNE scores pooled over folds and "
        "FTM models; operating points by the best harmonic mean of IDP and coverage",
        "segment_s": segment_s,
        "hiddens": results,
        "seconds": round(time.monotonic() - t0, 1),
    }
    doc = json.loads(json.dumps(doc, default=float).replace("NaN", "null"))
    (out / "learned_match_cv.json").write_text(json.dumps(doc, indent=1) + "\n")
    return doc


def _f(v: float | None) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{v:.3f}"


def markdown(doc: dict) -> str:
    """The report of `compare` as markdown."""
    op, lam = doc["operating_points"], doc["lambda"]
    lines = [
        "# Learned vs physics phone matching (real-trajectory TEST split)",
        "",
        f"Ground-truth tracks cut into {doc['protocol']['segment_s']} s segments; phones assigned "
        "by `offline.assign_phones` (acceptance 0, margin swept). Learned: "
        f"{doc['learned_parameters']}-parameter MLP over {doc['learned_window_s']} s windows. "
        f"physics+learned = physics + {lam} x learned (lambda chosen on TUNE). Physics matcher "
        f"settings: {doc['physics_matcher']}.",
        "",
        "Operating points (chosen on TUNE, all FTM models pooled: "
        + (
            "best harmonic mean of IDP and owner coverage"
            if doc["protocol"]["target_idp"] is None
            else f"most owner coverage with IDP >= {doc['protocol']['target_idp']}"
        )
        + "):"
        + (
            f" taken from {doc['operating_from']} (TUNE figures are that run's)."
            if doc.get("operating_from")
            else ""
        ),
        "",
        "| variant | margin | TUNE IDP | TUNE coverage |",
        "|---|---|---|---|",
    ]
    for v, r in op.items():
        lines.append(f"| {v} | {r['margin']:g} | {_f(r['tune_idp'])} | {_f(r['tune_coverage'])} |")
    lines += ["", "## TEST at the operating point (pooled track-frames)", "",
              "| FTM model | " + " | ".join(f"{v} IDP / coverage" for v in VARIANTS) + " |",
              "|---|" + "---|" * len(VARIANTS)]  # fmt: skip
    for model, per in doc["test_summary"].items():
        lines.append(f"| {model} | " + " | ".join(f"{_f(per[v]['idp'])} / {_f(per[v]['coverage'])}"
                                                   for v in VARIANTS) + " |")  # fmt: skip
    lines += ["", "## TEST per sequence at the operating point (IDP / coverage)", "",
              "| FTM model | sequence | " + " | ".join(VARIANTS) + " |",
              "|---|---|" + "---|" * len(VARIANTS)]  # fmt: skip
    for model, per in doc["test_per_sequence"].items():
        for name, r in per.items():
            lines.append(f"| {model} | {name} | " + " | ".join(
                f"{_f(r[v]['idp'])} / {_f(r[v]['coverage'])}" for v in VARIANTS) + " |")  # fmt: skip
    lines += ["", "## TEST curves: IDP / coverage against the margin", ""]
    for model, per in doc["curves"]["test"].items():
        lines += [f"### {model}", "", "| margin | " + " | ".join(VARIANTS) + " |",
                  "|---|" + "---|" * len(VARIANTS)]  # fmt: skip
        for k, r in enumerate(per[VARIANTS[0]]):
            lines.append(f"| {r['margin']:g} | " + " | ".join(
                f"{_f(per[v][k]['idp'])} / {_f(per[v][k]['coverage'])}" for v in VARIANTS) + " |")  # fmt: skip
        lines.append("")
    return "\n".join(lines) + "\n"


def plot(doc: dict, path: Path) -> None:
    """IDP against owner coverage on TEST, one panel per FTM model (matplotlib Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    models = list(doc["curves"]["test"])
    fig, axes = plt.subplots(1, len(models), figsize=(5 * len(models), 4.2), squeeze=False)
    colours = {"physics": "tab:blue", "learned": "tab:orange", "physics+learned": "tab:green"}
    for ax, model in zip(axes[0], models):
        for v in VARIANTS:
            rows = doc["curves"]["test"][model][v]
            xs = [np.nan if r["coverage"] is None else r["coverage"] for r in rows]
            ys = [np.nan if r["idp"] is None else r["idp"] for r in rows]
            ax.plot(xs, ys, "-o", ms=3, color=colours[v], label=v)
            s = doc["test_summary"][model][v]
            if s["idp"] is not None and s["coverage"] is not None:
                ax.plot([s["coverage"]], [s["idp"]], "*", ms=14, color=colours[v], mec="k")
        ax.axhline(0.85, color="grey", lw=1, ls="--")
        ax.axvline(0.6, color="grey", lw=1, ls=":")
        ax.set_title(f"TEST, {model}")
        ax.set_xlabel("owner coverage")
        ax.set_ylabel("IDP")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m trackfuse.experiments.learned_match",
                                description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--corpus", default="/tmp/realtraj", help="real-trajectory corpus folder")
    p.add_argument("--train", action="store_true", help="train (sim train seeds + corpus TUNE)")
    p.add_argument("--extra-corpus", nargs="+", default=[], metavar="DIR",
                   help="with --train: further corpora whose TUNE sequences join the training "
                        "rows (e.g. built with realtraj --ftm-rate-hz 1 and 10)")  # fmt: skip
    p.add_argument("--compare", action="store_true", help="compare on the corpus TEST split")
    p.add_argument("--cv", action="store_true",
                   help="choose the hidden size by leave-one-TUNE-sequence-out (no TEST)")  # fmt: skip
    p.add_argument("--weights", default=None, help="weights for --compare (default: shipped, or "
                   "OUT/learned_match_weights.json after --train)")  # fmt: skip
    p.add_argument(
        "--n-sim", type=int, default=TrainProtocol.n_sim, help="sim train seeds per preset"
    )
    p.add_argument("--segment-s", type=float, default=CompareProtocol.segment_s,
                   help="gt track segment length, s (0: whole tracks)")  # fmt: skip
    p.add_argument("--models", nargs="+", default=list(CompareProtocol.models))
    p.add_argument("--operating-from", default=None, metavar="JSON",
                   help="use the lambda and margins of an earlier learned_match.json")  # fmt: skip
    p.add_argument("--hidden", type=int, default=TrainProtocol.hidden,
                   help="hidden units of the MLP (0: logistic regression)")  # fmt: skip
    p.add_argument("--target-idp", type=float, default=None,
                   help="operating point: most TUNE coverage at this IDP (default: best "
                   "harmonic mean of IDP and coverage)")  # fmt: skip
    a = p.parse_args(argv)
    if not (a.train or a.compare or a.cv):
        p.error("give --train, --compare and/or --cv")
    import torch

    torch.set_num_threads(1)
    weights = a.weights
    if a.cv:
        cross_validate(a.corpus, a.out, protocol=TrainProtocol(n_sim=a.n_sim, models=tuple(a.models)),
                       segment_s=a.segment_s)  # fmt: skip
    if a.train:
        res = train(
            a.corpus,
            a.out,
            TrainProtocol(n_sim=a.n_sim, models=tuple(a.models), hidden=a.hidden),
            extra_corpora=a.extra_corpus,
        )
        weights = weights or res["weights"]
    if a.compare:
        compare(a.corpus, a.out, weights=weights,
                protocol=CompareProtocol(models=tuple(a.models), segment_s=a.segment_s,
                                         target_idp=a.target_idp),
                operating_from=a.operating_from)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
