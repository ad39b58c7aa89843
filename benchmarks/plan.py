"""Benchmark of ``r2r2r plan`` on the five synthetic example tasks.

Prints each figure next to its target (the issue's): with the default robot
(Panda; ALOHA for the bimanual task) >= 90% of sampled episodes valid; TCP
tracking error during transport median <= 2 mm and <= 1 deg; no valid episode
with a joint outside its limits or a robot-table contact (re-checked here on a
fresh MuJoCo model); the same tasks on SO-101 where its reach allows; planning
one 150-step episode <= 0.5 s on one core.

The plan stage's inputs (assets/parts.json + grasp meshes, track/*) are written
from each example's exact ground truth by the TEST FIXTURE
``tests/pipeline/plan/gt_inputs.py``, not by the reconstruct and track stages,
so the figures measure planning alone. Timings are wall-clock in this process
(one core), on whatever else the machine is running: the load average is printed.

Usage: ``python benchmarks/plan.py [--episodes N] [--tasks a,b] [--so101/--no-so101] [--size small|full]``
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MENAGERIE_ROOT", str(ROOT.parent / "shared" / "menagerie"))
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

from pipeline.errors import R2R2RError  # noqa: E402
from pipeline.plan import get_robot, load_demo, robot_mjspec  # noqa: E402
from pipeline.plan.episode import TRANSPORT  # noqa: E402
from pipeline.plan.problem import PlanProblem  # noqa: E402
from pipeline.synthetic import build_example  # noqa: E402
from pipeline.task import Workspace  # noqa: E402
from tests.pipeline.plan.gt_inputs import write_plan_inputs  # noqa: E402

TASKS = ("pick_toy", "mug_coffee_maker", "open_drawer", "turn_faucet", "lift_box_bimanual")


def _violations(robot_name: str, T_world_base: np.ndarray, qpos: np.ndarray) -> tuple[int, int]:
    """(steps with a joint outside its limits, steps with robot geometry in the table)."""
    robot = get_robot(robot_name)
    lo, hi = np.array(robot.joint_limits).T
    limits = int(np.sum(np.any((qpos < lo - 1e-6) | (qpos > hi + 1e-6), axis=1)))
    spec = robot_mjspec(robot, T_world_base=T_world_base, visual=False)
    spec.worldbody.add_geom(
        name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[3, 3, 0.05], pos=[0, 0, -0.05]
    )
    model = spec.compile()
    data = mujoco.MjData(model)
    table = model.geom("table").id
    contacts = 0
    for q in qpos:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        contacts += any(
            table in (c.geom1, c.geom2) and c.dist < -1e-3 for c in data.contact[: data.ncon]
        )
    return limits, contacts


def run_task(name: str, robot_name: str, episodes: int, size: str, workdir: Path) -> dict:
    src = build_example(name, size=size)  # type: ignore[arg-type]
    ws = Workspace(workdir / f"{name}-{robot_name}")
    shutil.copytree(
        src.root,
        ws.root,
        ignore=shutil.ignore_patterns("inputs", "assets", "track", "plans", "dataset"),
    )
    write_plan_inputs(ws)
    task = ws.load()
    valid, reasons = 0, Counter()
    err_mm: list[float] = []
    err_deg: list[float] = []
    per150: list[float] = []
    limit_bad = table_bad = 0
    t0 = time.perf_counter()
    try:
        problem = PlanProblem(load_demo(ws), task.plan, get_robot(robot_name))
    except R2R2RError as exc:  # the whole task cannot be planned: every episode is rejected
        reasons[f"task ({exc})"] = episodes
        episodes_to_run = 0
    else:
        episodes_to_run = episodes
    setup = time.perf_counter() - t0
    for i in range(episodes_to_run):
        t0 = time.perf_counter()
        out = problem.plan(i)
        dt = time.perf_counter() - t0
        if out.plan is None:
            reasons[(out.reason or "").split(":", 1)[0]] += 1
            continue
        valid += 1
        p = out.plan
        held = p.phase == TRANSPORT
        err_mm.extend(1000 * p.ee_error_m[held][np.isfinite(p.ee_error_m[held])])
        err_deg.extend(p.ee_error_deg[held][np.isfinite(p.ee_error_deg[held])])
        if out.attempts == 1:
            per150.append(dt / len(p.qpos) * 150)
        lim, tab = _violations(robot_name, problem.T_world_base, p.qpos)
        limit_bad += lim > 0
        table_bad += tab > 0
    return {
        "task": name,
        "robot": robot_name,
        "episodes": episodes,
        "valid": valid,
        "reasons": dict(reasons),
        "err_mm": np.asarray(err_mm),
        "err_deg": np.asarray(err_deg),
        "per150": np.asarray(per150),
        "limit_bad": limit_bad,
        "table_bad": table_bad,
        "setup_s": setup,
    }


def _median(a: np.ndarray) -> float:
    return float(np.median(a)) if len(a) else float("nan")


def _line(r: dict) -> str:
    pct = 100 * r["valid"] / r["episodes"]
    reasons = ", ".join(f"{k} {v}" for k, v in r["reasons"].items()) or "-"
    return (
        f"  {r['task']:<18} {r['robot']:<6} valid {r['valid']:>3}/{r['episodes']:<3} ({pct:5.1f}%)"
        f"  transport err median {_median(r['err_mm']):5.2f} mm / {_median(r['err_deg']):4.2f} deg"
        f"  (max {np.max(r['err_mm'], initial=0):4.2f} mm)  150 steps {_median(r['per150']):5.3f} s"
        f"  setup {r['setup_s']:4.1f} s  rejected: {reasons}"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--size", default="small", choices=("small", "full"))
    ap.add_argument("--so101", action=argparse.BooleanOptionalAction, default=True)
    args = ap.parse_args()
    tasks = [t for t in args.tasks.split(",") if t]
    work = Path(tempfile.mkdtemp(prefix="r2r2r-plan-bench-"))
    try:
        default = [
            run_task(t, "aloha" if "bimanual" in t else "panda", args.episodes, args.size, work)
            for t in tasks
        ]
        so101 = (
            [
                run_task(t, "so101", args.episodes, args.size, work)
                for t in tasks
                if "bimanual" not in t
            ]
            if args.so101
            else []
        )
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(
        f"r2r2r plan benchmark ({args.size} examples, {args.episodes} episodes per task; inputs from ground truth)"
    )
    print(
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (timings are contended when > 1)"
    )
    print("default robot (Panda, ALOHA for the bimanual task):")
    for r in default:
        print(_line(r))
    total = sum(r["episodes"] for r in default)
    valid = sum(r["valid"] for r in default)
    mm = np.concatenate([r["err_mm"] for r in default])
    deg = np.concatenate([r["err_deg"] for r in default])
    t150 = np.concatenate([r["per150"] for r in default])
    print(f"valid episodes:                 {100 * valid / total:5.1f}%   (target >= 90%)")
    print(f"transport TCP error median:     {_median(mm):5.2f} mm   (target <= 2 mm)")
    print(f"transport TCP error median:     {_median(deg):5.2f} deg  (target <= 1 deg)")
    print(
        f"valid episodes with a joint outside its limits: {sum(r['limit_bad'] for r in default)}   (target 0)"
    )
    print(
        f"valid episodes with a robot-table contact:      {sum(r['table_bad'] for r in default)}   (target 0)"
    )
    print(
        f"planning one 150-step episode (median):         {_median(t150):5.3f} s   (target <= 0.5 s, one core)"
    )
    if so101:
        print("SO-101 (5-DoF, ~0.3 m reach; target: plans where its reach allows):")
        for r in so101:
            print(_line(r))
        s_total = sum(r["episodes"] for r in so101)
        s_valid = sum(r["valid"] for r in so101)
        print(f"SO-101 valid episodes:          {100 * s_valid / s_total:5.1f}%")
        print(
            f"SO-101 valid episodes with a limit or table violation: {sum(r['limit_bad'] + r['table_bad'] for r in so101)}   (target 0)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
