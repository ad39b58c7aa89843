"""``r2r2r generate TASK``: render the planned episodes into the task's dataset."""

from __future__ import annotations

import argparse
import threading

from ..progress import tqdm_progress
from ..task import Workspace

HELP = "render every planned episode with domain randomisation into a LeRobot dataset (writes dataset/)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("task", help="the task folder")
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local worker processes (default: task.json generate.workers)",
    )
    parser.add_argument(
        "--ray", metavar="auto|ADDRESS", default=None,
        help="run the shards as Ray tasks: 'auto' joins a running cluster (or starts a local one), or give its address",
    )  # fmt: skip
    parser.add_argument(
        "--shard-size",
        type=int,
        default=None,
        help="episodes per shard (default: chosen from the count)",
    )


def run(args: argparse.Namespace) -> int:
    from .stage import run_generate

    ws = Workspace.open(args.task)
    cancel = threading.Event()
    with tqdm_progress("generate") as progress:
        try:
            result = run_generate(
                ws,
                progress=progress,
                cancel=cancel,
                workers=args.workers,
                ray=args.ray,
                shard_size=args.shard_size,
            )
        except KeyboardInterrupt:
            cancel.set()
            raise
    if result.up_to_date:
        print(f"dataset is up to date: {result.episodes} episodes in {result.dataset}")
        return 0
    kept = f", {result.resumed} kept from the interrupted run" if result.resumed else ""
    gaps = f"; {result.missing} requested episodes had no valid plan" if result.missing else ""
    if result.engine is not None and result.engine.physics_passed is not None:
        gaps += f"; physics check passed {result.engine.physics_passed}/{result.written}"
    print(
        f"wrote {result.written} episodes in {result.seconds:.1f} s ({result.demos_per_minute:.1f} demos/min){kept}; "
        f"{result.episodes} in {result.dataset}{gaps}"
    )
    return 0
