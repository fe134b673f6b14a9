"""`trackfuse experiments association`: phone identity precision (IDP) of the matcher.

IDP as ViTag defines it: over all (track, frame) pairs that the matcher gave a phone, the
fraction whose phone is the track's person's own. Tracks are the simulator's ground-truth
boxes (people at least `min_visibility` visible), with the detector model's monocular depth
error (x exp(N(0, 0.08))), so the figures measure the matcher, not the tracker.

Sweeps (each on the simulated test corpus, seeds from `trackfuse.sim.corpus_seeds("test")`):
- window length W in frames (1, 3, 5, 10, 30),
- FTM noise (the simulator's legacy iid FTM model, SensorConfig(ftm_model="legacy",
  ftm_sigma_m=...) from 0.5 to 3 m; the other sweeps use the default, "correlated"),
- the fraction of people carrying phones (phones synthesised with the simulator's own sensor
  model, `trackfuse.sim.synthesize_phone`, for a chosen fraction of the people in view),
for three cost variants: physics-only (range, range bias, motion, turn, RSSI), learned-only
(the X-Translator distance, association.xtranslator) and combined. Results go to
OUT/association.md, OUT/association.json and OUT/association.png; ViTag's published 88.4 %
IDP (10-frame windows on Vi-Fi) is the reference line.

    trackfuse experiments association --out DIR [--quick] [--n-test N] [--frames N]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from trackfuse.association.streams import (
    SceneStream,
    main_streams,
    scene_stream,
    stream_from_sequence,
)

F64 = NDArray[np.float64]

#: ViTag's published IDP on Vi-Fi (10-frame windows), shared/specs/vifi-format.md.
VITAG_IDP = 0.884
WINDOWS = (1, 3, 5, 10, 30)
FTM_SIGMAS = (0.5, 1.0, 1.5, 2.0, 3.0)
PHONE_FRACTIONS = (0.25, 0.5, 0.75, 1.0)
VARIANTS = ("physics", "learned", "combined")


@dataclass
class IdpCounts:
    """Assigned (track, frame) pairs, summed over scenes.

    Attributes:
        correct: pairs whose phone is the track's person's own.
        total: all pairs the matcher made (IDP's denominator).
        owner_frames: frames in which a phone's owner was shown to the matcher (the
            denominator of the recall: how often an owner had its phone).
    """

    correct: int = 0
    total: int = 0
    owner_frames: int = 0

    @property
    def idp(self) -> float:
        """ViTag's IDP: correct / total (NaN when nothing was assigned)."""
        return self.correct / self.total if self.total else math.nan

    @property
    def recall(self) -> float:
        """Fraction of owner frames with the right phone."""
        return self.correct / self.owner_frames if self.owner_frames else math.nan

    def __iadd__(self, other: IdpCounts) -> IdpCounts:
        self.correct += other.correct
        self.total += other.total
        self.owner_frames += other.owner_frames
        return self


def run_matcher(stream: SceneStream, config, *, learned=None) -> IdpCounts:
    """Run a PhoneMatcher with `config` over a SceneStream; count IDP pairs.

    Args:
        stream: SceneStream.
        config: MatcherConfig.
        learned: optional learned cost (association.xtranslator.XTranslatorCost).
    """
    from trackfuse.association.matcher import PhoneMatcher

    m = PhoneMatcher(
        config,
        camera=stream.camera,
        image_size=stream.image_size,
        frame_rate=stream.frame_rate,
        learned_cost=learned,
    )
    out = IdpCounts()
    owner_ids = set(stream.owners.values())
    for k in range(len(stream.times)):
        out.owner_frames += sum(int(i) in owner_ids for i in stream.ids[k].tolist())
        assignment = m.update(
            stream.times[k], stream.ids[k], stream.layouts[k], None, stream.phones[k]
        )
        for tid, pid in assignment.items():
            out.total += 1
            out.correct += int(stream.owners.get(pid) == tid)
    return out


def idp_over(streams: Iterable[SceneStream], config, *, learned=None) -> IdpCounts:
    """IdpCounts summed over scenes."""
    total = IdpCounts()
    for s in streams:
        total += run_matcher(s, config, learned=learned)
    return total


