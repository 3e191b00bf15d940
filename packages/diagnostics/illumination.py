"""Room illumination from camera frames, off the hot path: a reduced grayscale decode of a
sampled JPEG (160x120 for a 640x480 frame), then mean luminance, a histogram, the under- and
over-exposed fractions, and stability over a window of samples. Verdict: ok, too_dark,
too_bright or unstable."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

BINS = 32


@dataclass(frozen=True)
class Thresholds:
    dark_mean: float = 50.0  # mean luminance (0-255) below which the room is too dark
    bright_mean: float = 200.0
    under_level: int = 16  # a pixel at or below this is under-exposed
    over_level: int = 240  # at or above this, over-exposed (clipped)
    max_under: float = 0.5  # fraction of under-exposed pixels tolerated
    max_over: float = 0.25
    unstable_std: float = 12.0  # std of the mean luminance over the window
    window: int = 20  # samples


@dataclass(frozen=True)
class Sample:
    mean: float
    under: float
    over: float
    histogram: list[float]
    stamp: float


def analyse_jpeg(jpeg: bytes, stamp: float = 0.0, th: Thresholds = Thresholds()) -> Sample:
    import cv2  # here, not at load: OpenCV and numpy cost a small robot's dashboard ~25 MiB
    import numpy as np

    gray = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_REDUCED_GRAYSCALE_4)
    if gray is None:
        raise ValueError("not a decodable JPEG")
    return analyse_gray(gray, stamp, th)


def analyse_gray(gray: np.ndarray, stamp: float = 0.0, th: Thresholds = Thresholds()) -> Sample:
    import cv2
    import numpy as np

    hist = cv2.calcHist([gray], [0], None, [256], [0, 256]).ravel()
    total = float(hist.sum()) or 1.0
    levels = np.arange(256, dtype=np.float64)
    mean = float((hist * levels).sum() / total)
    under = float(hist[: th.under_level + 1].sum() / total)
    over = float(hist[th.over_level:].sum() / total)
    coarse = hist.reshape(BINS, 256 // BINS).sum(axis=1) / total
    return Sample(round(mean, 2), round(under, 4), round(over, 4), [round(float(x), 4) for x in coarse], stamp)


def _pstdev(values: list[float]) -> float:
    """Population standard deviation in floats (statistics.pstdev is exact, and 20x slower)."""
    mean = sum(values) / len(values)
    return math.sqrt(sum((v - mean) ** 2 for v in values) / len(values))


@dataclass
class IlluminationMonitor:
    """Keeps the recent samples of one camera and gives the verdict."""

    thresholds: Thresholds = field(default_factory=Thresholds)
    samples: deque = field(default_factory=lambda: deque(maxlen=200))

    def add(self, sample: Sample) -> None:
        self.samples.append(sample)

    def verdict(self) -> dict:
        th = self.thresholds
        if not self.samples:
            return {"verdict": "unknown", "reason": "no frame sampled yet"}
        last = self.samples[-1]
        window = list(self.samples)[-th.window:]
        std = _pstdev([s.mean for s in window]) if len(window) >= 5 else 0.0
        if std > th.unstable_std:
            verdict, reason = "unstable", f"luminance varies by {std:.1f} (std over {len(window)} samples)"
        elif last.mean < th.dark_mean or last.under > th.max_under:
            verdict, reason = "too_dark", f"mean {last.mean:.0f}, {last.under:.0%} under-exposed"
        elif last.mean > th.bright_mean or last.over > th.max_over:
            verdict, reason = "too_bright", f"mean {last.mean:.0f}, {last.over:.0%} over-exposed"
        else:
            verdict, reason = "ok", f"mean {last.mean:.0f}"
        return {"verdict": verdict, "reason": reason, "mean": last.mean, "under": last.under, "over": last.over,
                "stability_std": round(std, 2), "histogram": last.histogram, "samples": len(self.samples),
                "stamp": last.stamp}
