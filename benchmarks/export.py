"""Benchmark of the export stage: the LeRobot writer's share of episode time at 224x224.

One Panda pick-and-place episode (mink IK, 90 frames at 30 Hz) is rendered with MuJoCo at
224x224 from two cameras (the time a renderer spends on it), then written through
``DatasetWriter`` several times (steady state, lerobot already imported):

- writer seconds per episode (and per camera-frame, to compare with any renderer) and its
  share of render + write (goal <= 15%), at the default
  checkpoint cadence (every 10 episodes) and at ``checkpoint_every=1`` (one LeRobot session
  per episode: most crash-safe, slowest);
- ``r2r2r validate`` seconds per episode (with image checks) and the physics check's seconds
  per episode;
- the load average, to flag a shared machine (contended numbers are pessimistic).

The renderer draws the Panda's coarse collision meshes by default (fast on llvmpipe, so the
share is a pessimistic upper bound); ``--visual`` draws the detailed visual meshes.

Usage: ``python benchmarks/export.py [--episodes N] [--visual]``
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("MENAGERIE_ROOT", str(ROOT.parent / "shared" / "menagerie"))
sys.path.insert(0, str(ROOT))

from pipeline.export import DatasetWriter  # noqa: E402
from pipeline.export.physics import check_rendered_episode  # noqa: E402
from pipeline.export.validate import validate_dataset  # noqa: E402
from pipeline.task import Task, Workspace  # noqa: E402
from tests.pipeline.export._episodes import cube_mesh, make_episode, make_spec  # noqa: E402


def _write(root: Path, name: str, spec, ep, n: int, every: int) -> tuple[float, Path]:  # type: ignore[no-untyped-def]
    ws = Workspace.create(root / name, Task(name=name, instruction=ep.task))
    writer = DatasetWriter.open(ws, spec, resume=False, checkpoint_every=every)
    writer.write_episode(replace(ep, index=10_000))  # warm-up: lerobot import, first session
    start = writer.stats.seconds
    for i in range(n):
        writer.write_episode(replace(ep, index=i))
    per_episode = (writer.stats.seconds - start) / n
    writer.close()
    return per_episode, ws.dataset_dir


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--visual", action="store_true")
    args = parser.parse_args()

    spec = make_spec(cameras=("front", "side"), size=224, rate=3)
    t = time.perf_counter()
    ep = make_episode(0, spec, visual=args.visual)
    render_s = time.perf_counter() - t
    frames = ep.length

    with tempfile.TemporaryDirectory() as tmp:
        w10, ds = _write(Path(tmp), "every10", spec, ep, args.episodes, 10)
        w1, _ = _write(Path(tmp), "every1", spec, ep, args.episodes, 1)
        t = time.perf_counter()
        report = validate_dataset(ds)
        validate_s = (time.perf_counter() - t) / len(report.episodes)
    t = time.perf_counter()
    physics = check_rendered_episode(ep, spec, {"cube": cube_mesh()})
    physics_s = time.perf_counter() - t

    load = os.getloadavg()[0]
    print(
        f"export @224x224x2cams, {frames} frames/episode ({'visual' if args.visual else 'collision'} meshes): "
        f"render {render_s:.2f} s/ep | writer {w10:.2f} s/ep ({1e3 * w10 / (frames * len(spec.cameras)):.1f} ms "
        f"per camera-frame) -> share {100 * w10 / (render_s + w10):.1f}% "
        f"(goal <= 15%) | writer checkpoint_every=1 {w1:.2f} s/ep -> share "
        f"{100 * w1 / (render_s + w1):.1f}% (goal <= 15%) | validate {validate_s:.2f} s/ep "
        f"(ok={report.ok}) | physics check {physics_s:.2f} s/ep (ok={physics.ok}) | "
        f"load avg {load:.1f} on {os.cpu_count()} cores"
    )


if __name__ == "__main__":
    main()
