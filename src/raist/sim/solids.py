"""Road agents as shaded solids: class sizes and colours, and their box polygons per frame.

Each agent is an upright box (see ``raist.sim.camera``) drawn as its camera-facing faces (front,
right, rear, left, roof) shaded by a fixed sun, plus two horizontal bands on each side face that
give the class its look (car and bus windows and wheels, a pedestrian's legs and head).
"""

from __future__ import annotations

import heapq

import numpy as np

from raist.data.vocab import CATEGORIES
from raist.sim.camera import BOX_FACES
from raist.sim.scene import AgentState

#: Class-typical box sizes (length, width, height) [m], by category name.
CLASS_DIMENSIONS: dict[str, tuple[float, float, float]] = {
    "person": (0.5, 0.6, 1.72),
    "bicycle": (1.8, 0.6, 1.7),
    "car": (4.5, 1.8, 1.5),
    "motorcycle": (2.1, 0.8, 1.6),
    "bus": (12.0, 2.55, 3.2),
    "truck": (8.0, 2.5, 3.4),
}

#: Horizontal bands painted on the four side faces, per category: (z0, z1) as fractions of the
#: height and an RGB colour (None = a darker shade of the body colour).
_BANDS: dict[str, tuple[tuple[float, float, tuple[int, int, int] | None], ...]] = {
    "person": ((0.0, 0.45, (45, 45, 60)), (0.86, 1.0, (224, 172, 140))),
    "bicycle": ((0.0, 0.4, (30, 30, 30)), (0.86, 1.0, (224, 172, 140))),
    "car": ((0.0, 0.2, (30, 30, 30)), (0.55, 0.92, (48, 58, 72))),
    "motorcycle": ((0.0, 0.4, (30, 30, 30)), (0.86, 1.0, (60, 60, 70))),
    "bus": ((0.0, 0.12, (30, 30, 30)), (0.5, 0.86, (48, 58, 72))),
    "truck": ((0.0, 0.14, (30, 30, 30)), (0.16, 0.2, None)),
}

def sample_agent_color(category: int, rng: np.random.Generator) -> tuple[int, int, int]:
    """A varied, class-typical body colour (RGB) for a new agent."""
    name = CATEGORIES[category]
    if name in ("person", "bicycle"):
        palette = [(200, 40, 40), (40, 90, 170), (230, 200, 60), (60, 140, 70), (150, 60, 150)]
    elif name == "bus":
        palette = [(220, 170, 30), (200, 40, 40), (40, 110, 190), (235, 235, 235)]
    else:
        palette = [(230, 230, 230), (25, 25, 25), (150, 150, 155), (180, 30, 35),
                   (30, 60, 140), (90, 110, 90), (200, 120, 40), (110, 80, 60)]
    base = np.array(palette[int(rng.integers(len(palette)))], dtype=np.float64)
    base *= rng.uniform(0.85, 1.1)
    return tuple(int(c) for c in np.clip(base, 0, 255))  # type: ignore[return-value]


#: Polygons per agent: 5 faces (front, right, rear, left, roof) + 2 bands on each side face.
POLYGONS_PER_AGENT = 5 + 4 * 2
_FACES = np.array(BOX_FACES[:5])
#: Bottom corners (a, b, b, a) of the four side faces: the base of their bands.
_BAND_BASE = np.array([[f[0], f[1], f[1], f[0]] for f in BOX_FACES[:4]])
_BAND_Z = np.array([[b[0], b[1]] for name in CATEGORIES for b in _BANDS[name]]).reshape(-1, 2, 2)
_BAND_RGB = np.array([[(-1, -1, -1) if b[2] is None else b[2] for b in _BANDS[name]]
                      for name in CATEGORIES], dtype=np.float64)  # [C, 2, 3], -1 = body shade


