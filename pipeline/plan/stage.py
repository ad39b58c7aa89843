"""``run_plan``: the plan stage, from ``assets/`` + ``track/`` + ``task.plan`` to ``plans/``.

Writes ``episode_<i:06d>.npz`` per valid episode, ``rejected.json`` and the
manifest (docs/formats.md "plans/"). The sampled grasp candidates are kept in
``task.json`` (``task.plan.grasps``, unpinned, best first) before the inputs
digest is taken, so a rerun with nothing changed is fresh. Output is built in
a temporary folder next to ``plans/`` and swapped in at the end: a failed or
cancelled run leaves the previous plans untouched.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import R2R2RError
from ..progress import ProgressFn, report
from ..task import Workspace, inputs_digest, require_upstream, write_manifest
from ..task._atomic import write_text_atomic
from ._inputs import load_demo
from .problem import Outcome, PlanProblem
from .robots import robot_from_settings

STAGE = "plan"


@dataclass(frozen=True)
class PlanResult:
    """Summary of one ``run_plan``.

    Attributes:
        robot: Robot name.
        episodes: Episode indices tried.
        valid: Indices of the valid episodes (one ``episode_<i>.npz`` each).
        rejected: ``(index, reason)`` of the others.
        seconds: Wall time.
    """

    robot: str
    episodes: int
    valid: tuple[int, ...]
    rejected: tuple[tuple[int, str], ...]
    seconds: float

    def reasons(self) -> dict[str, int]:
        """Rejections counted by kind (the word before the first colon: ``collision``, ``ee_error``...)."""
        return dict(Counter(r.split(":", 1)[0] for _, r in self.rejected).most_common())


def episode_arrays(problem: PlanProblem, outcome: Outcome) -> dict[str, np.ndarray]:
    """The arrays of one valid episode's ``episode_<i>.npz``."""
    plan = outcome.plan
    assert plan is not None and outcome.placement is not None
    robot = problem.robot
    grasps = [
        {"arm": robot.arms[a].name, "part": part, "T_part_tcp": list(T), "width_m": w}
        for a, part, T, w in outcome.grasps
    ]
    return {
        "seed": np.asarray(outcome.seed, np.int64),
        "robot": np.asarray(robot.name),
        "joint_names": np.asarray(robot.joint_names),
        "qpos": plan.qpos,
        "gripper": plan.gripper,
        "eef_names": np.asarray([a.name for a in robot.arms]),
        "T_world_eef": plan.T_world_eef,
        "T_world_base": np.asarray(problem.T_world_base, np.float64),
        "part_ids": np.asarray(problem.demo.part_ids),
        "T_world_part": plan.T_world_part,
        "phase": plan.phase,
        "placement_json": np.asarray(outcome.placement.to_json()),
        "grasps_json": np.asarray(json.dumps(grasps, allow_nan=False)),
        "ee_error_m": plan.ee_error_m,
        "ee_error_deg": plan.ee_error_deg,
        "fps": np.asarray(problem.hz, np.float64),
    }


def _savez(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Compressed npz, no pickles."""
    save: Any = np.savez_compressed
    with path.open("wb") as fh:
        save(fh, **arrays)


def _swap_in(tmp: Path, dest: Path) -> None:
    """Replace ``dest`` by ``tmp`` (both in the same folder)."""
    old = None
    if dest.exists():
        old = dest.with_name(f".{dest.name}.old-{os.getpid()}-{time.time_ns()}")
        os.replace(dest, old)
    os.replace(tmp, dest)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def run_plan(
    ws: Workspace,
    *,
    progress: ProgressFn | None = None,
    cancel: threading.Event | None = None,
) -> PlanResult:
    """Plan ``task.plan.episodes`` episodes and write ``plans/``.

    Raises:
        R2R2RError: when an input is missing or the task cannot be planned, or on cancel.
    """
    started = time.perf_counter()
    require_upstream(ws, STAGE)
    task = ws.load()
    settings = task.plan
    robot = robot_from_settings(settings.robot, ws.root)
    report(progress, STAGE, 0, settings.episodes, "reading the demo")
    demo = load_demo(ws)
    if task.bimanual and len(robot.arms) < 2:
        raise R2R2RError(
            f"the task is bimanual but robot '{robot.name}' has one arm; choose a two-arm robot (--robot aloha)"
        )
    report(progress, STAGE, 0, settings.episodes, "grasps and IK scene")
    problem = PlanProblem(demo, settings, robot)
    choices = problem.grasp_choices()
    if [c.model_dump() for c in choices] != [c.model_dump() for c in settings.grasps]:
        task = ws.load()
        task.plan.grasps = choices
        ws.save(task)
    digest = inputs_digest(ws, STAGE, task)

    tmp = Path(tempfile.mkdtemp(prefix=".plans.tmp-", dir=ws.root))
    valid: list[int] = []
    rejected: list[tuple[int, str]] = []
    try:
        for i in range(settings.episodes):
            if cancel is not None and cancel.is_set():
                raise R2R2RError("plan cancelled; the previous plans/ are untouched")
            outcome = problem.plan(i)
            if outcome.valid:
                _savez(tmp / f"episode_{i:06d}.npz", episode_arrays(problem, outcome))
                valid.append(i)
            else:
                rejected.append((i, outcome.reason or "unknown"))
            report(progress, STAGE, i + 1, settings.episodes, f"{len(valid)} valid")
        if not valid:
            common = Counter(r for _, r in rejected).most_common(1)[0][0]
            raise R2R2RError(
                f"none of the {settings.episodes} episodes could be planned (most often: {common}); "
                "bring the placement ranges within the robot's reach or choose another robot; "
                "the previous plans/ are untouched"
            )
        rej = [{"episode": i, "reason": r} for i, r in rejected]
        write_text_atomic(tmp / "rejected.json", json.dumps(rej, indent=1) + "\n")
        _swap_in(tmp, ws.plans_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    seconds = time.perf_counter() - started
    result = PlanResult(robot.name, settings.episodes, tuple(valid), tuple(rejected), seconds)
    write_manifest(
        ws,
        STAGE,
        digest,
        valid=list(valid),
        robot=robot.name,
        episodes=settings.episodes,
        rejected=result.reasons(),
        T_world_base=[float(v) for v in problem.T_world_base],
        seconds=round(seconds, 3),
    )
    return result
