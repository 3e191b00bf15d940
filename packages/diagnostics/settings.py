"""Diagnostics settings: sampling, illumination thresholds (with per-camera overrides) and the
alert thresholds of the checks."""

from __future__ import annotations

from pydantic import BaseModel, Field

from . import illumination


class CameraThresholds(BaseModel):
    """Per-camera illumination thresholds; unset fields use the defaults above them."""

    dark_mean: float | None = Field(None, ge=0, le=255)
    bright_mean: float | None = Field(None, ge=0, le=255)
    max_under: float | None = Field(None, ge=0, le=1)
    max_over: float | None = Field(None, ge=0, le=1)
    unstable_std: float | None = Field(None, gt=0, le=100)


class Settings(BaseModel):
    sample_hz: float = Field(2.0, gt=0, le=10, title="Illumination samples per second per camera")
    dark_mean: float = Field(50, ge=0, le=255, title="Too dark below this mean luminance (0-255)")
    bright_mean: float = Field(200, ge=0, le=255, title="Too bright above this mean luminance")
    max_under: float = Field(0.5, ge=0, le=1, title="Largest under-exposed fraction that is ok")
    max_over: float = Field(0.25, ge=0, le=1, title="Largest over-exposed fraction that is ok")
    unstable_std: float = Field(12, gt=0, le=100, title="Unstable above this std of the mean luminance")
    cameras: dict[str, CameraThresholds] = Field(
        default_factory=dict, title="Per-camera thresholds",
        description='Keyed by "<robot>/<camera>", e.g. {"duckiebot/front": {"dark_mean": 35}}')
    latency_warn_ms: float = Field(50, gt=0, title="Link latency warning (ms)")
    latency_fail_ms: float = Field(200, gt=0, title="Link latency alert (ms)")
    frame_age_warn_s: float = Field(1.0, gt=0, title="Camera stalled warning: newest frame older than (s)")
    frame_age_fail_s: float = Field(3.0, gt=0, title="Camera stopped: newest frame older than (s)")
    temperature_warn_c: float = Field(70, title="Temperature warning (°C)")
    temperature_fail_c: float = Field(80, title="Temperature alert (°C)")
    battery_warn_pct: float = Field(20, ge=0, le=100, title="Battery warning below (%)")
    battery_fail_pct: float = Field(10, ge=0, le=100, title="Battery alert below (%)")
    check_interval_s: float = Field(2.0, ge=0.5, le=60, title="Seconds between check evaluations")
    check_hold_s: float = Field(6.0, ge=0, le=600,
                                title="A check changes state only after the new state held this long (s)")

    def thresholds_for(self, camera: str) -> illumination.Thresholds:
        base = {"dark_mean": self.dark_mean, "bright_mean": self.bright_mean, "max_under": self.max_under,
                "max_over": self.max_over, "unstable_std": self.unstable_std}
        override = self.cameras.get(camera)
        if override is not None:
            base.update(override.model_dump(exclude_none=True))
        return illumination.Thresholds(**base)
