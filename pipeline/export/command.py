"""``r2r2r export TASK --out DIR``: copy the generated dataset out, whole, a subset, or zipped."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..progress import tqdm_progress
from ..task import Workspace
from .export import run_export

HELP = "copy the generated LeRobot dataset to a folder (or a zip), optionally a subset"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("task", type=Path, help="the task folder")
    parser.add_argument(
        "--out", type=Path, required=True, help="new or empty folder (or zip file with --zip)"
    )
    parser.add_argument(
        "--episodes", type=int, default=None, metavar="N", help="only the first N episodes"
    )
    parser.add_argument(
        "--zip", action="store_true", help="write one .zip archive (small datasets)"
    )
    parser.add_argument(
        "--physics-check",
        action="store_true",
        help="replay every episode with MuJoCo contacts and report whether the object ends where it should",
    )
    parser.add_argument(
        "--drop-physics-failures",
        action="store_true",
        help="leave out the episodes that fail the physics check (implies --physics-check)",
    )


def run(args: argparse.Namespace) -> int:
    ws = Workspace.open(args.task)
    with tqdm_progress("export") as progress:
        result, physics = run_export(
            ws,
            args.out,
            first=args.episodes,
            zipped=args.zip,
            physics_check=args.physics_check,
            drop_physics_failures=args.drop_physics_failures,
            progress=progress,
        )
    if physics:
        for e, r in sorted(physics.items()):
            print(f"physics episode {e}: {'ok' if r.ok else 'FAIL'}: {r.message}")
        s = result.physics
        assert s is not None
        print(f"physics: {s.passed}/{s.total} episodes pass ({100 * s.rate:.0f}%)")
    dropped = f", left out {len(result.dropped)}" if result.dropped else ""
    print(
        f"exported {result.episodes} episodes ({result.frames} frames, {result.bytes / 2**20:.1f} MB{dropped}) "
        f"to {result.out}"
    )
    return 0
