"""Structure from motion with pycolmap on the CPU.

SIFT features, matching (exhaustive for up to ``EXHAUSTIVE_MAX`` images, else
visual-word retrieval pairs plus each image's successors in capture order: on
the 60-photo synthetic mug about half the pairs of exhaustive matching, all 60
registered at 0.015 deg median error), incremental mapping with bundle adjustment.

Measured on a real 20-photo phone capture (CO3D apple, 1280 px): pycolmap's
defaults register 13/20 because two stretches of the orbit hang on by 18 to 26
two-view inliers, under the mapper's ``abs_pose_min_num_inliers=30``; 15 with a
0.1 inlier ratio registers 19/20 at the same accuracy. More features, a larger
image or guided matching did not help without it (guided matching gets 20/20 at
three times the matching time). The feature count falls with the image count
so matching stays inside the time budget.

Known limit: identical textures in two places (the ``turn_faucet`` example hangs
the same painting on two walls) can place two photos on the wrong side of the
orbit with hundreds of consistent inliers; pycolmap's defaults do the same.
"""

# open3d, cv2 and fast-simplification stubs reject valid numpy arguments.
# pyright: reportCallIssue=false, reportArgumentType=false, reportReturnType=false, reportAssignmentType=false, reportGeneralTypeIssues=false

from __future__ import annotations

import shutil
import threading
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
import pycolmap

from ..errors import R2R2RError
from .images import ScanImages

EXHAUSTIVE_MAX = 40
F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SfmResult:
    """A sparse reconstruction in SfM units (arbitrary scale and frame).

    Attributes:
        names: Every scan image, in the scan's order.
        registered: ``(I,)`` bool, whether each image got a pose.
        K: ``(I, 3, 3)`` pinhole intrinsics in working pixels (NaN when unregistered).
        dist_k1: ``(I,)`` radial distortion (SIMPLE_RADIAL ``k``).
        T_cam_sfm: ``(I, 4, 4)`` world-to-camera (OpenCV) in SfM units (NaN when unregistered).
        xyz: ``(N, 3)`` sparse points.
        rgb: ``(N, 3)`` uint8 colours.
        descriptors: ``(N, 128)`` uint8 mean SIFT descriptor of each point's observations.
        track_length: ``(N,)`` observations per point.
        mean_reprojection_px: Mean reprojection error.
        models: Number of separate models pycolmap made.
        features_per_image: SIFT features asked for per image.
        mirrored: Images left out because :func:`mirrored_runs` found them registered on
            the far side of the scene.
    """

    names: tuple[str, ...]
    registered: npt.NDArray[np.bool_]
    K: F64
    dist_k1: F64
    T_cam_sfm: F64
    xyz: F64
    rgb: npt.NDArray[np.uint8]
    descriptors: npt.NDArray[np.uint8]
    track_length: npt.NDArray[np.int64]
    mean_reprojection_px: float
    models: int
    features_per_image: int
    mirrored: tuple[str, ...] = ()


MIRROR_RUN = 3  # longest run of photos that can be registered on the wrong side
MIRROR_NEIGHBOURS_DEG = 60.0  # the photos around such a run are turned this much at most
MIRROR_AWAY_DEG = 120.0  # and the run at least this much from both


def mirrored_runs(T_cam: F64) -> list[int]:
    """Photos registered facing the scene from its far side: a near-symmetric object's trap.

    A faucet or a box seen from behind can match its front well enough for SfM to place
    a photo or two on the opposite side of the scan, turned about 180 degrees, with low
    reprojection error. Photos are taken in order around the objects, so a short run
    (at most ``MIRROR_RUN``) whose orientations are turned by more than ``MIRROR_AWAY_DEG``
    from the photos just before and after it, while those two are within
    ``MIRROR_NEIGHBOURS_DEG`` of each other, is such a misplacement.

    Args:
        T_cam: ``(I, 4, 4)`` world-to-camera poses in the scan's order, NaN where unregistered.

    Returns:
        Indices of the photos in such runs.
    """
    idx = [i for i in range(len(T_cam)) if np.all(np.isfinite(T_cam[i]))]

    def angle(a: int, b: int) -> float:
        """Rotation between two photos' orientations (turning about the scene: its azimuth)."""
        R = T_cam[idx[a], :3, :3] @ T_cam[idx[b], :3, :3].T
        return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))

    out: set[int] = set()
    for length in range(1, MIRROR_RUN + 1):
        for s in range(1, len(idx) - length):
            before, after = s - 1, s + length
            run = range(s, s + length)
            if angle(before, after) > MIRROR_NEIGHBOURS_DEG:
                continue
            if all(min(angle(k, before), angle(k, after)) > MIRROR_AWAY_DEG for k in run):
                out.update(idx[k] for k in run)
    return sorted(out)


