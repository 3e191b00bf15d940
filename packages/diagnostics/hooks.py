"""Diagnostics hooks: a sampler that analyses a subsample of every camera's frames off the hot
path, and the REST view of the verdicts."""

from __future__ import annotations

import threading
import time

from pydantic import BaseModel, Field

from dashboard.api import ApiBlueprint, hookimpl

from . import illumination


class Settings(BaseModel):
    sample_hz: float = Field(2.0, gt=0, le=10, title="Illumination samples per second per camera")
    dark_mean: float = Field(50, ge=0, le=255, title="Too dark below this mean luminance (0-255)")
    bright_mean: float = Field(200, ge=0, le=255, title="Too bright above this mean luminance")
    max_under: float = Field(0.5, ge=0, le=1, title="Largest under-exposed fraction that is ok")
    max_over: float = Field(0.25, ge=0, le=1, title="Largest over-exposed fraction that is ok")
    unstable_std: float = Field(12, gt=0, le=100, title="Unstable above this std of the mean luminance")


class IlluminationReport(BaseModel):
    camera: str
    verdict: str
    reason: str
    mean: float | None = None
    under: float | None = None
    over: float | None = None
    stability_std: float | None = None
    histogram: list[float] | None = None
    samples: int = 0
    age_s: float | None = None


class Sampler:
    def __init__(self, package):
        self.pkg = package
        self.monitors: dict[str, illumination.IlluminationMonitor] = {}
        self._seen: dict[str, int] = {}
        self._stop = threading.Event()

    def thresholds(self) -> illumination.Thresholds:
        s = self.pkg.settings
        return illumination.Thresholds(dark_mean=s.dark_mean, bright_mean=s.bright_mean, max_under=s.max_under,
                                       max_over=s.max_over, unstable_std=s.unstable_std)

    def _run(self, app) -> None:
        with app.app_context():
            while not self._stop.wait(1.0 / self.pkg.settings.sample_hz):
                try:
                    self.sample_once()
                except Exception:  # a sampling problem must not end the sampler
                    self.pkg.log.exception("illumination sampling failed")

    def sample_once(self) -> None:
        robots = self.pkg.robots
        if robots is None:
            return
        for link in robots.links:
            for cam in link.description.get("cameras", []):
                stream = cam.get("stream")
                if not isinstance(stream, str):
                    continue
                link.subscribe(stream)  # idempotent
                frame = link.latest.get(stream)
                key = f"{link.name}/{cam.get('id', 'camera')}"
                if frame is None or self._seen.get(key) == frame.seq:
                    continue
                self._seen[key] = frame.seq
                monitor = self.monitors.setdefault(key, illumination.IlluminationMonitor())
                monitor.thresholds = self.thresholds()
                try:
                    monitor.add(illumination.analyse_jpeg(frame.payload, frame.stamp, monitor.thresholds))
                except ValueError:
                    self.pkg.log.warning("camera %s sent a frame that does not decode", key)

    def report(self) -> list[dict]:
        out = []
        for key, monitor in sorted(self.monitors.items()):
            v = monitor.verdict()
            stamp = v.pop("stamp", None)
            out.append({"camera": key, **v, "age_s": None if stamp is None else round(time.time() - stamp, 3)})
        return out

    def start(self):
        from flask import current_app

        threading.Thread(target=self._run, args=(current_app._get_current_object(),),
                         name="illumination-sampler", daemon=True).start()

    def stop(self):
        self._stop.set()


_samplers: dict[str, Sampler] = {}


@hookimpl
def dashboard_settings_model(package):
    return Settings


@hookimpl
def dashboard_setup(package):
    sampler = Sampler(package)
    _samplers[package.id] = sampler
    api = ApiBlueprint("diagnostics", __name__)

    @api.get("/illumination", permission=package.permission("view"), response=list[IlluminationReport],
             summary="Room illumination per camera: verdict (ok, too_dark, too_bright, unstable) and metrics")
    def illumination_report():
        return sampler.report()

    package.add_blueprint(api)
    if package.robots is not None and package.robots.links:
        sampler.start()  # only a dashboard linked to robots has frames to sample


@hookimpl
def dashboard_shutdown(package):
    sampler = _samplers.pop(package.id, None)
    if sampler:
        sampler.stop()
