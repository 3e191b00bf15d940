"""A synthetic front camera: the map texture seen through a pinhole camera on the robot
(inverse perspective mapping with cv2.remap), a sky above the horizon, brightness following
the room illumination, a little sensor noise, JPEG-encoded like a real Duckiebot camera."""

from __future__ import annotations

import math

import cv2
import numpy as np

from .world import COLORS, PX_PER_M, DuckietownMap, render_texture


class Camera:
    def __init__(self, world: DuckietownMap, width: int = 640, height: int = 480, fov_deg: float = 110,
                 height_m: float = 0.1, pitch_deg: float = 18, quality: int = 80, seed: int = 0):
        self.world, self.width, self.height, self.quality = world, width, height, quality
        self.texture = render_texture(world)
        self.rng = np.random.default_rng(seed)
        f = (width / 2) / math.tan(math.radians(fov_deg) / 2)
        u, v = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
        xc, yc = (u - width / 2) / f, (v - height / 2) / f
        th = math.radians(pitch_deg)
        # ray = xc * right + yc * down + forward, in the robot frame (x forward, y left, z up)
        dx = yc * -math.sin(th) + math.cos(th)
        dy = -xc
        dz = yc * -math.cos(th) - math.sin(th)
        ground = dz < -1e-3
        t = np.where(ground, height_m / np.maximum(-dz, 1e-6), 0).astype(np.float32)
        self._gx, self._gy = (t * dx).astype(np.float32), (t * dy).astype(np.float32)
        far = np.hypot(self._gx, self._gy) > 4.0
        self._sky_mask = (~ground | far).astype(np.uint8)
        sky = np.linspace(200, 120, height, dtype=np.float32)[:, None, None]
        self._sky_img = np.ascontiguousarray(np.broadcast_to(np.concatenate([sky * 1.0, sky * 0.95, sky * 0.85], axis=2), (height, width, 3)).astype(np.uint8))
        self._floor = np.array(COLORS["floor"], np.uint8)
        # sensor noise: a few seeded patterns, cycled (cheaper than drawing noise per frame)
        self._noise = [cv2.resize(self.rng.integers(0, 7, (height // 8, width // 8), dtype=np.uint8),
                                  (width, height), interpolation=cv2.INTER_NEAREST) for _ in range(8)]
        self._noise = [cv2.merge([n, n, n]) for n in self._noise]
        self._frame = 0

    def render(self, x: float, y: float, yaw: float, illumination: float = 1.0) -> np.ndarray:
        c, s = math.cos(yaw), math.sin(yaw)
        wx = x + c * self._gx - s * self._gy
        wy = y + s * self._gx + c * self._gy
        map_x = wx * PX_PER_M
        map_y = (self.world.n_rows * self.world.tile_size - wy) * PX_PER_M
        img = cv2.remap(self.texture, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=tuple(int(v) for v in self._floor))
        cv2.copyTo(self._sky_img, self._sky_mask, img)
        gain = min(max(0.0, float(illumination)), 4.0)
        self._frame += 1
        out = cv2.convertScaleAbs(img, alpha=gain, beta=-3)
        return cv2.add(out, self._noise[self._frame % len(self._noise)])

    def jpeg(self, image: np.ndarray) -> bytes:
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        return buf.tobytes()
