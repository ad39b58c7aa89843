"""Benchmark of ``r2r2r track`` on the five synthetic example tasks, against their ground truth.

Prints, per task and overall, each figure next to its target (the issue's):
rotation error median <= 1 deg and p95 <= 3 deg; translation error median <=
2% of the object size; frames without a pose < 2%; grasped part right (both
hands in the bimanual task); grasp frame within 3 frames; joint axis error <=
3 deg and the right type; speed >= 10 fps (2 cores, 640x480, hands included).
Also the true hinge point's distance from a revolute joint's estimated axis
(no target: a handle's poses follow from it).

The assets come from ``pipeline.reconstruct`` when it is installed, else from
the ground-truth fixture ``tests/pipeline/track/gt_assets.py`` (said in the
output). Parts come from the task's default cut, then ``--parts motion`` (the
default) tracks as ``r2r2r track --split-by-motion`` does: a piece the demo moves on
its own (the drawer, the faucet handle) is carved into a part and the task is
reconstructed and tracked again. ``--parts cut`` instead cuts the articulated
examples at part scale 0.3, as a user would with the slider. The reconstructed world is aligned to the ground-truth world by the
similarity that maps the reconstructed scan cameras onto the true ones, and
each part's frame by its scan-time pose, before errors are taken.

``--cached`` re-tracks the tasks a run left under ``--root`` as they stand (their scans and
parts as that run split them) from their cached raw passes where those are still valid: an
A/B of a change after the raw pass in a minute, not a fresh benchmark (the raw pass's speed
is not measured there; the stage's after it is).

Usage: ``python benchmarks/track.py [--size small|full] [--tasks a,b] [--root DIR [--cached]]``
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.errors import R2R2RError  # noqa: E402
from pipeline.geometry import as_matrix  # noqa: E402
from pipeline.task import Workspace  # noqa: E402

TASKS = ("pick_toy", "mug_coffee_maker", "open_drawer", "turn_faucet", "lift_box_bimanual")
ARTICULATED_CUT = 0.3  # part-group cut of the articulated examples (moving piece split off)


def _umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity ``dst ~ s R src + t`` (least squares)."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(U @ Vt))
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / (a**2).sum(1).mean())
    return s, R, mu_d - s * R @ mu_s


def _assets(ws: Workspace, which: str, parts: str) -> str:
    try:
        run_reconstruct = importlib.import_module("pipeline.reconstruct").run_reconstruct
    except (ImportError, AttributeError):
        run_reconstruct = None
    if which == "fixture":
        run_reconstruct = None
    if run_reconstruct is not None:
        from pipeline.task import read_manifest, stage_status

        scene = json.loads((ws.ground_truth_dir / "scene.json").read_text())
        task = ws.load()
        if parts == "cut" and scene["joints"] and task.reconstruct.cut_scale > ARTICULATED_CUT:
            # The part review a user does in the app: at the default cut the drawer (the
            # faucet handle) stays one part with its cabinet (body); docs/formats.md.
            task.reconstruct.cut_scale = ARTICULATED_CUT
            ws.save(task)

        fixture = (read_manifest(ws, "reconstruct") or {}).get("fixture")
        if fixture or stage_status(ws, "reconstruct") != "fresh":
            run_reconstruct(ws)
        return "pipeline.reconstruct"
    from tests.pipeline.track.gt_assets import build_gt_assets

    build_gt_assets(ws)
    return "ground-truth fixture tests/pipeline/track/gt_assets.py"


def _gt_centres(gt: Path, scene: dict) -> dict[str, np.ndarray]:
    """Bounding-box centre of every true part at scan time, world frame."""
    import trimesh

    out = {}
    for p in scene["parts"]:
        mesh = trimesh.load(gt / p["mesh"], force="mesh", process=False)
        assert isinstance(mesh, trimesh.Trimesh)
        v = np.asarray(mesh.vertices) @ as_matrix(np.asarray(p["T_world_part_scan"]))[:3, :3].T
        v = v + as_matrix(np.asarray(p["T_world_part_scan"]))[:3, 3]
        out[p["name"]] = (v.min(axis=0) + v.max(axis=0)) / 2
    return out


def _rot_err_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    cos = (np.trace(np.swapaxes(Ra, -1, -2) @ Rb, axis1=-2, axis2=-1) - 1) / 2
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def evaluate(ws: Workspace) -> dict:
    """Errors of ``ws``'s track/ against its ground_truth/."""
    gt = ws.ground_truth_dir
    scene = json.loads((gt / "scene.json").read_text())
    demo = np.load(gt / "demo.npz")
    cams_gt = json.loads((gt / "scan_cameras.json").read_text())
    cams = json.loads((ws.assets_dir / "cameras.json").read_text())
    parts = json.loads((ws.assets_dir / "parts.json").read_text())["parts"]
    tr = np.load(ws.track_dir / "track.npz")
    # A frame has a pose when the part was measured in it or it was posed from the hand
    # carrying it (``carried``, absent in tracks written before it existed).
    posed = tr["valid"] | (tr["carried"] if "carried" in tr.files else False)
    events = json.loads((ws.track_dir / "events.json").read_text())
    report = json.loads((ws.track_dir / "report.json").read_text())

    # World alignment: reconstructed scan cameras -> true scan cameras.
    gt_centres = {
        im["file"]: as_matrix(np.asarray(im["T_world_cam"]))[:3, 3] for im in cams_gt["images"]
    }
    pairs = [
        (as_matrix(np.asarray(im["T_world_cam"]))[:3, 3], gt_centres[im["file"]])
        for im in cams["images"]
        if im.get("T_world_cam") is not None and im["file"] in gt_centres
    ]
    s, R, t = _umeyama(np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs]))
    S = np.eye(4)
    S[:3, :3], S[:3, 3] = R, t

    def to_gt(T: np.ndarray) -> np.ndarray:
        out = np.array(T, copy=True)
        out[..., :3, 3] *= s
        return S @ out

    names_gt = [str(n) for n in demo["part_names"]]
    ids = [int(i) for i in tr["part_ids"]]
    by_id = {int(p["id"]): p for p in parts}
    # Reconstructed parts are matched to true parts by their scan-time centres.
    centres_gt = _gt_centres(gt, scene)
    gt_of: dict[str, str] = {}
    for pid in ids:
        c = to_gt(as_matrix(np.asarray(by_id[pid]["T_world_part"])))[:3, 3]
        gt_of[by_id[pid]["name"]] = min(
            centres_gt, key=lambda n: float(np.linalg.norm(centres_gt[n] - c))
        )
    T_track = to_gt(as_matrix(tr["T_world_part"]))  # (F, P, 4, 4)
    T_true = as_matrix(demo["T_world_part"])
    F = min(len(T_track), len(T_true))
    cpu = report.get("cpu_seconds", 0.0)
    out: dict = {
        "parts": {},
        "fps": report["fps"],
        "fps_stage": report["frames"] / report["seconds"] if report["seconds"] else 0.0,
        "fps_cpu": report["frames"] / cpu if cpu else 0.0,
        "camera_source": report["camera_source"],
        "K_source": report.get("K_source"),
    }
    rot_all, trans_all = [], []
    threshold = ws.load().track.min_confidence
    for k, pid in enumerate(ids):
        name = by_id[pid]["name"]
        g = names_gt.index(gt_of[name])
        T_rec_scan = to_gt(as_matrix(np.asarray(by_id[pid]["T_world_part"])))
        T_gt_scan = as_matrix(np.asarray(scene["parts"][g]["T_world_part_scan"]))
        offset = np.linalg.inv(T_gt_scan) @ T_rec_scan  # rec part frame in the gt part frame
        truth = T_true[:F, g] @ offset
        est = T_track[:F, k]
        rot = _rot_err_deg(est[:, :3, :3], truth[:, :3, :3])
        size = float(np.linalg.norm(np.asarray(by_id[pid]["extent"]) * s))
        trans = np.linalg.norm(est[:, :3, 3] - truth[:, :3, 3], axis=1) / size
        rot_all.append(rot)
        trans_all.append(trans)
        out["parts"][name] = {
            "rot_median": float(np.median(rot)),
            "rot_p95": float(np.percentile(rot, 95)),
            "trans_median_pct": 100 * float(np.median(trans)),
            "no_pose_pct": 100 * float(1 - posed[:F, k].mean()),
            "unseen_pct": 100 * float(1 - tr["valid"][:F, k].mean()),
        }
        # Does the confidence say where the track is wrong? Wrong: off the goal (3 deg, 2%).
        low = tr["confidence"][:F, k] < threshold
        wrong = (rot > 3.0) | (trans > 0.02)
        out["parts"][name] |= {
            "low_pct": 100 * float(low.mean()),
            "low_but_right_pct": 100 * float((low & ~wrong).sum() / max((~wrong).sum(), 1)),
            "wrong_flagged_pct": 100 * float((low & wrong).sum() / wrong.sum())
            if wrong.any()
            else None,
        }
    rot_c, trans_c = np.concatenate(rot_all), np.concatenate(trans_all)
    out["rot_median"] = float(np.median(rot_c))
    out["rot_p95"] = float(np.percentile(rot_c, 95))
    out["trans_median_pct"] = 100 * float(np.median(trans_c))
    out["no_pose_pct"] = 100 * float(1 - posed.mean())
    out["unseen_pct"] = 100 * float(1 - tr["valid"].mean())
    hands = {h["hand"]: h for h in events["hands"]}
    out["grasp"] = {}
    for hand, part in scene["grasped"].items():
        e = hands.get(hand)
        out["grasp"][hand] = {
            "part_ok": e is not None and gt_of.get(e["part"]) == part,
            "grasp_err": None if e is None else abs(e["grasp_frame"] - scene["grasp_frame"][hand]),
            "release_err": None
            if e is None
            else abs(e["release_frame"] - scene["release_frame"][hand]),
            "source": None if e is None else e.get("source"),
        }
    out["joints"] = {}
    for j in scene["joints"]:
        est = next((e for e in events["joints"] if gt_of.get(e["child"]) == j["child"]), None)
        if est is None:
            out["joints"][j["child"]] = {"type_ok": False, "axis_err_deg": None}
            continue
        a = R @ np.asarray(est["axis_world"]) / np.linalg.norm(est["axis_world"])
        b = np.asarray(j["axis_world"]) / np.linalg.norm(j["axis_world"])
        ang = float(np.degrees(np.arccos(np.clip(abs(a @ b), -1, 1))))
        hinge_mm = None
        if j["type"] == "revolute" and est["type"] == "revolute":
            # How far the estimated axis line passes from the true hinge point.
            d = s * R @ np.asarray(est["origin_world"]) + t - np.asarray(j["origin_world"])
            hinge_mm = 1000 * float(np.linalg.norm(d - a * (a @ d)))
        out["joints"][j["child"]] = {
            "type_ok": est["type"] == j["type"],
            "axis_err_deg": ang,
            "type": est["type"],
            "hinge_mm": hinge_mm,
        }
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--size", default="small", choices=("small", "full"))
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument(
        "--assets",
        default="reconstruct",
        choices=("reconstruct", "fixture"),
        help="assets from pipeline.reconstruct (default, when installed) or the ground-truth fixture",
    )
    ap.add_argument(
        "--parts",
        default="motion",
        choices=("motion", "cut"),
        help="split parts by the demo's motion (default) or cut the articulated examples at 0.3",
    )
    ap.add_argument(
        "--root", default=None, help="where the example tasks are built (default: a temp folder)"
    )
    ap.add_argument(
        "--cached",
        action="store_true",
        help="re-track the tasks under --root as they stand, from their cached raw passes",
    )
    args = ap.parse_args()
    if args.cached and not (args.root and Path(args.root).is_dir()):
        ap.error("--cached re-tracks an earlier run's tasks: give that run's --root")
    os.environ.setdefault("MUJOCO_GL", "egl")
    from pipeline.synthetic import build_example
    from pipeline.track import run_track
    from pipeline.track.motion_split import split_by_motion

    root = Path(args.root) if args.root else Path(tempfile.mkdtemp(prefix="r2r2r-bench-track-"))
    results = {}
    failed: list[str] = []
    source = ""
    for name in args.tasks.split(","):
        if args.cached:
            if not (root / name / "task.json").is_file():
                print(f"{name:18s} not under {root}: skipped")
                continue
            ws = Workspace.open(root / name)
            source = "the scans under --root, re-tracked from their cached raw passes"
        else:
            ws = build_example(name, root / name, size=args.size)
            source = _assets(ws, args.assets, args.parts)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                if args.cached:
                    run_track(ws)
                elif args.parts == "motion" and source == "pipeline.reconstruct":
                    _, added, merged = split_by_motion(ws, use_cache=False)
                    if added:
                        print(f"{name:18s} split by motion: new part(s) {', '.join(added)}")
                    if merged:
                        print(f"{name:18s} merged by motion: {', '.join(merged)} into its parent")
                else:
                    run_track(ws, use_cache=False)
            except R2R2RError as exc:
                print(f"{name:18s} FAILED: {exc}", flush=True)
                failed.append(name)
                continue
        res = evaluate(ws)
        res["wall_s"] = time.perf_counter() - t0
        results[name] = res
        g = " ".join(
            f"{h}:{'ok' if v['part_ok'] else 'WRONG'}/grasp±{v['grasp_err']}/release±{v['release_err']}({v['source']})"
            for h, v in res["grasp"].items()
        )
        j = " ".join(
            f"{c}:{v.get('type')}/{v['axis_err_deg']:.2f}deg"
            + (f"/hinge {v['hinge_mm']:.0f} mm" if v.get("hinge_mm") is not None else "")
            if v["axis_err_deg"] is not None
            else f"{c}:missing"
            for c, v in res["joints"].items()
        )
        speed = (
            f"stage {res['fps_stage']:.1f} fps"
            if args.cached
            else f"{res['fps']:.1f} fps ({res['fps_cpu']:.1f}/cpu-s; stage {res['fps_stage']:.1f})"
        )
        print(
            f"{name:18s} rot med {res['rot_median']:.2f} p95 {res['rot_p95']:.2f} deg | trans med {res['trans_median_pct']:.2f}% | "
            f"no pose {res['no_pose_pct']:.1f}% | {speed} | "
            f"cam {res['camera_source']} K {res['K_source']} | {g} {j}",
            flush=True,
        )
        for part, v in res["parts"].items():
            print(
                f"    {part:14s} rot med {v['rot_median']:.2f} p95 {v['rot_p95']:.2f} | trans med {v['trans_median_pct']:.2f}% | "
                f"no pose {v['no_pose_pct']:.1f}% | low confidence {v['low_pct']:.0f}% of frames "
                f"({v['low_but_right_pct']:.0f}% of the right ones"
                + (
                    f", {v['wrong_flagged_pct']:.0f}% of the wrong ones)"
                    if v["wrong_flagged_pct"] is not None
                    else ", none wrong)"
                )
                + (
                    f" (part unseen {v['unseen_pct']:.1f}%, the rest posed from the hand)"
                    if v["unseen_pct"] > v["no_pose_pct"]
                    else ""
                )
            )
    if not results:
        print(f"\ntrack benchmark: every task failed ({', '.join(failed)})")
        return 1
    per_part = [v for r in results.values() for v in r["parts"].values()]
    rm = max(v["rot_median"] for v in per_part)
    rp = max(v["rot_p95"] for v in per_part)
    tm = max(v["trans_median_pct"] for v in per_part)
    npct = max(v["no_pose_pct"] for v in per_part)
    unseen = max(v["unseen_pct"] for v in per_part)
    parts_ok = all(v["part_ok"] for r in results.values() for v in r["grasp"].values())
    gerr = max((v["grasp_err"] or 0) for r in results.values() for v in r["grasp"].values())
    jerr = [v["axis_err_deg"] for r in results.values() for v in r["joints"].values()]
    jtype = all(v["type_ok"] for r in results.values() for v in r["joints"].values())
    fps = min(r["fps"] for r in results.values())
    fps_cpu = min(r["fps_cpu"] for r in results.values())
    fps_stage = min(r["fps_stage"] for r in results.values())
    print(f"\ntrack benchmark ({args.size}; assets from {source}; worst part or task per figure):")
    if failed:
        print(f"  FAILED tasks (not in the figures): {', '.join(failed)}")
    print(f"  rotation error median  {rm:6.2f} deg   (target <= 1)")
    print(f"  rotation error p95     {rp:6.2f} deg   (target <= 3)")
    print(f"  translation median     {tm:6.2f} %     (target <= 2% of object size)")
    print(f"  frames without a pose  {npct:6.2f} %     (target < 2)")
    print(
        f"  frames the part unseen {unseen:6.2f} %     (posed from the carrying hand or gap-filled)"
    )
    right_low = max(v["low_but_right_pct"] for v in per_part)
    flagged = [v["wrong_flagged_pct"] for v in per_part if v["wrong_flagged_pct"] is not None]
    print(
        f"  right frames flagged   {right_low:6.1f} %     (low confidence where the track is within 3 deg, 2%: false alarms)"
    )
    if flagged:
        print(
            f"  wrong frames flagged   {min(flagged):6.1f} %     (low confidence where it is not: the worst part)"
        )
    print(f"  grasped part right     {parts_ok!s:>6}       (target: every task, both hands)")
    print(f"  grasp frame error      {gerr:6d} frames (target <= 3)")
    print(
        f"  joint axis error       {max(jerr) if jerr else float('nan'):6.2f} deg   (target <= 3), types right: {jtype}"
    )
    hinge = [
        v["hinge_mm"] for r in results.values() for v in r["joints"].values() if v.get("hinge_mm")
    ]
    if hinge:
        print(
            f"  hinge point error      {max(hinge):6.1f} mm    (revolute: the axis line from the true hinge)"
        )
    if args.cached:
        print(
            f"  speed (wall, stage)    {fps_stage:6.1f} fps    (the stage after the cached raw pass; the raw pass not measured)"
        )
        return 0
    print(
        f"  speed (wall)           {fps:6.1f} fps    (target >= 10 on 2 cores, hands included; the raw pass; machine shared with other jobs)"
    )
    print(
        f"  speed (wall, stage)    {fps_stage:6.1f} fps    (the whole track stage: raw pass, smoothing, carry, joints, outputs)"
    )
    print(
        f"  speed (CPU time)       {fps_cpu:6.1f} fps    (frames per CPU-second of the raw pass, all threads: a 1-core bound)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
