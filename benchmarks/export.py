"""Benchmark of the export stage: the LeRobot writer's cost per episode at 224x224.

One Panda pick-and-place episode (mink IK, 90 frames at 30 Hz, two 224x224 cameras, drawn
by a plain MuJoCo renderer of the test fixture) is written through ``DatasetWriter`` several
times (steady state, lerobot already imported):

- writer seconds (wall and CPU) per episode and per camera-frame, with the default
  checkpointing and with ``checkpoint_every=1`` (one LeRobot session per episode);
- ``r2r2r validate`` seconds per episode (with image checks) and the physics check's seconds
  per episode;
- the load average, to flag a shared machine (contended numbers are pessimistic).

The writer's share of a real generation run (the issue's figure, goal <= 15%) is printed by
``benchmarks/generate.py``: it needs r2r2r's own renderer and scene, not this fixture's
(which draws with shadows and is several times slower).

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


def _write(
    root: Path, name: str, spec, ep, n: int, every: int | None
) -> tuple[tuple[float, float], Path]:  # type: ignore[no-untyped-def]
    """Seconds per episode (wall inside the writer, CPU of this process), and the dataset."""
    ws = Workspace.create(root / name, Task(name=name, instruction=ep.task))
    writer = DatasetWriter.open(ws, spec, resume=False, checkpoint_every=every)
    writer.write_episode(replace(ep, index=10_000))  # warm-up: lerobot import, first session
    start, cpu = writer.stats.seconds, time.process_time()
    for i in range(n):
        writer.write_episode(replace(ep, index=i))
    writer.close()
    per_episode = (writer.stats.seconds - start) / n
    return (per_episode, (time.process_time() - cpu) / n), ws.dataset_dir


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--visual", action="store_true")
    args = parser.parse_args()

    spec = make_spec(cameras=("front", "side"), size=224, rate=3)
    ep = make_episode(0, spec, visual=args.visual)
    frames = ep.length
    per_frame = 1e3 / (frames * len(spec.cameras))

    with tempfile.TemporaryDirectory() as tmp:
        (w, cpu), ds = _write(Path(tmp), "default", spec, ep, args.episodes, None)
        (w1, cpu1), _ = _write(Path(tmp), "every1", spec, ep, args.episodes, 1)
        t = time.perf_counter()
        report = validate_dataset(ds)
        validate_s = (time.perf_counter() - t) / len(report.episodes)
    t = time.perf_counter()
    physics = check_rendered_episode(ep, spec, {"cube": cube_mesh()})
    physics_s = time.perf_counter() - t

    load = os.getloadavg()[0]
    print(
        f"export @224x224x2cams, {frames} frames/episode: writer {w:.2f} s/ep wall, {cpu:.2f} s CPU "
        f"({per_frame * w:.1f} / {per_frame * cpu:.1f} ms per camera-frame) | checkpoint_every=1 "
        f"{w1:.2f} s/ep wall, {cpu1:.2f} s CPU ({per_frame * w1:.1f} / {per_frame * cpu1:.1f} ms) | "
        f"the writer's share of a generation run: benchmarks/generate.py | validate {validate_s:.2f} s/ep "
        f"(ok={report.ok}) | physics check {physics_s:.2f} s/ep (ok={physics.ok}) | "
        f"load avg {load:.1f} on {os.cpu_count()} cores"
    )


if __name__ == "__main__":
    main()
