"""Which cameras exist (from every linked robot's description) and their newest frames."""

from __future__ import annotations

from dataclasses import dataclass

LIVE_S = 1.0  # a camera whose newest frame is older than this is "stale"


@dataclass
class Camera:
    robot: str
    camera: str
    stream: str
    link: object
    info: dict

    @property
    def id(self) -> str:
        return f"{self.robot}/{self.camera}"

    def state(self) -> str:
        if not self.link.online:
            return "offline"
        age = self.link.age(self.stream)
        if age is None:
            return "waiting"
        return "live" if age < LIVE_S else "stale"


def all_cameras(robots) -> list[Camera]:
    found = []
    for link in robots.links:
        for cam in link.description.get("cameras", []):
            if isinstance(cam, dict) and isinstance(cam.get("stream"), str):
                found.append(Camera(link.name, str(cam.get("id", "camera")), cam["stream"], link, cam))
    return found


def find(robots, robot: str, camera: str) -> Camera | None:
    return next((c for c in all_cameras(robots) if c.robot == robot and c.camera == camera), None)


def ensure_subscribed(cam: Camera) -> None:
    cam.link.subscribe(cam.stream)  # idempotent


def downscale(jpeg: bytes, width: int, quality: int = 70) -> bytes:
    """Only for clients that ask for a smaller stream: decode, resize, encode again."""
    import cv2  # here, not at load: OpenCV and numpy cost a small robot's dashboard ~25 MiB
    import numpy as np

    img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    if img is None or img.shape[1] <= width:
        return jpeg
    height = max(1, round(img.shape[0] * width / img.shape[1]))
    small = cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, quality])
    return buf.tobytes() if ok else jpeg
