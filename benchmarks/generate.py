"""Benchmark of ``r2r2r generate`` on the synthetic ``mug_coffee_maker`` task (Panda, default preset).

Prints ONE line with each figure next to its target (the issue's):

- end-to-end demos per minute, planning + rendering + encoding + writing, 2 workers at
  224x224 with two cameras, normalised to 150-frame episodes (goal 51, the paper's RTX
  4090 figure);
- the render-only floor measured in the same run: camera frames per second of the same
  scene in one process with nothing else happening, as demos/min on 2 cores (twice the
  one-process rate), and the ratio of the end-to-end figure to it;
- scaling from 1 to 2 local workers, steady-state render throughput (goal >= 1.8x);
- peak resident memory of a worker process (goal <= 1.5 GB);
- the writer's share of the episode time (goal <= 15%): the writer's CPU seconds per
  episode (``WriterStats.cpu_seconds``, encoding included, less the one-time lerobot import)
  over those plus the render workers' CPU seconds per episode (``render_cpu_seconds``:
  the shards' rendering, without the workers' start, imports and scene set-up).
  Beside it, the same share over the whole run (every CPU second of this process, the
  lerobot import and the collector included, over all of the run's), and the time inside
  the writer over the run's wall time (inflated on a machine whose cores the render
  workers fill: the writer then waits for a core);
- the load average, to flag a machine shared with other work (contended numbers are low).

The plan stage's inputs (``assets/``, ``track/``) are written from the example's ground
truth (``tests/pipeline/plan/gt_inputs.py``), with the textured ground-truth meshes as
render meshes, as perfect reconstruct and track stages would; then ``run_plan`` and
``run_generate`` run for real.

When the planner cannot plan ``mug_coffee_maker`` (no grasp found), the line says so and
the figures are measured on ``pick_toy`` instead.

Usage: ``python benchmarks/generate.py [--episodes N] [--scaling-episodes M]
[--checkpoint-every K] [--task NAME] [--root DIR]``
"""

from __future__ import annotations

import argparse
import os
import resource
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


from pipeline.task import Workspace  # noqa: E402

TASK = "mug_coffee_maker"
"""The issue's task; when the planner cannot plan it the benchmark says so and uses pick_toy."""
TARGET_FRAMES = 150


def _prepare(root: Path, name: str, episodes: int, checkpoint_every: int | None) -> Workspace:
    """A fresh copy of an example task with assets/ and track/ from its ground truth."""
    from tests.pipeline.plan.gt_inputs import ground_truth_task

    ws = ground_truth_task(root, name, textured=True)
    task = ws.load()
    task.plan.episodes = episodes
    task.generate.episodes = episodes
    task.generate.workers = 2
    if checkpoint_every is not None:
        task.generate.checkpoint_every = checkpoint_every
    ws.save(task)
    return ws