class AgentGeometry:
    """Every agent's box corners, face and band polygons, colours and depth planes, at once.

    Shape:
        corners [A, 8, 3] camera frame; polys [A, P, 4, 3]; uv [A, P, 4, 2]; valid [A, P];
        colour [A, P, 3]; plane [A, P, 3] (1/z = a u + b v + c); front, key [A].
    """

    def __init__(self, agents: list[AgentState], R: np.ndarray, c: np.ndarray, K: np.ndarray,
                 Kinv: np.ndarray, sun: np.ndarray, near: float, ambient: float) -> None:
        A = len(agents)
        st = np.array([(a.x, a.y, a.heading, a.length, a.width, a.height, a.category)
                       for a in agents], dtype=np.float64)  # [A, 7]
        body = np.array([a.color for a in agents], dtype=np.float64)  # [A, 3]
        x, y, hd, L, Wd, Hh = (st[:, i] for i in range(6))
        cat = st[:, 6].astype(np.int64)
        ch, sh = np.cos(hd), np.sin(hd)
        lx = np.array([1.0, 1.0, -1.0, -1.0])[None] * (L / 2)[:, None]  # [A, 4]
        ly = np.array([1.0, -1.0, -1.0, 1.0])[None] * (Wd / 2)[:, None]
        cw = np.zeros((A, 8, 3))
        cw[:, :4, 0] = x[:, None] + lx * ch[:, None] - ly * sh[:, None]
        cw[:, :4, 1] = y[:, None] + lx * sh[:, None] + ly * ch[:, None]
        cw[:, 4:, :2] = cw[:, :4, :2]
        cw[:, 4:, 2] = Hh[:, None]
        self.corners = cc = ((cw.reshape(-1, 3) - c) @ R.T).reshape(A, 8, 3)
        self.centre = 0.5 * (cc[:, 0] + cc[:, 6])  # opposite corners
        self.front = (cc[:, :, 2] >= near).all(axis=1)
        self.corner_uv = _project(cc, K)  # valid where front
        # painter key: ground distance from the camera to the nearest footprint point
        dx, dy = c[0] - x, c[1] - y
        px, py = dx * ch + dy * sh, -dx * sh + dy * ch
        self.key = np.hypot(px - np.clip(px, -L / 2, L / 2), py - np.clip(py, -Wd / 2, Wd / 2))

        quads = cc[:, _FACES]  # [A, 5, 4, 3]
        fc = quads.mean(axis=2)
        normal = fc - self.centre[:, None]
        d = (normal * fc).sum(axis=-1)  # [A, 5]; < 0 where the face looks at the camera
        visible = d < -1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            plane = (normal @ Kinv) / d[..., None]
        # world normals: front (ch, sh, 0), right (sh, -ch, 0), rear, left, roof (0, 0, 1)
        f_sun, r_sun = ch * sun[0] + sh * sun[1], sh * sun[0] - ch * sun[1]
        cos_sun = np.stack([f_sun, r_sun, -f_sun, -r_sun, np.full(A, sun[2])], axis=1)
        shade = ambient + (1 - ambient) * np.clip(cos_sun, 0.0, None)  # [A, 5]

        # bands: the side faces' bottom edges lifted to z0 and z1 (camera y is down)
        base = cc[:, _BAND_BASE]  # [A, 4, 4, 3]
        lift = _BAND_Z[cat][:, :, [0, 0, 1, 1]] * Hh[:, None, None]  # [A, 2, 4]
        band = np.repeat(base[:, :, None], 2, axis=2)  # [A, 4, 2, 4, 3]
        band[..., 1] -= lift[:, None]
        self.polys = np.concatenate([quads, band.reshape(A, 8, 4, 3)], axis=1)
        self.valid = np.concatenate([visible, np.repeat(visible[:, :4], 2, axis=1)], axis=1)
        self.plane = np.concatenate([plane, np.repeat(plane[:, :4], 2, axis=1)], axis=1)
        brgb = _BAND_RGB[cat]  # [A, 2, 3]
        brgb = np.where(brgb < 0, body[:, None] * 0.6, brgb)
        face_col = body[:, None] * shade[..., None]  # [A, 5, 3]
        band_col = brgb[:, None] * shade[:, :4, None, None]  # [A, 4, 2, 3]
        self.colour = np.concatenate([face_col, band_col.reshape(A, 8, 3)], axis=1)
        self.uv = _project(self.polys, K)
        self.uv[~self.front] = 0.0


