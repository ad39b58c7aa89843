"""Benchmark of ``r2r2r validate`` on generated datasets of every example task.

For each of the five synthetic example tasks (plan inputs from its ground truth, as in
``benchmarks/generate.py``), plans and generates ``--episodes`` episodes (default 50, the
issue's figure) with the default robot at 224x224, two cameras, and runs
``validate_dataset`` on the result. Then one dataset is copied and damaged on purpose in
three episodes (a joint beyond its limit, a dropped frame, the gripper released
mid-transport) and validate must name exactly those three.

Prints, per task, episodes generated and passed, and the seconds validate took; then the
damaged-copy check; the goal is 100% pass and the three bad episodes named. A task the
planner cannot plan is reported as such (it has no dataset to validate).

Usage: ``python benchmarks/validate.py [--episodes N] [--tasks a,b] [--size PX]``
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("MENAGERIE_ROOT", str(ROOT.parent / "shared" / "menagerie"))
sys.path.insert(0, str(ROOT))

import pandas as pd  # noqa: E402

from pipeline.errors import R2R2RError  # noqa: E402
from pipeline.export.validate import ValidationReport, validate_dataset  # noqa: E402
from pipeline.generate import run_generate  # noqa: E402
from pipeline.plan import run_plan  # noqa: E402
from tests.pipeline.export._damage import edit_episode, set_vector  # noqa: E402
from tests.pipeline.plan.gt_inputs import ground_truth_task  # noqa: E402

TASKS = ("pick_toy", "mug_coffee_maker", "open_drawer", "turn_faucet", "lift_box_bimanual")
PLAN_MARGIN = 1.3  # episodes planned per episode wanted (some samples are rejected)


def _generate(root: Path, name: str, episodes: int, size: int) -> Path:
    ws = ground_truth_task(root, name, textured=True)
    task = ws.load()
    task.plan.episodes = max(episodes, round(episodes * PLAN_MARGIN))
    task.generate.episodes = episodes
    task.render.width = task.render.height = size
    if task.bimanual:
        task.plan.robot.name = "aloha"  # as `r2r2r plan --robot aloha` saves it
    ws.save(task)
    run_plan(ws)
    run_generate(ws)
    return ws.dataset_dir


def _damage(dataset: Path, copy: Path) -> ValidationReport:
    """Validate a copy of ``dataset`` with episodes 0, 1, 2 damaged as the issue names."""
    shutil.copytree(dataset, copy)
    # Episode 0: the first joint 1 rad past its upper limit for three frames.
    edit_episode(copy, 0, lambda df: set_vector(df, "observation.state", slice(5, 8), 0, 4.0))
    # Episode 1: one frame dropped mid-episode.
    edit_episode(copy, 1, lambda df: df.iloc[[i for i in range(len(df)) if i != len(df) // 2]])

    # Episode 2: the gripper opened during transport (phase 2).
    def release(df: pd.DataFrame) -> pd.DataFrame:
        phase = [int(v) for v in df["r2r2r.phase"]]
        held = [i for i, p in enumerate(phase) if p == 2]
        mid = held[len(held) // 2]
        return set_vector(df, "r2r2r.gripper", slice(mid, mid + 3), 0, 0.0)

    edit_episode(copy, 2, release)
    return validate_dataset(copy)


def main() -> int:
    ap = argparse.ArgumentParser(description="Benchmark of r2r2r validate on generated datasets.")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--size", type=int, default=224, help="image height and width (px)")
    args = ap.parse_args()

    load = os.getloadavg()[0]
    tmp = Path(tempfile.mkdtemp(prefix="r2r2r-bench-validate-"))
    lines, passed_all, first = [], True, None
    try:
        for name in args.tasks.split(","):
            t0 = time.perf_counter()
            try:
                dataset = _generate(tmp / name, name, args.episodes, args.size)
            except R2R2RError as exc:
                lines.append(f"  {name:<18} not generated: {exc}")
                passed_all = False
                continue
            gen_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            report = validate_dataset(dataset)
            val_s = time.perf_counter() - t0
            n, bad = len(report.episodes), report.bad_episodes
            passed_all &= report.ok and n == args.episodes
            first = first or dataset
            lines.append(
                f"  {name:<18} {n - len(bad):>3}/{n:<3} episodes pass"
                f"  ({100 * (n - len(bad)) / max(n, 1):5.1f}%)  validate {val_s:5.1f} s"
                f"  ({val_s / max(n, 1):.2f} s/episode)  generate {gen_s:5.1f} s"
            )
            for e in report.episodes:
                if not e.ok:
                    lines.append(f"    episode {e.episode_index}: {' | '.join(e.problems)[:200]}")
            lines += [f"    dataset: {p}" for p in report.problems]
        damaged = _damage(first, tmp / "damaged") if first is not None else None
    finally:
        out = lines
        shutil.rmtree(tmp, ignore_errors=True)
    print(
        f"r2r2r validate benchmark ({args.episodes} episodes per task at {args.size}x{args.size}, "
        f"2 cameras; inputs from ground truth; load average {load:.1f} on 2 cores)"
    )
    print("\n".join(out))
    print(f"every generated episode passes:   {passed_all}   (target: 100% on every task)")
    if damaged is not None:
        named = damaged.bad_episodes
        print(
            f"damaged copy (joint past limit in 0, dropped frame in 1, gripper open mid-transport"
            f" in 2): bad episodes named {named}   (target [0, 1, 2])"
        )
        for e in damaged.episodes:
            if not e.ok:
                print(f"    episode {e.episode_index}: {' | '.join(e.problems)[:160]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