def _children_cpu() -> float:
    """CPU seconds of this process's finished children (the render workers, once joined)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _render_floor(ws: Workspace) -> tuple[float, int, str]:
    """Camera frames per second of one renderer on one plan, nothing else running."""
    from pipeline.render import EpisodeRenderer, RendererConfig, load_plan, plan_files, scene_config

    task = ws.load()
    traj = load_plan(next(iter(plan_files(ws.plans_dir).values())))
    config = RendererConfig(
        scene_config(ws, task, traj), task.render.randomisation, task.instruction
    )
    with EpisodeRenderer(config) as r:
        r.render_frames(traj)  # warm up (first frames upload textures)
        start = time.perf_counter()
        r.render_frames(traj)
        seconds = time.perf_counter() - start
        cams = len(r.camera_names)
        gl = r.gl_renderer
    return traj.length * cams / seconds, cams, gl


class _Times:
    """A null sink that records when each episode arrives (render throughput only)."""

    def __init__(self) -> None:
        self.t: list[float] = []

    def done_episodes(self) -> set[int]:
        return set()

    def write_episode(self, ep: object) -> None:
        self.t.append(time.perf_counter())


def _steady_rate(times: list[float], workers: int) -> float:
    """Episodes per second once every worker is busy: from the workers-th arrival to the last."""
    k = min(workers, len(times) - 1)
    return (len(times) - k) / (times[-1] - times[k - 1]) if len(times) > k else 0.0


def _scaling(ws: Workspace, episodes: int) -> tuple[float, float, float]:
    from pipeline.generate import EpisodeJob, run_episodes
    from pipeline.render import RendererConfig, episode_seed, load_plan, plan_files, scene_config

    task = ws.load()
    files = list(plan_files(ws.plans_dir).items())[:episodes]
    config = RendererConfig(
        scene_config(ws, task, load_plan(files[0][1])), task.render.randomisation, task.instruction
    )
    jobs = [EpisodeJob(i, episode_seed(0, i), str(p)) for i, p in files]
    rates = []
    for workers in (1, 2):
        sink = _Times()
        run_episodes(config, jobs, sink, workers=workers, shard_size=1)
        rates.append(_steady_rate(sink.t, workers))
    return rates[0] * 60, rates[1] * 60, rates[1] / rates[0] if rates[0] else 0.0


def main() -> int:
    parser = argparse.ArgumentParser(description="Benchmark of r2r2r generate (prints one line).")
    parser.add_argument(
        "--episodes",
        type=int,
        default=40,
        help="episodes planned and generated end to end (fixed costs weigh on short runs)",
    )
    parser.add_argument(
        "--scaling-episodes",
        type=int,
        default=6,
        help="episodes per worker count in the scaling run",
    )
    parser.add_argument("--task", default=TASK, help=f"example task (default {TASK})")
    parser.add_argument(
        "--checkpoint-every",
        type=int,
        default=None,
        help="generate.checkpoint_every (default: the task's, adaptive)",
    )
    parser.add_argument(
        "--root", type=Path, default=None, help="work folder (default: a temp folder, removed)"
    )
    args = parser.parse_args()
    if args.scaling_episodes < 4:
        # With 2 workers and fewer than 2 episodes each, there is no steady state to time.
        parser.error("--scaling-episodes must be at least 4 (2 per worker)")

    from pipeline.errors import R2R2RError
    from pipeline.generate import run_generate
    from pipeline.plan import run_plan

    load_before = os.getloadavg()[0]
    tmp = Path(tempfile.mkdtemp(prefix="r2r2r-bench-generate-")) if args.root is None else args.root
    try:
        task_name, note = args.task, ""
        ws = _prepare(tmp / task_name, task_name, args.episodes, args.checkpoint_every)
        t0 = time.perf_counter()
        try:
            plan = run_plan(ws)
        except R2R2RError as exc:
            # Say so, and measure the stage on the single-object task instead.
            note = f" [{task_name}: plan failed ({exc}); measured on pick_toy]"
            task_name = "pick_toy"
            ws = _prepare(tmp / task_name, task_name, args.episodes, args.checkpoint_every)
            t0 = time.perf_counter()
            plan = run_plan(ws)
        t_plan = time.perf_counter() - t0
        t0, cpu0, kids0 = time.perf_counter(), time.process_time(), _children_cpu()
        gen = run_generate(ws, workers=2)
        t_gen = time.perf_counter() - t0
        main_cpu, worker_cpu = time.process_time() - cpu0, _children_cpu() - kids0
        assert gen.engine is not None
        written = gen.written
        frames = gen.engine.frames / max(1, written)
        e2e = 60.0 * written / (t_plan + t_gen)
        e2e_150 = e2e * frames / TARGET_FRAMES
        assert gen.writer is not None
        wall_share = gen.writer.seconds / t_gen
        writer_ep = (gen.writer.cpu_seconds - gen.writer.import_seconds) / max(1, written)
        render_ep = gen.engine.render_cpu_seconds / max(1, written)
        episode_share = writer_ep / (writer_ep + render_ep)
        peak_gb = gen.engine.peak_rss_bytes / 1e9

        fps, cams, gl = _render_floor(ws)
        floor = 2 * 60.0 * fps / (TARGET_FRAMES * cams)
        r1, r2, scale = _scaling(ws, args.scaling_episodes)
    finally:
        if args.root is None:
            shutil.rmtree(tmp, ignore_errors=True)
    cores = os.cpu_count() or 1
    # The run's own workers raise the 1-minute load average; other work shows before it.
    load = load_before
    contended = (
        "CONTENDED: other work shares the cores, figures are low"
        if load > 0.5 * cores + 0.5
        else "quiet"
    )
    print(
        f"generate: end-to-end {e2e_150:.1f} demos/min at {TARGET_FRAMES} frames (goal 51; raw {e2e:.1f} at {frames:.0f} frames, "
        f"{written} episodes, plan {t_plan:.1f} s [{len(plan.valid)} valid], generate {t_gen:.1f} s) | "
        f"render-only floor {fps:.0f} cam-frames/s = {floor:.1f} demos/min on 2 cores, ratio {e2e_150 / floor:.2f} | "
        f"scaling 1->2 workers {scale:.2f}x (goal >= 1.8; {r1:.1f} -> {r2:.1f} demos/min render-only) | "
        f"peak RSS/worker {peak_gb:.2f} GB (goal <= 1.5) | writer {100 * episode_share:.1f}% of an episode's CPU "
        f"(goal <= 15%; {writer_ep:.3f} s writing, {render_ep:.3f} s rendering), whole run {100 * main_cpu / (main_cpu + worker_cpu):.0f}% "
        f"of its CPU ({main_cpu:.1f} s writer process, lerobot import {gen.writer.import_seconds:.1f} s of it; {worker_cpu:.1f} s render workers), "
        f"{100 * wall_share:.0f}% of its wall time | "
        f"{task_name}, Panda, 224x224, {cams} cams, default preset, {gl.split(' (')[0]} | "
        f"load avg before the run {load:.1f} on {cores} cores: {contended}{note}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