def _project(pts: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pinhole projection of camera points [..., 3] -> pixels [..., 2] (inf/NaN where z = 0)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_z = 1.0 / pts[..., 2]
        out = np.empty(pts.shape[:-1] + (2,))
        out[..., 0] = (K[0, 0] * pts[..., 0] + K[0, 1] * pts[..., 1]) * inv_z + K[0, 2]
        out[..., 1] = K[1, 1] * pts[..., 1] * inv_z + K[1, 2]
    return out


def painter_order(footprints: np.ndarray, boxes: np.ndarray, keys: np.ndarray) -> list[int]:
    """Far-to-near drawing order of upright solids standing on the road.

    Two solids can only hide one another where their image boxes overlap. For each such pair the
    bearing interval (seen from the camera, in the ground plane) shared by both footprints is
    found, a ray is cast along its middle bearing, and the solid it meets first is nearer: exact
    for disjoint convex footprints, whose depth order from a point is acyclic. The pairwise
    relations are sorted topologically; ``keys`` (e.g. nearest-footprint distance) break ties
    and cycles (footprints that intersect), larger keys drawn first.

    Args:
        footprints: camera-frame (x, z) corners of each footprint, in order around it [m].
        boxes: image boxes x1, y1, x2, y2 [px].
        keys: fallback distances [m].

    Returns:
        Indices into the inputs, farthest first.

    Shape:
        footprints [D, 4, 2], boxes [D, 4], keys [D] -> D indices.
    """
    D = footprints.shape[0]
    if D < 2:
        return list(range(D))
    b = boxes
    overlap = ((b[:, None, 0] < b[None, :, 2]) & (b[None, :, 0] < b[:, None, 2])
               & (b[:, None, 1] < b[None, :, 3]) & (b[None, :, 1] < b[:, None, 3]))
    i, j = np.nonzero(np.triu(overlap, k=1))
    ahead = np.asarray((footprints[:, :, 1] > 1e-6).all(axis=1))
    keep = ahead[i] & ahead[j]
    i, j = i[keep], j[keep]
    before: list[list[int]] = [[] for _ in range(D)]  # before[n]: solids drawn after n
    indegree = np.zeros(D, np.int64)
    if i.size:
        ang = np.arctan2(footprints[:, :, 0], footprints[:, :, 1])  # bearing [D, 4]
        lo = np.maximum(ang.min(axis=1)[i], ang.min(axis=1)[j])
        hi = np.minimum(ang.max(axis=1)[i], ang.max(axis=1)[j])
        m = 0.5 * (lo + hi)
        ray = np.stack([np.sin(m), np.cos(m)], axis=1)  # [P, 2]
        ti, tj = _ray_hit(footprints[i], ray), _ray_hit(footprints[j], ray)
        sure = (lo < hi) & np.isfinite(ti) & np.isfinite(tj)
        first = np.asarray(ti < tj)[sure].tolist()
        for a, c, front in zip(i[sure].tolist(), j[sure].tolist(), first, strict=True):
            far, near = (c, a) if front else (a, c)
            before[far].append(near)
            indegree[near] += 1
    heap = [(-float(keys[n]), n) for n in range(D) if indegree[n] == 0]
    heapq.heapify(heap)
    order: list[int] = []
    done = np.zeros(D, bool)
    while len(order) < D:
        if not heap:  # a cycle: release the farthest remaining solid
            rest = np.flatnonzero(~done)
            n = int(rest[np.argmax(keys[rest])])
            indegree[n] = 0
            heap.append((-float(keys[n]), n))
        _, n = heapq.heappop(heap)
        if done[n]:
            continue
        done[n] = True
        order.append(n)
        for k in before[n]:
            indegree[k] -= 1
            if indegree[k] == 0 and not done[k]:
                heapq.heappush(heap, (-float(keys[k]), k))
    return order


def _ray_hit(poly: np.ndarray, ray: np.ndarray) -> np.ndarray:
    """Distance along rays from the origin to the first crossing of each polygon's boundary.

    Shape:
        poly [P, 4, 2], ray [P, 2] (unit) -> [P] (inf where the ray misses).
    """
    p0 = poly
    e = np.roll(poly, -1, axis=1) - poly  # edges [P, 4, 2]
    dx, dy = ray[:, None, 0], ray[:, None, 1]
    denom = dx * e[..., 1] - dy * e[..., 0]  # d x e
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (p0[..., 0] * e[..., 1] - p0[..., 1] * e[..., 0]) / denom  # (p0 x e) / (d x e)
        s = (p0[..., 0] * dy - p0[..., 1] * dx) / denom  # (p0 x d) / (d x e)
    hit = (np.abs(denom) > 1e-12) & (s >= 0.0) & (s <= 1.0) & (t > 0.0)
    return np.where(hit, t, np.inf).min(axis=1)
