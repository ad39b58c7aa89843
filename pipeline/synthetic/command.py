"""``r2r2r demo``: build an example task, run every stage that exists on it, then open the app."""

from __future__ import annotations

import argparse
import time
from types import ModuleType

from ..errors import R2R2RError
from ..progress import tqdm_progress

HELP = "build a synthetic example task, run the whole pipeline on it and open the app"
DEFAULT_TASK = "pick_toy"


def _pipeline_stages() -> list[str]:
    """The workspace stages, in order (export and validate need paths; demo and app are no stages)."""
    from ..task import STAGES

    return list(STAGES)


def _module(name: str) -> ModuleType | None:
    from ..cli import COMMANDS, _load

    return _load(COMMANDS[name])


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from .build import EXAMPLES

    parser.add_argument(
        "--task",
        default=DEFAULT_TASK,
        choices=EXAMPLES,
        help=f"example to build (default {DEFAULT_TASK})",
    )
    parser.add_argument(
        "--size", default="full", choices=("small", "full"), help="example size (default full)"
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="random seed of the example (default 0)"
    )
    parser.add_argument(
        "--stages",
        default=None,
        help=f"comma-separated stages to run (default: all that exist of {','.join(_pipeline_stages())})",
    )
    parser.add_argument(
        "--episodes",
        type=int,
        default=10,
        help="episodes to generate (default 10; twice as many are planned, saved in task.json)",
    )
    parser.add_argument("--no-app", action="store_true", help="do not start the app at the end")


def _run_stage(name: str, module: ModuleType, task: str) -> int:
    parser = argparse.ArgumentParser(prog=f"r2r2r {name}")
    module.add_arguments(parser)
    args = parser.parse_args([task])
    args.command = name
    return int(module.run(args) or 0)


def run(args: argparse.Namespace) -> int:
    from .build import build_example, default_root

    stages = _pipeline_stages()
    wanted = (
        stages if args.stages is None else [s.strip() for s in args.stages.split(",") if s.strip()]
    )
    unknown = [s for s in wanted if s not in stages]
    if unknown:
        raise R2R2RError(f"unknown stage(s) {', '.join(unknown)}; choose from {','.join(stages)}")

    # Always under examples/tasks/: the stages write into the folder, and the small builds in
    # .cache/ are the tests' pristine fixtures.
    root = default_root(args.task, "full")
    if args.size != "full":
        root = root.with_name(f"{args.task}-{args.size}")
    t0 = time.perf_counter()
    with tqdm_progress(f"example {args.task}") as progress:
        ws = build_example(args.task, root, size=args.size, seed=args.seed, progress=progress)
    print(
        f"example task '{args.task}' ({args.size}) ready in {ws.root} ({time.perf_counter() - t0:.1f} s)"
    )

    if args.episodes < 1:
        raise R2R2RError("--episodes must be at least 1")
    task = ws.load()
    task.plan.episodes, task.generate.episodes = 2 * args.episodes, args.episodes
    ws.save(task)

    done: list[str] = []
    for name in [s for s in stages if s in wanted]:
        module = _module(name)
        if module is None:
            last = done[-1] if done else "building the example"
            print(f"stopped after {last}: the '{name}' stage is not available in this install yet")
            break
        print(f"--- r2r2r {name} {ws.root}")
        t0 = time.perf_counter()
        rc = _run_stage(name, module, str(ws.root))
        if rc != 0:
            print(f"stopped: 'r2r2r {name}' exited with {rc}")
            return rc
        print(f"--- {name} done in {time.perf_counter() - t0:.1f} s")
        done.append(name)
    else:
        print(f"ran {', '.join(done) if done else 'no stages'} on {ws.root}")
    validate = _module("validate")
    if "generate" in done and validate is not None:
        print(f"--- r2r2r validate {ws.dataset_dir}")
        rc = _run_stage("validate", validate, str(ws.dataset_dir))
        if rc != 0:
            print(f"stopped: 'r2r2r validate' exited with {rc}")
            return rc

    if args.no_app:
        return 0
    app = _module("app")
    if app is None:
        print("the app is not available in this install yet; open the task later with 'r2r2r app'")
        return 0
    parser = argparse.ArgumentParser(prog="r2r2r app")
    app.add_arguments(parser)
    app_args = parser.parse_args([str(ws.root)])
    app_args.command = "app"
    print(
        f"starting the app at http://{getattr(app_args, 'host', '127.0.0.1')}:{getattr(app_args, 'port', 8080)}"
    )
    return int(app.run(app_args) or 0)


__all__ = ["HELP", "add_arguments", "run"]
