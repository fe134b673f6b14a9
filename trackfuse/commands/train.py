"""`trackfuse train`: train LTrajDiff, MID or a baseline on sequence folders.

    trackfuse train --model ltrajdiff --data corpus/train --out model.pt [--epochs N]
        [--device cpu|cuda] [--resume] [--set d_model=64 use_lem=false]

The same arguments work under torchrun: `torchrun --nproc_per_node N -m trackfuse.predictor.train`.
"""

from __future__ import annotations

import argparse


def _run(args: argparse.Namespace) -> int:
    from trackfuse.predictor.train import run_from_args

    return run_from_args(args)


def register(subparsers: argparse._SubParsersAction) -> None:
    from trackfuse.predictor.train import add_train_arguments

    p = subparsers.add_parser(
        "train",
        help="train the LTrajDiff predictor or a baseline",
        description=(
            "Train a gap-filling predictor on sequence folders (trackfuse simulate-corpus or "
            "converted Vi-Fi) and write a checkpoint (best weights + training state). "
            "Validation every epoch, a checkpoint every epoch, early stopping, --resume."
        ),
    )
    add_train_arguments(p)
    p.set_defaults(handler=_run)
