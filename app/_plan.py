"""The planner's own view of a task, for previews: the objects it places and the robot base it picks.

Built with ``pipeline.plan`` (cheap: no IK is solved here), so what the app
shows is what ``r2r2r plan`` will use.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from pipeline.task import Task, Workspace


def plan_problem(ws: Workspace, task: Task) -> Any:
    """A ``pipeline.plan.PlanProblem`` for the task as it is now (unsaved edits included)."""
    from pipeline.plan import PlanProblem, load_demo, robot_from_settings

    return PlanProblem(load_demo(ws), task.plan, robot_from_settings(task.plan.robot, ws.root))


def sample_placements(ws: Workspace, task: Task, count: int) -> dict[str, npt.NDArray[np.float64]]:
    """The starts the planner draws for episodes ``0..count-1``: ``{object name: (count, 7) T_world_object}``.

    Uses the planner's per-episode seeding (``SeedSequence([plan.seed, i])``), so
    the ghosts are the placements those episodes will get.
    """
    from pipeline.plan import sample_scene

    problem = plan_problem(ws, task)
    out: dict[str, list[np.ndarray]] = {}
    for episode in range(count):
        seed = int(np.random.SeedSequence([task.plan.seed, episode]).generate_state(1)[0])
        scene = sample_scene(
            np.random.default_rng(seed), problem.objects, min_clearance=task.plan.min_clearance_m
        )
        if scene is None:
            continue
        for obj in scene.objects:
            out.setdefault(obj.name, []).append(np.asarray(obj.T_world_object, np.float64))
    return {name: np.stack(poses) for name, poses in out.items()}


def default_base(ws: Workspace, task: Task) -> npt.NDArray[np.float64] | None:
    """``T_world_base`` the planner would use (facing away from where the person stood), or None."""
    task = task.model_copy(deep=True)
    task.plan.robot.T_world_base = None  # the planner's own choice, not a saved override
    try:
        return np.asarray(plan_problem(ws, task).T_world_base, np.float64)
    except (
        Exception
    ):  # no track yet, a robot that cannot do the task...: fall back to a simple guess
        return None
