"""The ego camera: a level pinhole on the ego vehicle, and the projection of 3-D agent boxes.

Frames (all lengths in metres):

- world: x east, y north, z up (see ``raist.sim.scene``);
- camera: x right, y down, z forward (along the ego heading), origin at the optical centre,
  ``CAMERA_HEIGHT`` above the road and ``CAMERA_FORWARD`` ahead of the ego footprint centre.

Pixel convention: a camera point (x, y, z) lands on ``u = fx x / z + cx``, ``v = fy y / z + cy``;
pixel (column j, row i) has its centre at (u, v) = (j, i), which is the convention of OpenCV's
drawing functions used by the renderer. Boxes are ``x1, y1, x2, y2`` clipped to
``[0, width] x [0, height]``.
"""

from __future__ import annotations

import math

import numpy as np

from raist.sim.scene import CAMERA_FORWARD, CAMERA_HEIGHT, AgentState, EgoState

#: Default near-plane distance [m]: geometry closer than this to the camera is clipped away.
NEAR_PLANE = 0.3

#: Box corner order of ``agent_corners``: footprint corners (front-left, front-right, rear-right,
#: rear-left) on the road, then the same four at the roof.
#: The 12 edges of the box as pairs of corner indices.
BOX_EDGES: tuple[tuple[int, int], ...] = (
    (0, 1), (1, 2), (2, 3), (3, 0),
    (4, 5), (5, 6), (6, 7), (7, 4),
    (0, 4), (1, 5), (2, 6), (3, 7),
)  # fmt: skip

#: The 6 faces of the box as corner-index quads, ordered counter-clockwise seen from outside:
#: front, right, rear, left, roof, bottom.
BOX_FACES: tuple[tuple[int, int, int, int], ...] = (
    (0, 1, 5, 4),
    (1, 2, 6, 5),
    (2, 3, 7, 6),
    (3, 0, 4, 7),
    (4, 5, 6, 7),
    (3, 2, 1, 0),
)


def default_intrinsics(width: int = 356, height: int = 200, hfov_deg: float = 90.0) -> np.ndarray:
    """Pinhole camera matrix K with square pixels and the principal point at the image centre.

    Args:
        width: image width [px].
        height: image height [px].
        hfov_deg: horizontal field of view [deg], in (0, 180).

    Returns:
        float32 [3, 3]; 356 x 200 at 90 deg gives fx = fy = 178, cx = 178, cy = 100.

    Raises:
        ValueError: for a non-positive size or a field of view outside (0, 180).
    """
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got width={width}, height={height}")
    if not 0.0 < hfov_deg < 180.0:
        raise ValueError(f"hfov_deg must be in (0, 180) degrees, got {hfov_deg}")
    f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return np.array(
        [[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]], dtype=np.float32
    )


def camera_pose(ego: EgoState) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera rotation and the camera centre for an ego pose.

    Returns:
        ``(R, c)``: float64 [3, 3] rows = camera x (right), y (down), z (forward) axes in world
        coordinates, and float64 [3] the optical centre in the world frame, so that
        ``p_cam = R @ (p_world - c)``.
    """
    ch, sh = math.cos(ego.heading), math.sin(ego.heading)
    R = np.array([[sh, -ch, 0.0], [0.0, 0.0, -1.0], [ch, sh, 0.0]])
    c = np.array([ego.x + CAMERA_FORWARD * ch, ego.y + CAMERA_FORWARD * sh, CAMERA_HEIGHT])
    return R, c


def world_to_camera(points: np.ndarray, ego: EgoState) -> np.ndarray:
    """Transform world points into the ego camera frame.

    Args:
        points: world (x, y, z) [m].
        ego: the ego pose the camera is mounted on.

    Returns:
        Camera (x right, y down, z forward) [m], float64.

    Shape:
        points [M, 3] -> [M, 3].
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape [M, 3], got {pts.shape}")
    R, c = camera_pose(ego)
    return (pts - c) @ R.T


