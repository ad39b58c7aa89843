"""``r2r2r reconstruct TASK``: build the part assets from the scan and print the report."""

from __future__ import annotations

import argparse

from ..progress import tqdm_progress
from ..task import Workspace
from .stage import run_reconstruct

HELP = "reconstruct the scan into metric, table-aligned, textured part assets (assets/)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("task", help="task folder (holds task.json)")


def run(args: argparse.Namespace) -> int:
    ws = Workspace.open(args.task)
    with tqdm_progress("reconstruct") as progress:
        r = run_reconstruct(ws, progress=progress)
    steps = ", ".join(f"{k} {v:.1f}s" for k, v in r.seconds.items())
    print(
        f"registered {r.registered}/{r.images} images, mean reprojection {r.mean_reprojection_px:.2f} px"
    )
    print(f"points: {r.sparse_points} sparse, {r.dense_points} dense; scale from {r.scale_source}")
    print(f"parts found: {len(r.parts)} ({', '.join(r.parts)})")
    print(f"time: {steps} (total {sum(r.seconds.values()):.1f}s)")
    for w in r.warnings:
        print(f"warning: {w}")
    print(f"wrote {ws.assets_dir}")
    return 0