def variant_config(base, variant: str, window: int | None = None):
    """MatcherConfig for a cost variant: "physics" (no learned term), "learned" (only the
    learned term) or "combined"."""
    w = {"window_frames": window} if window is not None else {}
    if variant == "physics":
        return dataclasses.replace(base, weight_learned=0.0, **w)
    if variant == "learned":
        return dataclasses.replace(
            base,
            weight_range=0.0,
            weight_bias=0.0,
            weight_motion=0.0,
            weight_turn=0.0,
            weight_rssi=0.0,
            weight_learned=max(base.weight_learned, 1.0),
            **w,
        )
    if variant == "combined":
        return dataclasses.replace(base, weight_learned=max(base.weight_learned, 1.0), **w)
    raise ValueError(f"unknown variant {variant!r}; choose from {VARIANTS}")


@dataclass(frozen=True)
class Protocol:
    """Sizes of one experiment run.

    Attributes:
        presets: simulator presets evaluated.
        n_test: test scenes per preset (seeds of the test split).
        n_train: training scenes per preset for the X-Translator (train split; street is
            added to the training presets so the model does not learn one layout).
        frames: frames per scene (None: the simulator's 600).
        windows, ftm_sigmas, phone_fractions: the sweeps.
        epochs, windows_per_epoch: X-Translator training.
        base_window: W of the FTM-noise and phone-fraction sweeps.
    """

    presets: tuple[str, ...] = ("campus", "crowd")
    n_test: int = 5
    n_train: int = 10
    frames: int | None = None
    windows: tuple[int, ...] = WINDOWS
    ftm_sigmas: tuple[float, ...] = FTM_SIGMAS
    phone_fractions: tuple[float, ...] = PHONE_FRACTIONS
    epochs: int = 10
    windows_per_epoch: int = 2000
    base_window: int = 10


QUICK = Protocol(
    presets=("campus",),
    n_test=1,
    n_train=1,
    frames=100,
    windows=(3, 10),
    ftm_sigmas=(0.5, 2.0),
    phone_fractions=(0.5, 1.0),
    epochs=1,
    windows_per_epoch=200,
)


def _row(preset: str, variant: str, counts: IdpCounts, **key) -> dict:
    return {
        "preset": preset,
        "variant": variant,
        **key,
        "idp": None if math.isnan(counts.idp) else round(counts.idp, 4),
        "owner_recall": None if math.isnan(counts.recall) else round(counts.recall, 4),
        "assigned_pairs": counts.total,
    }


def train_or_load(out: Path, protocol: Protocol, model: str | None, log) -> object:
    """The X-Translator cost: `model` if given, OUT/xtranslator.pt if it exists, else trained
    on the train split (and saved there)."""
    from trackfuse.association.xtranslator import XTranslatorCost, train_xtranslator_streams

    path = Path(model) if model else out / "xtranslator.pt"
    if path.is_file():
        log(f"X-Translator: {path}")
        return XTranslatorCost.load(path)
    presets = tuple(dict.fromkeys((*protocol.presets, "street")))
    train = [s for ss in main_streams("train", presets, protocol.n_train, protocol.frames).values()
             for s in ss]  # fmt: skip
    val = [s for ss in main_streams("val", presets, max(1, protocol.n_train // 5),
                                    protocol.frames).values() for s in ss]  # fmt: skip
    res = train_xtranslator_streams(
        train, val, epochs=protocol.epochs, windows_per_epoch=protocol.windows_per_epoch
    )
    res.cost.save(path, {"history": res.history, "owner_cost": res.owner_cost,
                         "other_cost": res.other_cost, "scenes": len(train)})  # fmt: skip
    log(
        f"X-Translator trained on {len(train)} scenes in {res.seconds:.0f} s: window cost "
        f"owners {res.owner_cost:.3f}, others {res.other_cost:.3f} -> {path}"
    )
    return res.cost


def run_experiments(
    out: str | Path,
    protocol: Protocol = Protocol(),
    *,
    base=None,
    model: str | None = None,
    log=print,
) -> dict:
    """Run the three sweeps for the three cost variants; write OUT/association.{json,md,png}.

    Args:
        out: output folder (created).
        protocol: sizes (`QUICK` for a smoke run).
        base: MatcherConfig the variants start from (default MatcherConfig()).
        model: X-Translator checkpoint (default: OUT/xtranslator.pt, trained if absent).
    Returns:
        the JSON document.
    """
    from trackfuse.association.matcher import MatcherConfig
    from trackfuse.sim.sensors import SensorConfig

    t0 = time.monotonic()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = base or MatcherConfig()
    learned = train_or_load(out, protocol, model, log)
    rows: dict[str, list[dict]] = {"window": [], "ftm_noise": [], "phone_fraction": []}
    test = main_streams("test", protocol.presets, protocol.n_test, protocol.frames)
    for preset, streams in test.items():
        for variant in VARIANTS:
            for w in protocol.windows:
                c = idp_over(streams, variant_config(base, variant, w), learned=learned)
                rows["window"].append(_row(preset, variant, c, window_frames=w))
        log(f"window sweep {preset}: {time.monotonic() - t0:.0f} s")
    for sigma in protocol.ftm_sigmas:
        sensors = SensorConfig(ftm_model="legacy", ftm_sigma_m=float(sigma))
        noisy = main_streams("test", protocol.presets, protocol.n_test, protocol.frames,
                             sensors=sensors)  # fmt: skip
        for preset, streams in noisy.items():
            for variant in VARIANTS:
                cfg = variant_config(base, variant, protocol.base_window)
                c = idp_over(streams, cfg, learned=learned)
                rows["ftm_noise"].append(_row(preset, variant, c, ftm_sigma_m=float(sigma)))
        log(f"FTM noise {sigma} m: {time.monotonic() - t0:.0f} s")
    for frac in protocol.phone_fractions:
        fr = main_streams("test", protocol.presets, protocol.n_test, protocol.frames,
                          phone_fraction=float(frac))  # fmt: skip
        for preset, streams in fr.items():
            for variant in VARIANTS:
                cfg = variant_config(base, variant, protocol.base_window)
                c = idp_over(streams, cfg, learned=learned)
                rows["phone_fraction"].append(_row(preset, variant, c, phone_fraction=frac))
        log(f"phone fraction {frac}: {time.monotonic() - t0:.0f} s")
    doc = {
        "description": "phone IDP (ViTag's definition) with ground-truth tracks on the "
        "simulated test split",
        "vitag_idp": VITAG_IDP,
        "protocol": dataclasses.asdict(protocol),
        "matcher": dataclasses.asdict(base),
        "seconds": round(time.monotonic() - t0, 1),
        "sweeps": rows,
    }
    from trackfuse.io.atomic import atomic_write_text

    atomic_write_text(out / "association.json", json.dumps(doc, indent=2) + "\n")
    atomic_write_text(out / "association.md", _markdown(doc))
    _plot(doc, out / "association.png")
    return doc


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.3f}"


