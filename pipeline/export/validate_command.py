"""``r2r2r validate DATASET``: check every episode; exit 1 and name the bad ones when any fails."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..progress import report, tqdm_progress
from .validate import Tolerances, validate_dataset

HELP = "check every episode of a dataset (lengths, joint limits, grasp, kinematics, table, images)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "dataset", type=Path, help="a LeRobot dataset folder, or a task folder (its dataset/)"
    )
    parser.add_argument("--no-images", action="store_true", help="skip decoding the videos")
    parser.add_argument(
        "--follow-mm", type=float, default=5.0, help="allowed drift of the grasped part (mm)"
    )
    parser.add_argument(
        "--table-mm", type=float, default=2.0, help="allowed robot depth below the table (mm)"
    )


def run(args: argparse.Namespace) -> int:
    root: Path = args.dataset
    if (root / "task.json").is_file() and not (root / "meta" / "info.json").is_file():
        root = root / "dataset"
    tol = Tolerances(follow_m=args.follow_mm / 1e3, table_m=args.table_mm / 1e3)
    with tqdm_progress("validate") as progress:
        result = validate_dataset(
            root,
            tolerances=tol,
            images=not args.no_images,
            progress=lambda done, total: report(progress, "validate", done, total),
        )
    print(result.table())
    return 0 if result.ok else 1
