"""Road agents as shaded solids: class sizes and colours, and their box polygons per frame.

Each agent is an upright box (see ``raist.sim.camera``) drawn as its camera-facing faces (front,
right, rear, left, roof) shaded by a fixed sun, plus two horizontal bands on each side face that
give the class its look (car and bus windows and wheels, a pedestrian's legs and head).
"""

from __future__ import annotations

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
        self.centre = cc.mean(axis=1)
        self.front = (cc[:, :, 2] >= near).all(axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            self.corner_uv = (cc @ K[:2].T) / cc[:, :, 2:3]  # valid where front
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
        zero = np.zeros(A)
        nw = np.stack([np.stack([ch, sh, zero], 1), np.stack([sh, -ch, zero], 1),
                       np.stack([-ch, -sh, zero], 1), np.stack([-sh, ch, zero], 1),
                       np.tile([0.0, 0.0, 1.0], (A, 1))], axis=1)  # world normals [A, 5, 3]
        shade = ambient + (1 - ambient) * np.clip(nw @ sun, 0.0, None)  # [A, 5]

        z = _BAND_Z[cat]  # [A, 2, 2] (band, z0/z1)
        ba, bb, tb, ta = (quads[:, :4, k][:, :, None] for k in range(4))  # [A, 4, 1, 3]
        z0, z1 = z[:, None, :, 0, None], z[:, None, :, 1, None]  # [A, 1, 2, 1]
        band = np.stack([ba + z0 * (ta - ba), bb + z0 * (tb - bb),
                         bb + z1 * (tb - bb), ba + z1 * (ta - ba)], axis=3)  # [A, 4, 2, 4, 3]
        self.polys = np.concatenate([quads, band.reshape(A, 8, 4, 3)], axis=1)
        self.valid = np.concatenate([visible, np.repeat(visible[:, :4], 2, axis=1)], axis=1)
        self.plane = np.concatenate([plane, np.repeat(plane[:, :4], 2, axis=1)], axis=1)
        brgb = _BAND_RGB[cat]  # [A, 2, 3]
        brgb = np.where(brgb < 0, body[:, None] * 0.6, brgb)
        face_col = body[:, None] * shade[..., None]  # [A, 5, 3]
        band_col = brgb[:, None] * shade[:, :4, None, None]  # [A, 4, 2, 3]
        self.colour = np.concatenate([face_col, band_col.reshape(A, 8, 3)], axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            self.uv = (self.polys @ K[:2].T) / self.polys[..., 2:3]
        self.uv = np.where(self.front[:, None, None, None], self.uv, 0.0)


