"""From a task folder to a validated LeRobot dataset, one stage at a time, from Python.

This is what ``r2r2r reconstruct``, ``track``, ``plan``, ``generate``,
``validate`` and ``export`` do on the command line, written out as library
calls: each stage is a function over the task's :class:`~pipeline.Workspace`
that reads ``task.json`` and the earlier stages' outputs and writes its own.
The settings a researcher changes most (how many episodes, which robot, the
image size) are fields of ``task.json``, set here before the stages run.

Without a task folder it builds the small synthetic ``pick_toy`` example
(see ``01_build_example_tasks.py``) and runs on that.

    .venv/bin/python examples/02_scan_to_dataset.py [TASK] [--robot panda|aloha|so101]
        [--episodes N] [--size PX] [--out FOLDER]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from pipeline import R2R2RError, Workspace
from pipeline.export import run_export, validate_dataset
from pipeline.generate import run_generate
from pipeline.plan import run_plan
from pipeline.reconstruct import run_reconstruct
from pipeline.synthetic import build_example
from pipeline.track import run_track


def scan_to_dataset(
    ws: Workspace, *, robot: str, episodes: int, size: int, out: Path | None
) -> Path | None:
    """Run every stage on ``ws`` and print what each measured; returns the export folder."""
    task = ws.load()
    task.plan.robot.name = robot
    task.plan.episodes = task.generate.episodes = episodes
    task.render.width = task.render.height = size
    ws.save(task)

    # 1. Scan -> metric, table-aligned part assets (assets/).
    rec = run_reconstruct(ws)
    print(
        f"reconstruct: {rec.registered}/{rec.images} photos registered, "
        f"{rec.mean_reprojection_px:.2f} px, parts {', '.join(rec.parts)}, scale from {rec.scale_source}"
    )

    # 2. Demo video -> every part's pose per frame, the hands, the grasps (track/).
    tr = run_track(ws)
    for name in tr.parts:
        print(
            f"track: {name}: mean confidence {tr.mean_confidence[name]:.2f}, "
            f"no pose {tr.missing[name]:.0%}, carried by the hand {tr.carried.get(name, 0.0):.0%}"
        )
    print(f"track: {tr.frames} frames, {tr.low_confidence} low-confidence segment(s) to review")

    # 3. One demo -> many: placements, interpolated trajectories, grasps, IK (plans/).
    plan = run_plan(ws)
    print(
        f"plan: {len(plan.valid)}/{plan.episodes} episodes for {plan.robot}, rejected {plan.reasons()}"
    )

    # 4. Render every planned episode into a LeRobot dataset (dataset/).
    gen = run_generate(ws, workers=1)
    print(f"generate: {gen.episodes} episode(s), {gen.demos_per_minute:.1f} demos/min")

    # 5. Check every episode, then copy the dataset out.
    report = validate_dataset(ws.dataset_dir)
    print(report.table())
    if not report.ok:
        raise R2R2RError("the dataset failed validation; see the table above")
    if out is None:
        return None
    exported, _ = run_export(ws, out)
    print(f"export: {exported.episodes} episode(s), {exported.frames} frames -> {exported.out}")
    return exported.out


def main() -> None:
    parser = argparse.ArgumentParser(description="A task folder to a validated LeRobot dataset.")
    parser.add_argument("task", nargs="?", type=Path, help="task folder (default: small pick_toy)")
    parser.add_argument("--robot", default="panda", choices=("panda", "aloha", "so101"))
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--size", type=int, default=96, help="image width and height, px")
    parser.add_argument("--out", type=Path, help="export the dataset to this new folder")
    args = parser.parse_args()
    try:
        ws = Workspace.open(args.task) if args.task else build_example("pick_toy", size="small")
        scan_to_dataset(ws, robot=args.robot, episodes=args.episodes, size=args.size, out=args.out)
    except R2R2RError as exc:  # a user's error is one line; anything else is a bug's traceback
        raise SystemExit(f"02_scan_to_dataset: {exc}") from None


if __name__ == "__main__":
    main()
