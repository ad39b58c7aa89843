"""Review a demo's track and correct it, as the app's Track tab does, from Python.

``r2r2r track`` writes ``track/track.npz`` (every part's ``T_world_part`` per
frame as wxyz + xyz, its confidence, whether a measurement backs it) and
``track/events.json`` (each hand's grasped part and its grasp and release
frames, the low-confidence segments, the joints found); docs/formats.md has
every field. A correction is an entry in ``task.json``: here the first
low-confidence segment is marked bad (``task.track.bad``), so the next run
fills those frames from the good ones either side, as the app's "Mark range
bad for part" does. The video's measurements are cached, so the re-run only
redoes the smoothing, the hand carry and the joints.

Without a task folder it uses the small ``turn_faucet`` example, whose handle
turns on a revolute joint.

    .venv/bin/python examples/03_review_a_track.py [TASK]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from pipeline import R2R2RError, Workspace, stage_status
from pipeline.reconstruct import run_reconstruct
from pipeline.synthetic import build_example
from pipeline.task.sections import BadRange, FrameRange
from pipeline.track import run_track


def summary(ws: Workspace) -> dict:
    """Print the track's figures and return its ``events.json``."""
    track = np.load(ws.track_dir / "track.npz")
    events = json.loads((ws.track_dir / "events.json").read_text())
    parts = json.loads((ws.assets_dir / "parts.json").read_text())["parts"]
    names = [{p["id"]: p["name"] for p in parts}[int(i)] for i in track["part_ids"]]
    confidence, valid = track["confidence"], track["valid"]  # (F, P) each
    for p, name in enumerate(names):
        print(
            f"  {name}: confidence median {np.median(confidence[:, p]):.2f}, "
            f"measured in {valid[:, p].mean():.0%} of {len(valid)} frames"
        )
    for hand in events["hands"]:
        print(
            f"  {hand['hand']} hand grasps '{hand['part']}' at frame {hand['grasp_frame']}, "
            f"releases it at {hand['release_frame']} (from {hand['source']})"
        )
    for joint in events["joints"]:
        lo, hi = joint["range"]
        unit, scale = ("deg", 180 / np.pi) if joint["type"] == "revolute" else ("m", 1.0)
        print(
            f"  joint {joint['parent']} -> {joint['child']}: {joint['type']}, axis "
            f"{np.round(joint['axis_world'], 3).tolist()}, range {lo * scale:.1f} to {hi * scale:.1f} {unit}"
        )
    segments = [(s["part"], s["start"], s["stop"]) for s in events["low_confidence"]]
    print(f"  low-confidence segments: {segments or 'none'}")
    return events


def review(ws: Workspace) -> tuple[dict, dict]:
    """Track ``ws`` if needed, mark its first low-confidence segment bad, track again.

    Returns ``events.json`` before and after the correction.
    """
    if stage_status(ws, "reconstruct") != "fresh":
        run_reconstruct(ws)
    if stage_status(ws, "track") != "fresh":
        run_track(ws)
    print("track:")
    before = summary(ws)
    if not before["low_confidence"]:
        return before, before
    first = before["low_confidence"][0]
    task = ws.load()
    task.track.bad.append(
        BadRange(part=first["part"], frames=FrameRange(start=first["start"], stop=first["stop"]))
    )
    ws.save(task)
    print(f"marked frames {first['start']}-{first['stop'] - 1} of '{first['part']}' bad; again:")
    run_track(ws)  # the raw pass comes from the cache
    return before, summary(ws)


def main() -> None:
    parser = argparse.ArgumentParser(description="Review a track and mark a segment bad.")
    parser.add_argument(
        "task", nargs="?", type=Path, help="task folder (default: small turn_faucet)"
    )
    args = parser.parse_args()
    try:
        ws = Workspace.open(args.task) if args.task else build_example("turn_faucet", size="small")
        review(ws)
    except R2R2RError as exc:  # a user's error is one line; anything else is a bug's traceback
        raise SystemExit(f"03_review_a_track: {exc}") from None


if __name__ == "__main__":
    main()
