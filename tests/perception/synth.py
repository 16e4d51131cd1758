"""A synthetic driving scene: fronto-parallel coloured rectangles moving in 3-D, seen by a pinhole.

Each agent is a W x H rectangle facing the camera, centred at a 3-D point (x right, y down,
z forward). Its box is the exact projection, its depth map value is z, so Eq. 1 at the box
centre reproduces the 3-D centre exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np

from raist.perception.detect import Detections

H, W = 200, 356
FAR = 80.0  # background depth [m]


def pinhole(hfov_deg: float = 90.0) -> np.ndarray:
    fx = W / 2 / np.tan(np.radians(hfov_deg) / 2)
    return np.array([[fx, 0, W / 2], [0, fx, H / 2], [0, 0, 1]], np.float64)


@dataclass
class Scene:
    centres: np.ndarray  # [N, F, 3] metres
    sizes: np.ndarray  # [N, 2] width, height metres
    colours: np.ndarray  # [N, 3] uint8
    category: np.ndarray  # [N]
    K: np.ndarray
    fps: float

    @property
    def num_frames(self) -> int:
        return self.centres.shape[1]

    def boxes(self, f: int) -> np.ndarray:
        c = self.centres[:, f]
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        u, v = fx * c[:, 0] / c[:, 2] + cx, fy * c[:, 1] / c[:, 2] + cy
        hw = fx * self.sizes[:, 0] / 2 / c[:, 2]
        hh = fy * self.sizes[:, 1] / 2 / c[:, 2]
        return np.stack([u - hw, v - hh, u + hw, v + hh], axis=1)

    def render(self, f: int) -> tuple[np.ndarray, np.ndarray]:
        img = np.full((H, W, 3), 90, np.uint8)
        img[H // 2:] = 60
        depth = np.full((H, W), FAR, np.float32)
        order = np.argsort(-self.centres[:, f, 2])  # far to near
        for n, (x1, y1, x2, y2) in zip(order, self.boxes(f)[order], strict=True):
            r0, r1 = int(round(max(y1, 0))), int(round(min(y2, H)))
            c0, c1 = int(round(max(x1, 0))), int(round(min(x2, W)))
            if r1 <= r0 or c1 <= c0:
                continue
            img[r0:r1, c0:c1] = self.colours[n]
            depth[r0:r1, c0:c1] = self.centres[n, f, 2]
        return img, depth

    def detections(self, f: int) -> Detections:
        b = self.boxes(f)
        return Detections(b.astype(np.float32), np.full(len(b), 0.9, np.float32),
                          self.category.astype(np.int64))


def three_agents(fps: float = 10.0, seconds: float = 4.0) -> Scene:
    """Three agents that never overlap: one moves right, one comes closer, one goes away."""
    F = int(round(fps * seconds))
    t = np.arange(F) / fps
    a = np.stack([-6 + 0.75 * t, np.full(F, 0.5), np.full(F, 15.0)], 1)
    b = np.stack([np.full(F, 4.0), np.full(F, 0.3), 25 - 2.0 * t], 1)
    c = np.stack([np.full(F, -1.0), np.full(F, -0.5), 30 + 2.0 * t], 1)
    return Scene(np.stack([a, b, c]), np.array([[1.8, 1.5], [2.0, 1.6], [0.8, 1.7]]),
                 np.array([[220, 30, 30], [30, 200, 40], [40, 60, 230]], np.uint8),
                 np.array([2, 5, 0]), pinhole(), fps)


def write_video(path: Path, frames: np.ndarray, fps: float, codec: str = "libx264") -> Path:
    with av.open(str(path), "w") as out:
        stream = out.add_stream(codec, rate=int(fps))
        stream.width, stream.height = frames.shape[2], frames.shape[1]
        stream.pix_fmt = "yuv420p"
        if codec == "libx264":
            stream.options = {"crf": "10"}
        for img in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    return path


def render_video(scene: Scene, path: Path) -> tuple[np.ndarray, np.ndarray]:
    frames, depths = zip(*(scene.render(f) for f in range(scene.num_frames)), strict=True)
    write_video(path, np.stack(frames), scene.fps)
    return np.stack(frames), np.stack(depths)


def sampled_scene(out_dir: Path) -> tuple[Scene, Path, np.ndarray, np.ndarray]:
    """``three_agents`` rendered to ``out_dir/scene.mp4`` and decoded at 3 fps.

    Returns:
        The scene, the video path, the scene frame of each decoded frame and its depth map.
    """
    from raist.perception.config import VideoConfig
    from raist.perception.video import read_video

    scene = three_agents()
    path = out_dir / "scene.mp4"
    _, depth = render_video(scene, path)
    video = read_video(path, VideoConfig(), progress=False)
    idx = np.rint(video.source_times * scene.fps).astype(int)
    return scene, path, idx, depth[idx]