def _markdown(doc: dict) -> str:
    p = doc["protocol"]
    lines = [
        "# Phone identity precision (IDP) of the matcher",
        "",
        f"Ground-truth tracks (detector depth noise) on {p['n_test']} simulated test scenes per "
        f"preset ({p['frames'] or 600} frames each). IDP = correctly assigned track-frames / "
        "all assigned (ViTag); recall = owner frames with their own phone / owner frames "
        f"shown. ViTag's published IDP on Vi-Fi: {doc['vitag_idp']:.3f} (10-frame windows).",
        "",
    ]
    sweeps = (
        ("window", "window_frames", "IDP against window length W (frames)"),
        ("ftm_noise", "ftm_sigma_m", f"IDP against FTM noise sigma (m), W = {p['base_window']}"),
        ("phone_fraction", "phone_fraction",
         f"IDP against the fraction of people carrying phones, W = {p['base_window']}"),
    )  # fmt: skip
    for name, key, title in sweeps:
        rows = doc["sweeps"][name]
        if not rows:
            continue
        xs = sorted({r[key] for r in rows})
        lines += [f"## {title}", "", "| preset | cost | " + " | ".join(f"{key}={x}" for x in xs)
                  + " |", "|---|---|" + "---|" * len(xs)]  # fmt: skip
        for preset in dict.fromkeys(r["preset"] for r in rows):
            for variant in VARIANTS:
                cells = []
                for x in xs:
                    r = next((r for r in rows if r["preset"] == preset
                              and r["variant"] == variant and r[key] == x), None)  # fmt: skip
                    cells.append(
                        "-" if r is None else f"{_fmt(r['idp'])} ({_fmt(r['owner_recall'])})"
                    )
                lines.append(f"| {preset} | {variant} | " + " | ".join(cells) + " |")
        lines += ["", "Cells: IDP (recall).", ""]
    return "\n".join(lines)


