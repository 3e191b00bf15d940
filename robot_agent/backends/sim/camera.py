"""A synthetic front camera: the map texture seen through a pinhole camera on the robot
(inverse perspective mapping with cv2.remap), a sky above the horizon, brightness following
the room illumination, a little sensor noise, JPEG-encoded like a real Duckiebot camera.
Other robots in the room are drawn as boxes of a Duckiebot's size (their visible faces,
shaded, nearest last)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from .robot import BODY_HEIGHT, body_corners
from .world import COLORS, PX_PER_M, DuckietownMap, render_texture

NEAR_M = 0.01  # nothing closer to the lens than this is drawn
# A body's faces as corner indices (0-3 the ground corners counter-clockwise from the back
# right, 4-7 the same on top), each with its colour (BGR): the top lighter, the front and back
# with their LED colours' tint.
_FACES = (((4, 5, 6, 7), (150, 150, 150)), ((1, 2, 6, 5), (120, 120, 135)), ((3, 0, 4, 7), (60, 60, 130)),
          ((0, 1, 5, 4), (90, 55, 40)), ((2, 3, 7, 6), (90, 55, 40)))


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
        self._f, self._height_m = f, height_m
        # camera axes in the robot frame (x forward, y left, z up): right, down, forward
        self._axes = np.array([[0.0, -1.0, 0.0], [-math.sin(th), 0.0, -math.cos(th)], [math.cos(th), 0.0, -math.sin(th)]])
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
        # rows above the first one that shows ground are all sky: only the rows below are mapped
        self._row0 = int(np.argmax(~self._sky_mask.astype(bool).all(axis=1)))
        self._gx, self._gy = self._gx[self._row0:].copy(), self._gy[self._row0:].copy()
        self._ground_sky_mask = self._sky_mask[self._row0:].copy()
        self._floor = np.array(COLORS["floor"], np.uint8)
        # sensor noise: a few seeded patterns, cycled (cheaper than drawing noise per frame)
        self._noise = [cv2.resize(self.rng.integers(0, 7, (height // 8, width // 8), dtype=np.uint8),
                                  (width, height), interpolation=cv2.INTER_NEAREST) for _ in range(8)]
        self._noise = [cv2.merge([n, n, n]) for n in self._noise]
        self._frame = 0

    def render(self, x: float, y: float, yaw: float, illumination: float = 1.0,
               others: list[tuple[float, float, float]] = ()) -> np.ndarray:
        """The view from pose (x, y, yaw); ``others``: the poses of the other robots in the room."""
        c, s = math.cos(yaw), math.sin(yaw)
        # texture pixel of each ground point: an affine map of its robot-frame coordinates
        north = self.world.n_rows * self.world.tile_size
        map_x = cv2.addWeighted(self._gx, c * PX_PER_M, self._gy, -s * PX_PER_M, x * PX_PER_M)
        map_y = cv2.addWeighted(self._gx, -s * PX_PER_M, self._gy, -c * PX_PER_M, (north - y) * PX_PER_M)
        img = self._sky_img.copy()
        ground = img[self._row0:]
        cv2.remap(self.texture, map_x, map_y, cv2.INTER_LINEAR, dst=ground, borderMode=cv2.BORDER_CONSTANT,
                  borderValue=tuple(int(v) for v in self._floor))
        cv2.copyTo(self._sky_img[self._row0:], self._ground_sky_mask, ground)
        if others:
            self._draw_robots(img, x, y, yaw, others)
        gain = min(max(0.0, float(illumination)), 4.0)
        self._frame += 1
        out = cv2.convertScaleAbs(img, alpha=gain, beta=-3)
        return cv2.add(out, self._noise[self._frame % len(self._noise)])

    def _draw_robots(self, img: np.ndarray, x: float, y: float, yaw: float, others) -> None:
        c, s = math.cos(yaw), math.sin(yaw)
        to_robot = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # world -> this robot's frame
        eye = np.array([x, y, self._height_m])
        for ox, oy, oyaw in sorted(others, key=lambda p: -math.hypot(p[0] - x, p[1] - y)):
            ground = body_corners(ox, oy, oyaw)
            corners = np.vstack([np.c_[ground, np.zeros(4)], np.c_[ground, np.full(4, BODY_HEIGHT)]])
            centre = corners.mean(axis=0)
            cam = (corners - eye) @ to_robot.T @ self._axes.T  # (right, down, depth) per corner
            for face, colour in _FACES:
                pts = corners[list(face)]
                normal = np.cross(pts[1] - pts[0], pts[2] - pts[1])
                if np.dot(normal, pts.mean(axis=0) - centre) < 0:
                    normal = -normal  # outward
                if np.dot(normal, pts[0] - eye) >= 0:
                    continue  # facing away from the camera
                poly = _clip_near(cam[list(face)])
                if len(poly) < 3:
                    continue
                uv = np.c_[self.width / 2 + self._f * poly[:, 0] / poly[:, 2],
                           self.height / 2 + self._f * poly[:, 1] / poly[:, 2]]
                uv = np.clip(uv, -4 * self.width, 4 * self.width)  # keep near faces in int range
                cv2.fillConvexPoly(img, np.round(uv).astype(np.int32), colour, lineType=cv2.LINE_AA)

    def jpeg(self, image: np.ndarray) -> bytes:
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        return buf.tobytes()


def _clip_near(poly: np.ndarray) -> np.ndarray:
    """The part of a polygon (camera coordinates, depth last) in front of the near plane."""
    out = []
    for k in range(len(poly)):
        a, b = poly[k], poly[(k + 1) % len(poly)]
        if a[2] >= NEAR_M:
            out.append(a)
        if (a[2] >= NEAR_M) != (b[2] >= NEAR_M):
            out.append(a + (b - a) * (NEAR_M - a[2]) / (b[2] - a[2]))
    return np.array(out)
