"""Dense object surface on the CPU: rectified-pair stereo fused in a TSDF volume.

Each registered photo is paired with the neighbour whose optical axis is
closest to ``PAIR_ANGLE_DEG`` away; the pair is undistorted and rectified
(OpenCV ``stereoRectify``) at most ``STEREO_PX`` wide, matched with
semi-global block matching, and its depth (only inside the object's box) is
fused into an Open3D scalable TSDF volume with colour. Marching cubes gives a
coloured, watertight-ish surface of the objects; the table slice and small
floaters are removed.
"""

# open3d, cv2 and fast-simplification stubs reject valid numpy arguments.
# pyright: reportCallIssue=false, reportArgumentType=false, reportReturnType=false, reportAssignmentType=false, reportGeneralTypeIssues=false

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
import open3d as o3d

from ..errors import R2R2RError

F64 = npt.NDArray[np.float64]
PAIR_ANGLE_DEG = 12.0
STEREO_PX = 800
VOXELS_PER_SIDE = 160
MIN_SUPPORT = 2
EDGE_PX = 0
TABLE_SLICE_M = 0.006
MIN_COMPONENT = 0.05


@dataclass(frozen=True)
class DenseResult:
    """The fused object surface in the world frame (metres).

    Attributes:
        mesh: Triangle mesh with vertex colours and normals (table slice removed).
        voxel: TSDF voxel size in metres.
        pairs: Stereo pairs fused.
    """

    mesh: o3d.geometry.TriangleMesh
    voxel: float
    pairs: int


def choose_pairs(T_cam_world: F64, partners: int = 2) -> list[tuple[int, int]]:
    """For each camera, its ``partners`` partners: those whose axes are nearest ``PAIR_ANGLE_DEG`` away (4 to 30)."""
    fwd = T_cam_world[:, 2, :3]
    cos = np.clip(fwd @ fwd.T, -1.0, 1.0)
    ang = np.degrees(np.arccos(cos))
    pairs = []
    for i in range(len(fwd)):
        cost = np.abs(ang[i] - PAIR_ANGLE_DEG)
        cost[(ang[i] < 4.0) | (ang[i] > 30.0)] = np.inf
        cost[i] = np.inf
        for j in np.argsort(cost)[:partners]:
            if np.isfinite(cost[j]) and (int(j), i) not in pairs:
                pairs.append((i, int(j)))
    return pairs


def _corners(lo: F64, hi: F64) -> F64:
    return np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )


