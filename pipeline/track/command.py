"""``r2r2r track TASK``: run the track stage from the command line."""

from __future__ import annotations

import argparse
import warnings

from ..progress import tqdm_progress
from ..task import Workspace

HELP = "track the parts, hands and grasps of the demo video (writes track/)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("task", help="the task folder")
    parser.add_argument(
        "--no-cache", action="store_true", help="re-run the video pass even if cached"
    )
    parser.add_argument(
        "--split-by-motion",
        action="store_true",
        help="make each piece the demo moves on its own (a drawer, a handle) a part, and merge "
        "each part it moves only with its parent into it: adds 'carve' and 'merge' part edits "
        "to task.json, re-runs reconstruct, then tracks again (repeated while the new track asks "
        "for more, three rounds at most)",
    )


def run(args: argparse.Namespace) -> int:
    from .motion_split import split_by_motion
    from .stage import TrackWarning, run_track

    ws = Workspace.open(args.task)
    added: list[str] = []
    merged: list[str] = []
    with warnings.catch_warnings(record=True) as caught, tqdm_progress("track") as progress:
        warnings.simplefilter("always", TrackWarning)
        if args.split_by_motion:
            result, added, merged = split_by_motion(
                ws, progress=progress, use_cache=not args.no_cache
            )
        else:
            result = run_track(ws, progress=progress, use_cache=not args.no_cache)
    if args.split_by_motion:
        if added:
            print(f"split by motion: new part(s) {', '.join(added)} (carve edits in task.json)")
        if merged:
            print(
                f"merged by motion: part(s) {', '.join(merged)} move only with their parent, now "
                "one part with it (merge edits in task.json)"
            )
        if not added and not merged:
            print(
                "split by motion: the demo moves no piece of a part on its own, nor a part only "
                "with its parent; nothing changed"
            )
    for w in caught:
        if issubclass(w.category, TrackWarning):
            print(f"warning: {w.message}")
    worst = max(result.missing.values()) if result.missing else 0.0
    speed = "from cache" if result.cached else f"{result.fps:.1f} fps"
    print(
        f"tracked {len(result.parts)} part(s) over {result.frames} frames in {result.seconds:.1f} s ({speed}); "
        f"camera from {result.camera_source}; at most {worst:.1%} frames without a pose"
        + (
            f" ({max(result.carried.values()):.0%} posed from the carrying hand)"
            if any(result.carried.values())
            else ""
        )
        + "; "
        f"{result.low_confidence} low-confidence segment(s); hands: "
        + (", ".join(f"{h} ({s})" for h, s in result.hand_source.items()) or "none")
    )
    return 0