def _plot(doc: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = (("window", "window_frames", "window W (frames)"),
            ("ftm_noise", "ftm_sigma_m", "FTM noise sigma (m)"),
            ("phone_fraction", "phone_fraction", "fraction of people with phones"))  # fmt: skip
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    styles = {"campus": "-", "crowd": "--", "street": ":"}
    colours = {"physics": "tab:blue", "learned": "tab:orange", "combined": "tab:green"}
    for ax, (name, key, label) in zip(axes, keys):
        rows = doc["sweeps"][name]
        for preset in dict.fromkeys(r["preset"] for r in rows):
            for variant in VARIANTS:
                rr = sorted((r for r in rows if r["preset"] == preset
                             and r["variant"] == variant), key=lambda r: r[key])  # fmt: skip
                xs = [r[key] for r in rr]
                ys = [np.nan if r["idp"] is None else r["idp"] for r in rr]
                ax.plot(xs, ys, styles.get(preset, "-"), color=colours[variant], marker="o",
                        label=f"{preset} {variant}")  # fmt: skip
        ax.axhline(doc["vitag_idp"], color="grey", lw=1, ls="-.", label="ViTag (Vi-Fi) 0.884")
        ax.set_xlabel(label)
        ax.set_ylabel("IDP")
        ax.set_ylim(0.0, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_xscale("log")
    axes[-1].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "association",
        help="phone identity precision against window, FTM noise and phone fraction",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quick", action="store_true", help="a tiny version (1 short scene per preset)")
    p.add_argument("--n-test", type=int, default=0, help="test scenes per preset (default 5)")
    p.add_argument("--n-train", type=int, default=0, help="X-Translator training scenes per preset")
    p.add_argument("--frames", type=int, default=0, help="frames per scene (default 600)")
    p.add_argument("--model", default=None, help="X-Translator checkpoint (default: train one)")
    p.add_argument(
        "--real", metavar="CORPUS", default=None,
        help="instead: end to end on the real-trajectory corpus at CORPUS (built there from "
        "../shared/data when absent; trackfuse.experiments.realtraj): phone IDP, owner "
        "coverage and the owners' switches against camera-only, with the IDP-vs-coverage "
        "curve (OUT/real.md, real.json, real_curve.png)",
    )  # fmt: skip
    p.add_argument("--split", default="test", choices=("tune", "test", "all"),
                   help="with --real: the split to report (default test; tune on tune)")  # fmt: skip
    p.add_argument("--models", nargs="+", default=["uncalibrated-correlated"],
                   help="with --real: the FTM sensor models (trackfuse.sim.ftm_error)")  # fmt: skip
    p.add_argument(
        "--learned", action="store_true",
        help="with --real: also the small learned matching function against the physics one "
        "with ground-truth tracks (trackfuse.experiments.learned_match.compare; OUT/learned/)",
    )  # fmt: skip
    p.set_defaults(handler=_run)


def _run_real(args: argparse.Namespace) -> int:
    from trackfuse.experiments import realtraj as rt

    corpus = Path(args.real)
    if not (corpus / "split.json").is_file():
        if not rt.DATA.is_dir():
            raise SystemExit(f"trackfuse experiments association: --real needs {rt.DATA}")
        rt.build_corpus(corpus, models=args.models)
    out = Path(args.out)
    res = rt.evaluate(corpus, out / "real-runs", models=args.models, split=args.split,
                      overrides=rt.REAL_MATCHER, accepts=rt.CURVE_ACCEPTS)  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    (out / "real.json").write_text(json.dumps(res, indent=1) + "\n")
    table = rt.results_table(res)
    if args.learned:
        from trackfuse.experiments.learned_match import compare

        compare(corpus, out / "learned")
        table += "\n" + (out / "learned" / "learned_match.md").read_text()
    (out / "real.md").write_text(table)
    rt.plot_curves(res, out / "real_curve.png")
    print(f"association (real trajectories, {args.split}) -> {out}/real.md")
    return 0


def _run(args: argparse.Namespace) -> int:
    if args.real:
        return _run_real(args)
    import torch

    torch.set_num_threads(1)
    proto = QUICK if args.quick else Protocol()
    over = {}
    if args.n_test:
        over["n_test"] = args.n_test
    if args.n_train:
        over["n_train"] = args.n_train
    if args.frames:
        over["frames"] = args.frames
    proto = dataclasses.replace(proto, **over)
    doc = run_experiments(args.out, proto, model=args.model)
    print(f"association experiments: {doc['seconds']} s -> {args.out}/association.md")
    return 0


__all__ = [
    "QUICK",
    "VITAG_IDP",
    "IdpCounts",
    "Protocol",
    "SceneStream",
    "idp_over",
    "run_experiments",
    "run_matcher",
    "scene_stream",
    "stream_from_sequence",
]