def project(points_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pinhole projection of camera-frame points to pixels.

    Only meaningful for points with z > 0; points with z <= 0 give non-finite or mirrored
    values (clip them first, e.g. with ``project_box``).

    Shape:
        points_cam [M, 3], K [3, 3] -> [M, 2] (u, v) [px].
    """
    pts = np.asarray(points_cam, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points_cam must have shape [M, 3], got {pts.shape}")
    Kd = np.asarray(K, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_z = 1.0 / pts[:, 2]
    u = Kd[0, 0] * pts[:, 0] * inv_z + Kd[0, 1] * pts[:, 1] * inv_z + Kd[0, 2]
    v = Kd[1, 1] * pts[:, 1] * inv_z + Kd[1, 2]
    return np.stack([u, v], axis=1)


def box_corners(
    x: float, y: float, heading: float, length: float, width: float, height: float
) -> np.ndarray:
    """World corners [8, 3] of an upright box standing on the road (order: see ``BOX_FACES``)."""
    ch, sh = math.cos(heading), math.sin(heading)
    hl, hw = length / 2.0, width / 2.0
    local = np.array([[hl, hw], [hl, -hw], [-hl, -hw], [-hl, hw]])  # front-left first, CW
    xy = np.empty((4, 2))
    xy[:, 0] = x + local[:, 0] * ch - local[:, 1] * sh
    xy[:, 1] = y + local[:, 0] * sh + local[:, 1] * ch
    out = np.zeros((8, 3))
    out[:4, :2] = xy
    out[4:, :2] = xy
    out[4:, 2] = height
    return out


def agent_corners(agent: AgentState) -> np.ndarray:
    """World corners of the agent's 3-D box (footprint centre, heading, length, width, height).

    Returns:
        float64 [8, 3]: footprint front-left, front-right, rear-right, rear-left at z = 0, then
        the same four at z = height.
    """
    return box_corners(agent.x, agent.y, agent.heading, agent.length, agent.width, agent.height)


def clip_polygon_near(poly_cam: np.ndarray, near: float = NEAR_PLANE) -> np.ndarray:
    """Clip a planar polygon (camera frame) against the plane z = near (Sutherland-Hodgman).

    Shape:
        poly_cam [P, 3] -> [Q, 3] (Q = 0 when the polygon lies wholly before the plane).
    """
    inside = poly_cam[:, 2] >= near
    if inside.all():
        return poly_cam
    if not inside.any():
        return poly_cam[:0]
    out: list[np.ndarray] = []
    n = poly_cam.shape[0]
    for i in range(n):
        a, b = poly_cam[i], poly_cam[(i + 1) % n]
        ina, inb = inside[i], inside[(i + 1) % n]
        if ina:
            out.append(a)
        if ina != inb:
            t = (near - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out)


def clip_segments_near(corners_cam: np.ndarray, near: float = NEAR_PLANE) -> np.ndarray:
    """The points of the box edges that lie at or beyond the near plane.

    Returns the corners with z >= near plus the crossing point of every edge that pierces the
    plane: their projections bound the visible part of the box.

    Shape:
        corners_cam [8, 3] -> [Q, 3], Q in [0, 20].
    """
    z = corners_cam[:, 2]
    keep = [corners_cam[z >= near]]
    for i, j in BOX_EDGES:
        if (z[i] >= near) != (z[j] >= near):
            t = (near - z[i]) / (z[j] - z[i])
            keep.append((corners_cam[i] + t * (corners_cam[j] - corners_cam[i]))[None])
    return np.concatenate(keep, axis=0)


def project_box(
    corners_cam: np.ndarray, K: np.ndarray, width: int, height: int, near: float = NEAR_PLANE
) -> np.ndarray | None:
    """Amodal 2-D box of a 3-D box: clip the edges at the near plane, project, clip to the image.

    Args:
        corners_cam: the 8 box corners in the camera frame [m].
        K: camera matrix.
        width: image width [px].
        height: image height [px].
        near: near-plane distance [m].

    Returns:
        float32 [4] ``x1, y1, x2, y2`` inside ``[0, width] x [0, height]``, or None when no part of
        the box is in front of the near plane or its projection misses the image.

    Shape:
        corners_cam [8, 3] -> [4] or None.
    """
    pts = clip_segments_near(np.asarray(corners_cam, dtype=np.float64), near)
    if pts.shape[0] == 0:
        return None
    uv = project(pts, K)
    x1, y1 = uv.min(axis=0)
    x2, y2 = uv.max(axis=0)
    x1, x2 = max(x1, 0.0), min(x2, float(width))
    y1, y2 = max(y1, 0.0), min(y2, float(height))
    if x2 <= x1 or y2 <= y1:
        return None
    return np.array([x1, y1, x2, y2], dtype=np.float32)
