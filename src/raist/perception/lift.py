"""Lifting 2-D boxes to 3-D camera coordinates (paper Eq. 1).

``[x y z]^T = delta K^-1 [u v 1]^T``, with ``(u, v)`` the box centre, ``delta`` the depth there
along the optical axis and K the intrinsics. The camera frame is x right, y down, z forward, so
``z == delta``. ``delta`` is the median depth over the central window of the box (a robust
statistic: the box centre may fall on background or a window).
"""

from __future__ import annotations

import numpy as np


def box_centres(boxes: np.ndarray) -> np.ndarray:
    """Centres (u, v) of x1, y1, x2, y2 boxes.

    **Shape**: [..., 4] -> [..., 2].
    """
    b = np.asarray(boxes, np.float64)
    return np.stack([(b[..., 0] + b[..., 2]) / 2.0, (b[..., 1] + b[..., 3]) / 2.0], axis=-1)


def box_depth(depth: np.ndarray, boxes: np.ndarray, window: float = 0.5) -> np.ndarray:
    """Median of the valid (finite, > 0) depth over the central ``window`` of each box.

    The window keeps the middle ``window`` fraction of the box width and height (at least the
    pixel holding the centre). Boxes with no valid pixel get NaN.

    **Shape**: ``depth`` [H, W], ``boxes`` [M, 4] -> [M].
    """
    if not 0.0 < window <= 1.0:
        raise ValueError(f"depth window must be in (0, 1], got {window}")
    H, W = depth.shape
    out = np.full(len(boxes), np.nan, np.float64)
    for m, (x1, y1, x2, y2) in enumerate(np.asarray(boxes, np.float64)):
        cu, cv = (x1 + x2) / 2.0, (y1 + y2) / 2.0
        hw, hh = (x2 - x1) * window / 2.0, (y2 - y1) * window / 2.0
        c0 = int(np.clip(np.floor(cu - hw), 0, W - 1))
        c1 = int(np.clip(np.ceil(cu + hw), c0 + 1, W))
        r0 = int(np.clip(np.floor(cv - hh), 0, H - 1))
        r1 = int(np.clip(np.ceil(cv + hh), r0 + 1, H))
        patch = depth[r0:r1, c0:c1]
        valid = patch[np.isfinite(patch) & (patch > 0)]
        if valid.size:
            out[m] = float(np.median(valid))
    return out


def back_project(uv: np.ndarray, delta: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Eq. 1: points ``delta * K^-1 [u, v, 1]^T`` in the camera frame.

    **Shape**: ``uv`` [..., 2], ``delta`` [...], ``K`` [3, 3] -> [..., 3].
    """
    uv = np.asarray(uv, np.float64)
    ones = np.ones(uv.shape[:-1] + (1,))
    rays = np.concatenate([uv, ones], axis=-1) @ np.linalg.inv(np.asarray(K, np.float64)).T
    return rays * np.asarray(delta, np.float64)[..., None]


def project(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pinhole projection of camera-frame points to pixels (the inverse of ``back_project``).

    **Shape**: [..., 3] -> [..., 2].
    """
    p = np.asarray(points, np.float64) @ np.asarray(K, np.float64).T
    return p[..., :2] / p[..., 2:3]


def lift_tracks(boxes: np.ndarray, present: np.ndarray, depth: np.ndarray, K: np.ndarray,
                window: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """3-D positions of tracked boxes from per-frame depth maps.

    Returns ``(position, valid)``: positions in the depth's units (0 where not present or no
    valid depth) and a mask of the entries that received a depth.

    **Shape**: ``boxes`` [N, T, 4], ``present`` [N, T], ``depth`` [T, H, W], ``K`` [3, 3]
    -> ``position`` float32 [N, T, 3], ``valid`` bool [N, T].
    """
    N, T = present.shape
    position = np.zeros((N, T, 3), np.float32)
    valid = np.zeros((N, T), bool)
    for t in range(T):
        rows = np.flatnonzero(present[:, t])
        if rows.size == 0:
            continue
        delta = box_depth(depth[t], boxes[rows, t], window)
        ok = np.isfinite(delta)
        pts = back_project(box_centres(boxes[rows[ok], t]), delta[ok], K)
        position[rows[ok], t] = pts.astype(np.float32)
        valid[rows[ok], t] = True
    return position, valid