def _stereo_depth(
    left: npt.NDArray[np.uint8],
    right: npt.NDArray[np.uint8],
    K: tuple[F64, F64],
    k1: tuple[float, float],
    T_l_w: F64,
    T_r_w: F64,
    box: tuple[F64, F64],
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8], F64, F64] | None:
    """Depth of the rectified left view (metres, 0 = none), its colour, intrinsics, extrinsics."""
    h, w = left.shape[:2]
    s = min(1.0, STEREO_PX / max(w, h))
    size = (round(w * s), round(h * s))
    T_r_l = T_r_w @ np.linalg.inv(T_l_w)
    D1 = np.array([k1[0], 0, 0, 0], np.float64)
    D2 = np.array([k1[1], 0, 0, 0], np.float64)
    R1, R2, P1, P2, _, _, _ = cv2.stereoRectify(
        K[0],
        D1,
        K[1],
        D2,
        (w, h),
        T_r_l[:3, :3].copy(),
        T_r_l[:3, 3].reshape(3, 1).copy(),
        alpha=1,
        newImageSize=size,
    )
    # A pair whose epipole is near the image warps badly; its zoom gives it away.
    if not 0.4 < P1[0, 0] / (K[0][0, 0] * s) < 2.5:
        return None
    vertical = abs(P2[1, 3]) > abs(P2[0, 3])
    axis = 1 if vertical else 0
    if P2[axis, 3] >= 0:
        return None
    f = float(P1[0, 0])
    baseline = -float(P2[axis, 3]) / float(P2[0, 0])
    T_rect_w = np.eye(4)
    T_rect_w[:3, :3] = R1
    T_rect_w = T_rect_w @ T_l_w
    corners = _corners(*box) @ T_rect_w[:3, :3].T + T_rect_w[:3, 3]
    z = corners[:, 2]
    if np.all(z <= 0):
        return None
    zmin, zmax = max(float(z[z > 0].min()), 1e-3), float(z.max())
    dmin, dmax = f * baseline / zmax, f * baseline / zmin
    mind = max(0, int(np.floor(dmin)) - 2)
    span = size[axis] // 2 - mind
    num = min(256, int(np.ceil((dmax - mind + 4) / 16.0)) * 16, span // 16 * 16)
    if num < 16:
        return None
    maps = [
        cv2.initUndistortRectifyMap(K[i], d, R, P, size, cv2.CV_32FC1)
        for i, d, R, P in ((0, D1, R1, P1), (1, D2, R2, P2))
    ]
    L = cv2.remap(left, *maps[0], cv2.INTER_LINEAR)
    Rr = cv2.remap(right, *maps[1], cv2.INTER_LINEAR)
    block = 5
    sgbm = cv2.StereoSGBM_create(
        minDisparity=mind,
        numDisparities=num,
        blockSize=block,
        P1=8 * 3 * block**2,
        P2=32 * 3 * block**2,
        disp12MaxDiff=1,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )
    gl = cv2.cvtColor(L, cv2.COLOR_BGR2GRAY)
    gr = cv2.cvtColor(Rr, cv2.COLOR_BGR2GRAY)
    if vertical:  # a vertical pair is a horizontal one in transposed images
        gl, gr = np.ascontiguousarray(gl.T), np.ascontiguousarray(gr.T)
    disp = sgbm.compute(gl, gr).astype(np.float32) / 16.0
    if vertical:
        disp = np.ascontiguousarray(disp.T)
    valid = disp > mind
    depth = np.zeros(disp.shape, np.float32)
    depth[valid] = f * baseline / disp[valid]
    # Block matching fattens foreground edges: drop depth near jumps and holes (off when EDGE_PX is 0).
    kernel = np.ones((2 * EDGE_PX + 1, 2 * EDGE_PX + 1), np.uint8)
    far = cv2.dilate(depth, kernel)
    near = cv2.erode(np.where(valid, depth, np.float32(1e6)), kernel)
    if EDGE_PX:
        valid &= (far - near < 0.03 * depth) & (cv2.erode(valid.astype(np.uint8), kernel) > 0)
        depth[~valid] = 0.0
    # Keep only depth inside the object's box.
    v, u = np.nonzero(valid)
    Z = depth[v, u].astype(np.float64)
    Xr = np.c_[(u - P1[0, 2]) / f * Z, (v - P1[1, 2]) / P1[1, 1] * Z, Z]
    Rw = T_rect_w[:3, :3].T
    Xw = (Xr - T_rect_w[:3, 3]) @ Rw.T
    inside = np.all((Xw >= box[0]) & (Xw <= box[1]), axis=1)
    depth[v[~inside], u[~inside]] = 0.0
    Kr = np.array([[f, 0, P1[0, 2]], [0, P1[1, 1], P1[1, 2]], [0, 0, 1.0]])
    return depth, cv2.cvtColor(L, cv2.COLOR_BGR2RGB), Kr, T_rect_w


def depth_support(
    xyz: F64, views: list[tuple[npt.NDArray[np.float32], F64, F64]], tol: float
) -> npt.NDArray[np.int64]:
    """How many depth maps see each ``(N, 3)`` world point on their surface (within ``tol`` metres)."""
    count = np.zeros(len(xyz), np.int64)
    for depth, K, T in views:
        p = xyz @ T[:3, :3].T + T[:3, 3]
        z = p[:, 2]
        ok = z > 1e-6
        u = np.round(p[:, 0] / np.where(ok, z, 1) * K[0, 0] + K[0, 2]).astype(np.int64)
        w = np.round(p[:, 1] / np.where(ok, z, 1) * K[1, 1] + K[1, 2]).astype(np.int64)
        ok &= (u >= 0) & (u < depth.shape[1]) & (w >= 0) & (w < depth.shape[0])
        d = np.zeros(len(xyz))
        d[ok] = depth[w[ok], u[ok]]
        count += (ok & (d > 0) & (np.abs(d - z) < tol)).astype(np.int64)
    return count


def fuse(
    folder: Path,
    names: list[str],
    K: F64,
    k1: F64,
    T_cam_world: F64,
    box: tuple[F64, F64],
    *,
    cancel: threading.Event | None = None,
) -> DenseResult:
    """Stereo depth of every camera's best pair, fused in a TSDF inside ``box`` (world, metres).

    Args:
        folder: Working images.
        names: ``(I,)`` registered image names.
        K: ``(I, 3, 3)`` intrinsics (working pixels).
        k1: ``(I,)`` radial distortion.
        T_cam_world: ``(I, 4, 4)`` world-to-camera (OpenCV), metric.
        box: ``(lo, hi)`` world-axis box around the objects.

    Raises:
        R2R2RError: when no pair gives depth (step: dense).
    """
    lo, hi = np.asarray(box[0], np.float64), np.asarray(box[1], np.float64)
    length = float(np.max(hi - lo))
    voxel = length / VOXELS_PER_SIDE
    # open3d 0.20's ScalableTSDFVolume extracts nothing here; the uniform volume works.
    volume = o3d.pipelines.integration.UniformTSDFVolume(
        length=length,
        resolution=VOXELS_PER_SIDE,
        sdf_trunc=4 * voxel,
        color_type=o3d.pipelines.integration.TSDFVolumeColorType.RGB8,
        origin=lo.reshape(3, 1),
    )
    cache: dict[int, npt.NDArray[np.uint8]] = {}

    def image(i: int) -> npt.NDArray[np.uint8]:
        if i not in cache:
            im = cv2.imread(str(folder / names[i]), cv2.IMREAD_COLOR)
            cache[i] = np.asarray(im, np.uint8)
        return cache[i]

    fused = 0
    views: list[tuple[npt.NDArray[np.float32], F64, F64]] = []
    for i, j in choose_pairs(T_cam_world):
        if cancel is not None and cancel.is_set():
            raise R2R2RError("reconstruction cancelled")
        got = _stereo_depth(
            image(i),
            image(j),
            (K[i], K[j]),
            (float(k1[i]), float(k1[j])),
            T_cam_world[i],
            T_cam_world[j],
            (lo, hi),
        )
        if got is None:
            got = _stereo_depth(
                image(j),
                image(i),
                (K[j], K[i]),
                (float(k1[j]), float(k1[i])),
                T_cam_world[j],
                T_cam_world[i],
                (lo, hi),
            )
        if got is None:
            continue
        depth, colour, Kr, T_rect_w = got
        if not np.any(depth > 0):
            continue
        hgt, wid = depth.shape
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(np.ascontiguousarray(colour)),
            o3d.geometry.Image(depth),
            depth_scale=1.0,
            depth_trunc=float(np.linalg.norm(hi - lo)) * 4 + float(np.linalg.norm(T_rect_w[:3, 3])),
            convert_rgb_to_intensity=False,
        )
        intr = o3d.camera.PinholeCameraIntrinsic(wid, hgt, Kr[0, 0], Kr[1, 1], Kr[0, 2], Kr[1, 2])
        volume.integrate(rgbd, intr, T_rect_w)
        views.append((depth, Kr, T_rect_w))
        fused += 1
    if fused == 0:
        raise R2R2RError(
            "no stereo pair gave depth (step: dense); take photos closer together around the objects"
        )
    mesh = volume.extract_triangle_mesh()
    v = np.asarray(mesh.vertices)
    if len(v) == 0:
        raise R2R2RError("the fused surface is empty (step: dense); scan closer to the objects")
    support = depth_support(v, views, 3 * voxel)
    keep_v = (
        np.all((v >= lo) & (v <= hi), axis=1)
        & (v[:, 2] > max(1.5 * voxel, TABLE_SLICE_M))
        & (support >= min(MIN_SUPPORT, fused))
    )
    tri = np.asarray(mesh.triangles)
    mesh.remove_triangles_by_mask(~np.all(keep_v[tri], axis=1))
    mesh.remove_unreferenced_vertices()
    labels, counts, _ = mesh.cluster_connected_triangles()
    labels = np.asarray(labels)
    counts = np.asarray(counts)
    if len(counts):
        small = counts < max(50, MIN_COMPONENT * counts.max())
        mesh.remove_triangles_by_mask(small[labels])
        mesh.remove_unreferenced_vertices()
    mesh.compute_vertex_normals()
    return DenseResult(mesh, voxel, fused)
