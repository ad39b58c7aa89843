"""The ``r2r2r`` command line: one subcommand per stage.

Each stage package contributes a ``command`` module with ``HELP``,
``add_arguments(parser)`` and ``run(args) -> int``; a stage that has not
landed yet is simply absent from ``r2r2r --help``. User errors
(:class:`R2R2RError`) print one line and exit 2; anything else is a bug and
keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from types import ModuleType

from .errors import R2R2RError

# Order is the order of the pipeline, which is the order --help lists them in.
COMMANDS: dict[str, str] = {
    "demo": "pipeline.synthetic.command",
    "reconstruct": "pipeline.reconstruct.command",
    "track": "pipeline.track.command",
    "plan": "pipeline.plan.command",
    "generate": "pipeline.generate.command",
    "export": "pipeline.export.command",
    "validate": "pipeline.export.validate_command",
    "app": "app.command",
}


def _load(module: str) -> ModuleType | None:
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        # Only "this stage has not landed"; a missing dependency inside it is a bug.
        if exc.name is not None and module.startswith(exc.name):
            return None
        raise


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every available subcommand."""
    parser = argparse.ArgumentParser(
        prog="r2r2r",
        description="Real2Render2Real: robot demonstrations from a phone scan and one human video.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        module = _load(module_name)
        if module is None:
            continue
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``r2r2r`` console script."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "_run", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except R2R2RError as exc:
        print(f"r2r2r {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"r2r2r {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
