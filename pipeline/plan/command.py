"""``r2r2r plan TASK [--episodes N] [--robot NAME]``."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..progress import tqdm_progress
from ..task import Workspace

# The built-in names, kept here so that ``r2r2r --help`` need not import MuJoCo or mink.
ROBOTS = ("aloha", "panda", "so101")

HELP = "one demo -> many episodes: placements, interpolated trajectories, grasps, IK"


def _positive(text: str) -> int:
    value = int(text)
    if not 1 <= value <= 1_000_000:
        raise argparse.ArgumentTypeError("must be between 1 and 1000000")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("task", type=Path, help="the task folder")
    parser.add_argument(
        "--episodes",
        type=_positive,
        default=None,
        help="episodes to plan (saved as task.plan.episodes)",
    )
    parser.add_argument(
        "--robot",
        default=None,
        help=f"robot to plan for (saved as task.plan.robot.name): {', '.join(ROBOTS)}",
    )


def run(args: argparse.Namespace) -> int:
    from .robots import get_robot
    from .stage import run_plan

    ws = Workspace.open(args.task)
    task = ws.load()
    changed = False
    if args.robot is not None and (
        args.robot != task.plan.robot.name or task.plan.robot.mjcf is not None
    ):
        get_robot(args.robot)  # a clear error for an unknown name before anything is saved
        task.plan.robot.name = args.robot
        task.plan.robot.mjcf = None
        changed = True
    if args.episodes is not None and args.episodes != task.plan.episodes:
        task.plan.episodes = args.episodes
        changed = True
    if changed:
        ws.save(task)
    with tqdm_progress("plan") as progress:
        result = run_plan(ws, progress=progress)
    n = result.episodes
    print(
        f"plan: {len(result.valid)}/{n} episodes valid for {result.robot} ({result.seconds:.1f} s) -> {ws.plans_dir}"
    )
    for kind, count in result.reasons().items():
        example = next(r for _, r in result.rejected if r.split(":", 1)[0] == kind)
        print(f"  rejected {count}: {kind} (e.g. {example})")
    return 0
