"""Bird's-eye raster of a road network's surface, painted once and sampled by the renderer.

Raster pixel (row i, column j) covers the world point ``x = x0 + (j + 0.5) res``,
``y = y0 + (i + 0.5) res`` (north is down the rows). Paint order: terrain, road surfaces,
sidewalks, zebra crossings (asphalt with stripes), dashed lane markings, stop lines.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from raist.sim.scene import RoadGeometry


@dataclass
class RasterConfig:
    """Resolution and paint of the road raster."""

    resolution: float = 0.15  # raster cell size [m/px]
    max_size: int = 4096  # largest raster side [px]; the cell grows to fit larger networks
    margin: float = 2.0  # terrain painted around the network bounds [m] (terrain beyond, too)
    terrain: tuple[int, int, int] = (112, 128, 92)  # RGB off the road (grass, verges)
    asphalt: tuple[int, int, int] = (78, 78, 82)  # RGB of driving surfaces
    sidewalk: tuple[int, int, int] = (168, 164, 156)  # RGB of pedestrian surfaces
    paint: tuple[int, int, int] = (235, 235, 230)  # RGB of markings
    texture: float = 7.0  # amplitude of the surface grain [RGB levels]
    marking_width: float = 0.15  # lane-marking line width [m]
    dash_length: float = 3.0  # painted dash of a lane marking [m]; 0 = solid lines
    dash_gap: float = 3.0  # gap between dashes [m]
    stop_line_width: float = 0.4  # [m]
    stripe_width: float = 0.5  # zebra stripe and gap width [m]
    stripe_inset: float = 0.3  # unpainted border of a zebra crossing [m]


class RoadRaster:
    """The painted raster of one network.

    Args:
        road: network geometry (world frame [m]).
        config: resolution and paint.
        rng: seeds the surface grain.
    """

    def __init__(self, road: RoadGeometry, config: RasterConfig, rng: np.random.Generator):
        self.config = cfg = config
        xmin, ymin, xmax, ymax = _bounds(road)
        xmin, ymin, xmax, ymax = xmin - cfg.margin, ymin - cfg.margin, xmax + cfg.margin, \
            ymax + cfg.margin
        extent = max(xmax - xmin, ymax - ymin)
        self.res = max(cfg.resolution, extent / cfg.max_size)
        self.x0, self.y0 = xmin, ymin
        w = max(1, int(math.ceil((xmax - xmin) / self.res)))
        h = max(1, int(math.ceil((ymax - ymin) / self.res)))
        # painted as RGBA (4 bytes a pixel: the renderer samples one uint32 each); every
        # colour has alpha 255, so the alpha plane stays 255 and the RGB planes are what a
        # 3-channel painting would give
        img = np.empty((h, w, 4), np.uint8)
        cv2.rectangle(img, (0, 0), (w, h), _rgba(cfg.terrain), -1)  # 10x faster than img[:] =
        for poly in road.roads:
            cv2.fillPoly(img, [self._px(poly)], _rgba(cfg.asphalt), lineType=cv2.LINE_AA, shift=4)
        for poly in road.sidewalks:
            cv2.fillPoly(img, [self._px(poly)], _rgba(cfg.sidewalk), lineType=cv2.LINE_AA,
                         shift=4)
        for poly in road.crossings:
            self._zebra(img, np.asarray(poly, np.float64))
        lw = max(1, round(cfg.marking_width / self.res))
        dashes: list[np.ndarray] = []
        for line in road.lane_markings:
            parts = _dashes(np.asarray(line, np.float64), cfg.dash_length, cfg.dash_gap)
            dashes.extend(self._px(parts.reshape(-1, 2)).reshape(parts.shape))
        if dashes:
            cv2.polylines(img, dashes, False, _rgba(cfg.paint), lw, cv2.LINE_AA, shift=4)
        sw = max(1, round(cfg.stop_line_width / self.res))
        for line in road.stop_lines:
            cv2.polylines(img, [self._px(line)], False, _rgba(cfg.paint), sw, cv2.LINE_AA,
                          shift=4)
        if cfg.texture > 0:  # grain: a tiled noise patch, added with saturation
            noise = rng.normal(0.0, cfg.texture / 2.0, size=(256, 256, 1))
            noise = np.concatenate([np.repeat(np.round(noise), 3, axis=2),
                                    np.zeros((256, 256, 1))], axis=2)  # alpha untouched
            for sign, op in ((1.0, cv2.add), (-1.0, cv2.subtract)):
                part = np.clip(sign * noise, 0, 255).astype(np.uint8)
                band = np.tile(part, (1, math.ceil(w / 256), 1))[:, :w]  # one row of patches
                for i in range(0, h, 256):  # band by band, in place (rows are contiguous)
                    rows = img[i:i + 256]
                    op(rows, band[:rows.shape[0]], dst=rows)
        self.image = img
        self._border = (*(float(v) for v in cfg.terrain), 255.0)

    def _px(self, pts: np.ndarray) -> np.ndarray:
        """World (x, y) [P, 2] -> raster points x16 (for ``shift=4``) int32 [P, 2]."""
        p = np.asarray(pts, np.float64)
        if p.ndim != 2 or p.shape[1] != 2:
            raise ValueError(f"road geometry polygons must have shape [P, 2], got {p.shape}")
        q = (p - (self.x0, self.y0)) / self.res - 0.5
        return np.round(q * 16.0).astype(np.int32)

    def _zebra(self, img: np.ndarray, poly: np.ndarray) -> None:
        """Asphalt crossing with stripes parallel to its short side, repeated along the long one."""
        cfg = self.config
        cv2.fillPoly(img, [self._px(poly)], _rgba(cfg.asphalt), lineType=cv2.LINE_AA, shift=4)
        (cx, cy), (a, b), ang = cv2.minAreaRect(poly.astype(np.float32))
        t = math.radians(ang)
        e1 = np.array([math.cos(t), math.sin(t)])  # rect side of length a
        e2 = np.array([-math.sin(t), math.cos(t)])  # rect side of length b
        if b > a:
            a, b, e1, e2 = b, a, e2, e1
        centre = np.array([cx, cy])
        half_short = max(b / 2.0 - cfg.stripe_inset, 0.0)
        usable = max(a - 2.0 * cfg.stripe_inset, 0.0)
        n = int(usable // (2.0 * cfg.stripe_width)) + 1
        start = -a / 2.0 + cfg.stripe_inset + (usable - (2 * n - 1) * cfg.stripe_width) / 2.0
        s0 = start + 2 * cfg.stripe_width * np.arange(n)[:, None]  # [n, 1] stripe starts
        a0, a1 = centre + e1 * s0, centre + e1 * (s0 + cfg.stripe_width)  # [n, 2]
        quads = np.stack([a0 - e2 * half_short, a1 - e2 * half_short,
                          a1 + e2 * half_short, a0 + e2 * half_short], axis=1)  # [n, 4, 2]
        pts = self._px(quads.reshape(-1, 2)).reshape(n, 4, 2)
        cv2.fillPoly(img, list(pts), _rgba(cfg.paint), lineType=cv2.LINE_AA, shift=4)  # disjoint

    def sample(self, wx: np.ndarray, wy: np.ndarray) -> np.ndarray:
        """Colours at world points (bilinear; terrain outside the raster), RGBA with alpha 255.

        Shape:
            wx, wy float32 [H, W] -> uint8 [H, W, 4].
        """
        inv = 1.0 / self.res
        mx = (wx - np.float32(self.x0)) * np.float32(inv) - np.float32(0.5)
        my = (wy - np.float32(self.y0)) * np.float32(inv) - np.float32(0.5)
        return cv2.remap(self.image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=self._border)


def _rgba(rgb: tuple[int, int, int]) -> tuple[int, int, int, int]:
    """An opaque paint colour."""
    return (*rgb, 255)


def _bounds(road: RoadGeometry) -> tuple[float, float, float, float]:
    """The declared bounds, or those of the geometry when the declared ones are empty."""
    xmin, ymin, xmax, ymax = road.bounds
    if xmax > xmin and ymax > ymin:
        return xmin, ymin, xmax, ymax
    pts = [np.asarray(p, np.float64).reshape(-1, 2) for p in
           (*road.roads, *road.sidewalks, *road.crossings, *road.lane_markings, *road.stop_lines)]
    if not pts:
        return -1.0, -1.0, 1.0, 1.0
    allp = np.concatenate(pts)
    return float(allp[:, 0].min()), float(allp[:, 1].min()), float(allp[:, 0].max()), \
        float(allp[:, 1].max())


def _dashes(line: np.ndarray, dash: float, gap: float) -> np.ndarray:
    """Straight painted dashes of a polyline.

    Shape:
        line [P, 2] -> [D, 2, 2] dashes (the line itself, [1, P, 2], when ``dash`` <= 0).
    """
    if dash <= 0 or line.shape[0] < 2:
        return line[None]
    seg = np.diff(line, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
    starts = np.arange(0.0, cum[-1], dash + gap)
    ends = np.minimum(starts + dash, cum[-1])
    s = np.stack([starts, ends], axis=1)  # [D, 2]
    return np.stack([np.interp(s, cum, line[:, 0]), np.interp(s, cum, line[:, 1])], axis=2)