def features_for(n_images: int) -> int:
    """SIFT features per image: matching costs ``pairs * f^2``, so fewer for more images."""
    return 4096 if n_images <= 30 else 2048


def _retrieval_pairs(
    db: pycolmap.Database, ids: list[int], k: int = 20, successors: int = 5
) -> list[tuple[int, int]]:
    """Image pairs by visual words: the ``k`` most similar images of each, plus its successors.

    Words are k-means centres (OpenCV) of a descriptor sample; images are compared
    by the cosine of their tf-idf word histograms.
    """
    rng = np.random.default_rng(0)
    descs = [np.asarray(db.read_descriptors(i).data, np.float32) for i in ids]
    sample = np.concatenate(
        [d[rng.choice(len(d), min(len(d), 100), replace=False)] for d in descs if len(d)]
    )
    n_words = int(min(256, max(8, len(sample) // 20)))
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 10, 1.0)
    cv2.setRNGSeed(0)
    _, _, words = cv2.kmeans(sample, n_words, None, criteria, 1, cv2.KMEANS_PP_CENTERS)
    w2 = np.sum(words**2, axis=1)
    hist = np.zeros((len(ids), n_words))
    for i, d in enumerate(descs):
        if len(d):
            d = d[:: max(1, len(d) // 1000)]
            word = np.argmin(w2[None, :] - 2.0 * d @ words.T, axis=1)
            np.add.at(hist[i], word, 1.0)
    idf = np.log(len(ids) / (1.0 + (hist > 0).sum(0)))
    v = hist * idf
    v /= np.linalg.norm(v, axis=1, keepdims=True) + 1e-12
    sim = v @ v.T
    np.fill_diagonal(sim, -1)
    pairs = set()
    for i in range(len(ids)):
        for j in np.argsort(-sim[i])[:k]:
            pairs.add((min(i, int(j)), max(i, int(j))))
        for j in range(i + 1, min(len(ids), i + 1 + successors)):
            pairs.add((i, j))
    return sorted(pairs)


def run_sfm(scan: ScanImages, work: Path, *, cancel: threading.Event | None = None) -> SfmResult:
    """Reconstruct cameras and sparse points from the working images.

    Raises:
        R2R2RError: when no model could be built or fewer than half the images registered.
    """
    work.mkdir(parents=True, exist_ok=True)
    db_path = work / "database.db"
    db_path.unlink(missing_ok=True)
    n = len(scan.names)
    nfeat = features_for(n)
    extract = pycolmap.FeatureExtractionOptions()
    extract.num_threads = -1
    extract.max_image_size = max(scan.width, scan.height)
    extract.sift.max_num_features = nfeat
    # Low-contrast detections still match well; they double the features on smooth surfaces.
    extract.sift.peak_threshold = 0.002
    # Upsampling (octave -1) quadruples extraction time; large images have the detail already.
    if max(scan.width, scan.height) > 800:
        extract.sift.first_octave = 0
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "SIMPLE_RADIAL"
    if scan.focal_px is not None:
        reader.camera_params = f"{scan.focal_px},{scan.width / 2},{scan.height / 2},0"
    pycolmap.extract_features(
        db_path,
        scan.folder,
        image_names=list(scan.names),
        camera_mode=pycolmap.CameraMode.SINGLE,
        reader_options=reader,
        extraction_options=extract,
        device=pycolmap.Device.cpu,
    )
    if cancel is not None and cancel.is_set():
        raise R2R2RError("reconstruction cancelled")
    match = pycolmap.FeatureMatchingOptions()
    match.num_threads = -1
    # Seeded RANSAC: less run-to-run variation (multi-threaded bundle adjustment still varies).
    pycolmap.set_random_seed(0)
    verify = pycolmap.TwoViewGeometryOptions()
    verify.ransac.random_seed = 0
    if n <= EXHAUSTIVE_MAX:
        pycolmap.match_exhaustive(
            db_path, matching_options=match, verification_options=verify, device=pycolmap.Device.cpu
        )
    else:
        # Sequential pairs alone split a video's model; retrieval pairs close the loops.
        order = {name: k for k, name in enumerate(scan.names)}
        with pycolmap.Database.open(db_path) as db:
            images = {im.image_id: im.name for im in db.read_all_images()}
            ids = sorted(images, key=lambda i: order[images[i]])
            pairs = _retrieval_pairs(db, ids, successors=10 if scan.video else 5)
        pair_file = work / "pairs.txt"
        pair_file.write_text("".join(f"{images[ids[a]]} {images[ids[b]]}\n" for a, b in pairs))
        imported = pycolmap.ImportedPairingOptions()
        imported.match_list_path = str(pair_file)
        pycolmap.match_image_pairs(
            db_path,
            matching_options=match,
            pairing_options=imported,
            verification_options=verify,
            device=pycolmap.Device.cpu,
        )
    if cancel is not None and cancel.is_set():
        raise R2R2RError("reconstruction cancelled")

    options = pycolmap.IncrementalPipelineOptions()
    options.num_threads = -1
    options.random_seed = 0
    options.min_model_size = 3
    options.mapper.abs_pose_min_num_inliers = 15
    options.mapper.abs_pose_min_inlier_ratio = 0.1
    if scan.focal_px is not None:
        options.ba_refine_focal_length = True
    out = work / "sparse"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    models = pycolmap.incremental_mapping(db_path, scan.folder, out, options)
    if not models:
        raise R2R2RError(
            "structure from motion found no two photos that overlap enough; "
            "take photos with more overlap (about 15 degrees apart) around textured objects"
        )
    rec = max(models.values(), key=lambda r: r.num_reg_images())
    by_name = {im.name: im for im in rec.images.values() if im.has_pose}
    T = np.full((n, 4, 4), np.nan)
    for i, name in enumerate(scan.names):
        if name in by_name:
            T[i] = np.eye(4)
            T[i, :3] = by_name[name].cam_from_world().matrix()
    flipped = mirrored_runs(T)
    mirrored = tuple(scan.names[i] for i in flipped)
    left_out = {by_name.pop(name).image_id for name in mirrored}
    T[flipped] = np.nan
    missing = [name for name in scan.names if name not in by_name]
    if len(by_name) < n / 2:
        shown = ", ".join(missing[:6]) + (
            f" and {len(missing) - 6} more" if len(missing) > 6 else ""
        )
        raise R2R2RError(
            f"only {len(by_name)} of {n} scan images could be registered (missing {shown}); "
            "retake the scan with more overlap between neighbouring photos"
        )

    K = np.full((n, 3, 3), np.nan)
    k1 = np.zeros(n)
    for i, name in enumerate(scan.names):
        im = by_name.get(name)
        if im is None:
            continue
        cam = rec.cameras[im.camera_id]
        K[i] = cam.calibration_matrix()
        K[i, :2, 2] -= 0.5  # COLMAP puts pixel centres at +0.5, OpenCV (cv2.remap) at 0
        k1[i] = float(cam.params[3]) if len(cam.params) > 3 else 0.0

    with pycolmap.Database.open(db_path) as db:
        desc_of = {
            im.image_id: np.asarray(db.read_descriptors(im.image_id).data)
            for im in by_name.values()
        }
    # A point needs two photos that are kept: the left-out ones triangulated in the wrong place.
    ids = [
        pid
        for pid, p in rec.points3D.items()
        if sum(el.image_id not in left_out for el in p.track.elements) >= 2
    ]
    xyz = np.zeros((len(ids), 3))
    rgb = np.zeros((len(ids), 3), np.uint8)
    desc = np.zeros((len(ids), 128), np.float64)
    length = np.zeros(len(ids), np.int64)
    for j, pid in enumerate(ids):
        p = rec.points3D[pid]
        xyz[j] = p.xyz
        rgb[j] = p.color
        for el in p.track.elements:
            if el.image_id in left_out:
                continue
            desc[j] += desc_of[el.image_id][el.point2D_idx]
            length[j] += 1
    desc /= np.maximum(length, 1)[:, None]
    return SfmResult(
        names=scan.names,
        registered=np.array([name in by_name for name in scan.names]),
        K=K,
        dist_k1=k1,
        T_cam_sfm=T,
        xyz=xyz,
        rgb=rgb,
        descriptors=np.clip(np.round(desc), 0, 255).astype(np.uint8),
        track_length=length,
        mean_reprojection_px=float(rec.compute_mean_reprojection_error()),
        models=len(models),
        features_per_image=nfeat,
        mirrored=mirrored,
    )
