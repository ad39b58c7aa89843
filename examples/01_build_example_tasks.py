"""Build the five synthetic example tasks and print how long each took.

Each task folder (``examples/tasks/<name>/`` for the full size,
``.cache/examples/<name>-small/`` for the small one) holds a scan, a demo
video and exact ground truth; see docs/formats.md "ground_truth/". A folder
that is already built with the same parameters and code is reused.

    .venv/bin/python examples/01_build_example_tasks.py [--size small|full] [--seed N] [NAME ...]
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

from pipeline.synthetic import EXAMPLES, build_example


def main() -> None:
    parser = argparse.ArgumentParser(description="Build the five synthetic example tasks.")
    parser.add_argument(
        "names",
        nargs="*",
        metavar="NAME",
        help=f"examples to build (default all: {', '.join(EXAMPLES)})",
    )
    parser.add_argument("--size", default="full", choices=("small", "full"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    for name in args.names or EXAMPLES:  # an unknown name fails with a one-line R2R2RError
        t0 = time.perf_counter()
        ws = build_example(name, size=args.size, seed=args.seed)
        wall = time.perf_counter() - t0
        timings = json.loads((ws.cache_dir / "synthetic_timings.json").read_text())
        photos = len(list(ws.scan_path().glob("*.jpg")))
        print(
            f"{name:18s} {args.size:5s} {wall:6.1f} s this call "
            f"(build: scan {timings['scan_s']:.1f} s, demo {timings['demo_s']:.1f} s, total {timings['total_s']:.1f} s, "
            f"cpu {timings.get('cpu_s', float('nan')):.1f} s; "
            f"{photos} photos) -> {ws.root}"
        )


if __name__ == "__main__":
    main()
