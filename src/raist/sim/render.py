"""Rendering of ego-camera frames: RGB, depth and instance maps, boxes and visibility per agent.

The road (asphalt, lane markings, sidewalks, zebra crossings, stop lines) is painted once per
network into a bird's-eye raster. Each frame maps every pixel below the horizon to its point on
the road plane (the per-pixel rays are fixed; only the ego pose changes) and samples the raster
with ``cv2.remap``; ground depth is analytic. Agents are upright 3-D boxes with per-face shading
(and class-typical bands: car windows, a pedestrian's head and legs) and traffic lights are a
pole with a three-lamp head; both are drawn far to near with ``cv2.fillConvexPoly`` into a face-id
map, from which colour, instance and per-face plane depth (1/z is affine in the pixel) follow.

Build one ``Renderer`` per network and reuse it for every clip on that network: ``render`` only
reads the ``FrameScene``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from raist.sim import raster
from raist.sim.camera import (
    NEAR_PLANE,
    camera_pose,
    clip_polygon_near,
    clip_segments_near,
    project,
)
from raist.sim.scene import CAMERA_HEIGHT, FrameScene, RoadGeometry
from raist.sim.solids import (
    CLASS_DIMENSIONS,
    POLYGONS_PER_AGENT,
    AgentGeometry,
    painter_order,
    sample_agent_color,
)

__all__ = ["CLASS_DIMENSIONS", "RenderConfig", "RenderedFrame", "Renderer", "sample_agent_color"]

_PA = POLYGONS_PER_AGENT

#: Lamp colours (lit) of a signal head, top to bottom.
_LAMPS: tuple[tuple[str, tuple[int, int, int]], ...] = (
    ("r", (255, 40, 30)),
    ("y", (255, 200, 30)),
    ("g", (40, 230, 90)),
)


@dataclass
class RenderConfig:
    """Appearance and sampling of the renderer."""

    near: float = NEAR_PLANE  # near-plane distance [m]
    sky_depth: float = 1e3  # depth written for sky pixels [m]
    sun: tuple[float, float, float] = (0.4, -0.5, 0.77)  # direction to the sun, world frame
    ambient: float = 0.45  # shade of a face turned away from the sun, in [0, 1]
    sky_top: tuple[int, int, int] = (110, 160, 225)  # RGB at the top row
    sky_horizon: tuple[int, int, int] = (200, 215, 230)  # RGB at the horizon
    light_pole_height: float = 3.2  # top of a signal pole [m]
    light_pole_width: float = 0.14  # [m]
    light_head_height: float = 1.0  # height of the three-lamp head [m]
    light_head_width: float = 0.4  # [m]
    road: raster.RasterConfig = field(default_factory=raster.RasterConfig)  # bird's-eye raster


@dataclass
class RenderedFrame:
    """One rendered frame and its per-agent labels (A = len(scene.agents)).

    Attributes:
        rgb: uint8 [H, W, 3].
        depth: float32 [H, W], z along the optical axis [m]; sky = ``RenderConfig.sky_depth``.
        instance: int32 [H, W], index into ``scene.agents`` + 1; 0 = background.
        boxes: float32 [A, 4], amodal projected box x1, y1, x2, y2 clipped to the image; zeros
            where not in view.
        in_view: bool [A], some part of the box projects into the image.
        visible_fraction: float32 [A], instance pixels of the agent / pixels of its projected 3-D
            box silhouette inside the image, in [0, 1]; 0 outside the view or fully occluded.
        position_cam: float32 [A, 3], 3-D box centre in the camera frame [m].
    """

    rgb: np.ndarray
    depth: np.ndarray
    instance: np.ndarray
    boxes: np.ndarray
    in_view: np.ndarray
    visible_fraction: np.ndarray
    position_cam: np.ndarray


class Renderer:
    """Renders ``FrameScene``s of one road network through one pinhole camera.

    Args:
        road: the static network geometry (painted once into a bird's-eye raster).
        K: float [3, 3] camera matrix (zero skew).
        width: image width [px].
        height: image height [px].
        seed: seed of the road texture.
        config: appearance; defaults to ``RenderConfig()``.
    """

    def __init__(
        self,
        road: RoadGeometry,
        K: np.ndarray,
        width: int = 356,
        height: int = 200,
        seed: int = 0,
        *,
        config: RenderConfig | None = None,
    ) -> None:
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError(f"K must be a [3, 3] camera matrix with fx, fy > 0, got {K.tolist()}")
        if width <= 0 or height <= 0:
            raise ValueError(f"image size must be positive, got width={width}, height={height}")
        self.K, self.width, self.height = K, int(width), int(height)
        self.config = config or RenderConfig()
        self._Kinv = np.linalg.inv(K)
        self._road = raster.RoadRaster(road, self.config.road, np.random.default_rng(seed))
        self._precompute_rays()
        sun = np.asarray(self.config.sun, dtype=np.float64)
        self._sun = sun / np.linalg.norm(sun)

    # ------------------------------------------------------------------ static parts

    def _precompute_rays(self) -> None:
        """Per-pixel ground rays, ground depth and the sky background."""
        H, W, K = self.height, self.width, self.K
        v = np.arange(H, dtype=np.float64)
        dy = (v - K[1, 2]) / K[1, 1]  # ray y per unit z
        rows = np.flatnonzero(dy > 1e-9)
        self._row0 = int(rows[0]) if rows.size else H  # first ground row
        u = np.arange(W, dtype=np.float64)
        vg = v[self._row0 :, None]
        dyg = (vg - K[1, 2]) / K[1, 1]
        dxg = (u[None, :] - K[0, 2] - K[0, 1] * dyg) / K[0, 0]
        t = CAMERA_HEIGHT / dyg  # depth z of the ground point [m], [Hg, 1]
        self._ground_z = np.broadcast_to(t, (H - self._row0, W)).astype(np.float32)
        self._ground_x = (dxg * t).astype(np.float32)  # camera x (right) of the ground point
        cfg = self.config
        sky = np.full((H, W, 4), 255, np.uint8)  # RGBA: pixels are written as one uint32
        w = np.clip(v / max(self._row0, 1), 0.0, 1.0)[:, None]
        top, hor = np.array(cfg.sky_top, float), np.array(cfg.sky_horizon, float)
        sky[:, :, :3] = (top[None] * (1 - w) + hor[None] * w).astype(np.uint8)[:, None, :]
        self._background = sky
        self._light_template = self._light_shapes()
        depth = np.full((H, W), cfg.sky_depth, np.float32)
        depth[self._row0 :] = np.minimum(self._ground_z, cfg.sky_depth)
        self._depth_background = depth
        self._uu = np.tile(np.arange(W, dtype=np.float32), H)
        self._vv = np.repeat(np.arange(H, dtype=np.float32), W)

    # ------------------------------------------------------------------ per frame

    def render(self, scene: FrameScene) -> RenderedFrame:
        """Render one frame.

        Shape:
            A = len(scene.agents); outputs as in ``RenderedFrame``.
        """
        H, W, cfg = self.height, self.width, self.config
        R, c = camera_pose(scene.ego)
        rgba = self._background.copy()
        if self._row0 < H:
            ch, sh = math.cos(scene.ego.heading), math.sin(scene.ego.heading)
            # ground point = c + x_cam * right + z_cam * forward; right = (sh, -ch)
            cx, cy = float(c[0]), float(c[1])
            wx = cx + self._ground_x * sh + self._ground_z * ch
            wy = cy - self._ground_x * ch + self._ground_z * sh
            rgba[self._row0 :] = self._road.sample(wx, wy)
        depth = self._depth_background.copy()

        A = len(scene.agents)
        boxes = np.zeros((A, 4), np.float32)
        in_view = np.zeros(A, bool)
        fraction = np.zeros(A, np.float32)
        position = np.zeros((A, 3), np.float32)
        fid = np.zeros((H, W), np.int32)
        draws: list[tuple[float, int]] = []  # (painter key, item): item >= 0 agent, < 0 light
        hulls: dict[int, np.ndarray] = {}
        tables: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = [
            (np.zeros((1, 3)), np.zeros(1, np.int32), np.zeros((1, 3)))
        ]  # (colour, owner, plane) per polygon id; id 0 = nothing drawn
        if A:
            geo = AgentGeometry(scene.agents, R, c, self.K, self._Kinv, self._sun, cfg.near,
                                cfg.ambient)
            position[:] = geo.centre
            pts16 = np.round(geo.uv * 16.0).astype(np.int32)  # [A, P, 4, 2]
            tables.append((geo.colour.reshape(-1, 3), np.repeat(np.arange(1, A + 1), _PA),
                           geo.plane.reshape(-1, 3)))
            lo, hi = geo.corner_uv.min(axis=1), geo.corner_uv.max(axis=1)  # [A, 2]
            for n in np.flatnonzero(~geo.front).tolist():  # boxes straddling the near plane
                pts = clip_segments_near(geo.corners[n], cfg.near)
                if pts.shape[0]:
                    uv = project(pts, self.K)
                    hulls[n] = uv
                    lo[n], hi[n] = uv.min(axis=0), uv.max(axis=0)
                else:
                    lo[n], hi[n] = 0.0, -1.0
            box = np.concatenate([np.maximum(lo, 0.0), np.minimum(hi, (W, H))], axis=1)
            ok = (box[:, 2] > box[:, 0]) & (box[:, 3] > box[:, 1])
            boxes[ok] = box[ok]
            in_view[:] = ok
            for n in np.flatnonzero(ok).tolist():
                if n not in hulls:
                    hulls[n] = geo.corner_uv[n]
                draws.append((float(geo.key[n]), n))
            for n in [n for n in hulls if not ok[n]]:
                del hulls[n]
        light_polys: dict[int, list[tuple[np.ndarray, int]]] = {}
        light_feet: dict[int, np.ndarray] = {}
        next_id = 1 + A * _PA
        for j, light in enumerate(scene.lights):
            base = (np.array([light.x, light.y, 0.0]) - c) @ R.T
            if base[2] <= cfg.near + cfg.light_head_width:
                continue
            verts, colours = self._light_template
            state = light.state.lower()[:1]
            uv = (verts + base) @ self.K[:2].T / base[2]  # [5, 8, 2], all at depth base[2]
            pts = np.round(uv * 16.0).astype(np.int32)
            light_polys[j] = [(pts[k], next_id + k) for k in range(len(verts))]
            light_feet[j] = base
            plane = np.tile([0.0, 0.0, 1.0 / base[2]], (len(verts), 1))
            tables.append((colours.get(state, colours[""]), np.zeros(len(verts), np.int32), plane))
            next_id += len(verts)
            draws.append((float(np.hypot(base[0], base[2])), -1 - j))
        draws = self._order(draws, geo.corners if A else None, boxes, light_polys,
                            light_feet)

        valid = geo.valid.tolist() if A else []
        for _, item in draws:
            if item < 0:
                for pts, pid in light_polys[-1 - item]:
                    cv2.fillConvexPoly(fid, pts, pid, lineType=cv2.LINE_8, shift=4)
                continue
            base_id = 1 + item * _PA
            for p, ok in enumerate(valid[item]):
                if not ok:
                    continue
                if geo.front[item]:
                    cv2.fillConvexPoly(fid, pts16[item, p], base_id + p, lineType=cv2.LINE_8,
                                       shift=4)
                    continue
                poly = clip_polygon_near(geo.polys[item, p], cfg.near)
                if poly.shape[0] >= 3:
                    q = np.round(project(poly, self.K) * 16.0).astype(np.int32)
                    cv2.fillConvexPoly(fid, q, base_id + p, lineType=cv2.LINE_8, shift=4)

        instance = np.zeros((H, W), np.int32)
        idx = np.flatnonzero(fid)
        owners = np.zeros(0, np.int32)
        if idx.size:
            f = fid.ravel()[idx]
            colour4 = np.full((next_id, 4), 255, np.uint8)
            colour4[:, :3] = np.clip(np.concatenate([t[0] for t in tables]), 0, 255)
            owner_t = np.concatenate([t[1] for t in tables]).astype(np.int32)
            plane_t = np.concatenate([t[2] for t in tables]).astype(np.float32).T.copy()
            rgba.view(np.uint32).reshape(-1)[idx] = colour4.view(np.uint32).reshape(-1).take(f)
            owners = owner_t.take(f)
            instance.reshape(-1)[idx] = owners
            inv_z = (plane_t[0].take(f) * self._uu.take(idx) + plane_t[1].take(f)
                     * self._vv.take(idx) + plane_t[2].take(f))
            depth.reshape(-1)[idx] = 1.0 / np.maximum(inv_z, 1.0 / cfg.sky_depth)
        rgb = cv2.cvtColor(rgba, cv2.COLOR_RGBA2RGB)
        if hulls:
            counts = np.bincount(owners, minlength=A + 1)
            occluders = _occluder_boxes(draws, boxes, light_polys)
            for a, uv in hulls.items():
                if counts[a + 1] == 0:
                    continue
                if not occluders.get(a, False):
                    fraction[a] = 1.0  # nothing drawn later overlaps its box: all of it shows
                    continue
                area = _silhouette_pixels(uv, boxes[a], W, H)
                fraction[a] = min(1.0, counts[a + 1] / max(area, 1))
        return RenderedFrame(rgb, depth, instance, boxes, in_view, fraction, position)

    def _order(self, draws: list[tuple[float, int]], corners: np.ndarray | None,
               boxes: np.ndarray, light_polys: dict[int, list[tuple[np.ndarray, int]]],
               light_feet: dict[int, np.ndarray]) -> list[tuple[float, int]]:
        """``draws`` (key, item) sorted far to near with ``painter_order``."""
        if len(draws) < 2:
            return draws
        feet, rects = [], []
        half = self.config.light_head_width / 2.0
        square = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
        for _, item in draws:
            if item >= 0:
                assert corners is not None
                feet.append(corners[item, :4][:, [0, 2]])
                rects.append(boxes[item])
            else:
                base = light_feet[-1 - item]
                feet.append(square + base[[0, 2]])
                pts = np.concatenate([p for p, _ in light_polys[-1 - item]]) / 16.0
                rects.append(np.concatenate([pts.min(axis=0), pts.max(axis=0)]))
        keys = np.array([d[0] for d in draws])
        order = painter_order(np.stack(feet), np.stack(rects).astype(np.float64), keys)
        return [draws[k] for k in order]

    def _light_shapes(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """A signal's pole, head and three lamps as camera-facing polygons around its foot.

        Returns:
            Vertices [5, 8, 3] relative to the foot (camera axes; rectangles repeat vertices)
            and the RGB [5, 3] of the five polygons per lit state ("r", "y", "g"; "" = none).
        """
        cfg = self.config
        top = cfg.light_pole_height
        head0 = top - cfg.light_head_height

        def rect(h0: float, h1: float, half: float) -> np.ndarray:
            quad = np.array([[-half, -h0, 0.0], [half, -h0, 0.0], [half, -h1, 0.0],
                             [-half, -h1, 0.0]])
            return np.repeat(quad, 2, axis=0)

        polys = [rect(0.0, head0, cfg.light_pole_width / 2),
                 rect(head0, top, cfg.light_head_width / 2)]
        radius = cfg.light_head_width * 0.32
        step = cfg.light_head_height / 3.0
        ang = np.linspace(0.0, 2 * np.pi, 9)[:-1]
        for i in range(len(_LAMPS)):
            h = top - step * (i + 0.5)
            polys.append(np.stack([radius * np.cos(ang), -h - radius * np.sin(ang),
                                   np.zeros(8)], axis=1))
        colours: dict[str, np.ndarray] = {}
        for lit in ("r", "y", "g", ""):
            rows: list[tuple[float, ...]] = [(70.0, 70.0, 75.0), (25.0, 25.0, 28.0)]
            rows += [tuple(v * (1.0 if name == lit else 0.22) for v in rgb) for name, rgb in _LAMPS]
            colours[lit] = np.array(rows)
        return np.stack(polys), colours


def _occluder_boxes(draws: list[tuple[float, int]], boxes: np.ndarray,
                    light_polys: dict[int, list[tuple[np.ndarray, int]]]) -> dict[int, bool]:
    """For each drawn agent, whether anything drawn after it (nearer) overlaps its box."""
    rects = []
    for _, item in draws:
        if item >= 0:
            rects.append(boxes[item])
        else:
            pts = np.concatenate([p for p, _ in light_polys[-1 - item]]) / 16.0
            rects.append(np.array([*pts.min(axis=0), *pts.max(axis=0)], np.float32))
    if not rects:
        return {}
    r = np.stack(rects)  # in drawing order, far to near
    overlap = ((r[:, None, 0] < r[None, :, 2]) & (r[None, :, 0] < r[:, None, 2])
               & (r[:, None, 1] < r[None, :, 3]) & (r[None, :, 1] < r[:, None, 3]))
    later = np.asarray(np.triu(overlap, k=1).any(axis=1))
    return {item: bool(later[i]) for i, (_, item) in enumerate(draws) if item >= 0}


def _silhouette_pixels(uv: np.ndarray, box: np.ndarray, width: int, height: int) -> int:
    """Pixels of the convex hull of projected points inside the image, rasterised like faces."""
    hull = cv2.convexHull(np.round(uv * 16.0).astype(np.int32))
    x0, y0 = int(box[0]), int(box[1])
    x1, y1 = min(int(math.ceil(box[2])) + 1, width), min(int(math.ceil(box[3])) + 1, height)
    roi = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.fillConvexPoly(roi, hull - np.array([x0 * 16, y0 * 16], np.int32), 1,
                       lineType=cv2.LINE_8, shift=4)
    return int(cv2.countNonZero(roi))
