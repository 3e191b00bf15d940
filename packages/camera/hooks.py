"""The camera package: a cameras list, MJPEG streams, snapshots, and a Socket.IO namespace that
sends each watcher the newest frame when it has acknowledged the previous one."""

from __future__ import annotations

import socket
import threading
import time

from flask import Response, current_app, request, stream_with_context, url_for
from pydantic import BaseModel, Field

from dashboard.api import (ApiBlueprint, ApiModel, Invalid, NotFound, PackageNamespace, Unavailable, client_socket,
                           current_principal, direct_channel, hookimpl, not_found, require, served_directly,
                           socket_principal, still_valid)

from . import cameras, mjpeg_fanout, socket_fanout
from .outq import unpack_outq

BOUNDARY = "rdframe"
RECHECK_S = 2.0  # open streams re-check their viewer's credentials this often
MJPEG_SEND_BUFFER = 8 * 1024  # bytes; the kernel doubles it: less than one frame in flight
# Per package instance (tests build many apps in one process): set when the dashboard stops,
# and the fan-out's viewers then; open MJPEG streams end at once instead of holding the
# server's graceful shutdown.
_stopping: dict[int, threading.Event] = {}
_viewers: dict[int, set] = {}


class CameraUrls(BaseModel):
    mjpeg: str
    snapshot: str
    page: str


class CameraInfo(BaseModel):
    id: str
    robot: str
    camera: str
    state: str
    width: int | None
    height: int | None
    fps: float | None
    age_ms: float | None
    urls: CameraUrls
    namespace: str = "/camera"


class StreamQuery(ApiModel):
    fps: float | None = Field(None, gt=0, le=60, description="At most this many frames per second")
    width: int | None = Field(None, ge=32, le=1920, description="Downscale to this width (re-encodes)")
    grant: str | None = Field(None, max_length=500, description="An embed grant, for <img> in embeds")


def wait_until_delivered(sock, timeout: float = 2.0) -> None:
    """Wait until the viewer has acknowledged every byte sent so far (Linux SIOCOUTQ), so a
    slow viewer gets the newest frame next instead of frames queued in socket buffers."""
    if sock is None:
        return
    deadline = time.monotonic() + timeout
    try:
        while unpack_outq(sock) > 0 and time.monotonic() < deadline:
            time.sleep(0.002)
    except OSError:
        pass


def _describe(package, cam: cameras.Camera) -> CameraInfo:
    age = cam.link.age(cam.stream)
    return CameraInfo(
        id=cam.id, robot=cam.robot, camera=cam.camera, state=cam.state(),
        width=cam.info.get("width"), height=cam.info.get("height"), fps=cam.info.get("fps"),
        age_ms=None if age is None else round(age * 1000, 1),
        urls=CameraUrls(mjpeg=url_for("camera.mjpeg", robot=cam.robot, camera=cam.camera),
                        snapshot=url_for("camera.snapshot", robot=cam.robot, camera=cam.camera),
                        page=package.page_url("live")))


def _camera_or_404(package, robot: str, camera: str) -> cameras.Camera:
    cam = cameras.find(package.robots, robot, camera)
    if cam is None:
        raise not_found(f"camera {robot}/{camera}")
    cameras.ensure_subscribed(cam)
    return cam


def _stopping_event(package) -> threading.Event:
    return _stopping.setdefault(id(package), threading.Event())


def _serve_by_fanout(package, cam, sock, min_interval: float, principal, permission: str) -> Response:
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, MJPEG_SEND_BUFFER)
        sock.sendall((f"HTTP/1.1 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary={BOUNDARY}\r\n"
                      "Cache-Control: no-store\r\nX-Content-Type-Options: nosniff\r\nX-Accel-Buffering: no\r\n"
                      "Connection: close\r\n\r\n").encode())
    except OSError:
        return served_directly()
    writer = mjpeg_fanout.for_camera(cam.link, cam.stream, BOUNDARY)
    viewer = mjpeg_fanout.Viewer(sock, min_interval)
    stopping = _stopping_event(package)
    live = _viewers.setdefault(id(package), set())
    live.add(viewer)
    writer.add(viewer)
    try:
        while not viewer.done.wait(RECHECK_S):
            if stopping.is_set() or not still_valid(principal, permission):
                break  # the dashboard stops; or logged out, revoked or expired: the stream ends
    finally:
        live.discard(viewer)
        viewer.stop(writer)
        sock.setblocking(True)
        try:
            sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
    return served_directly()


def create_blueprint(package) -> ApiBlueprint:
    api = ApiBlueprint("camera", __name__)
    view = package.permission("view")

    @api.get("/cameras", permission=view, response=list[CameraInfo], summary="Every camera of every robot")
    def list_cameras():
        return [_describe(package, c) for c in cameras.all_cameras(package.robots)]

    @api.get("/<robot>/<camera>/snapshot", permission=view, summary="The newest frame as a JPEG image",
             description="The original JPEG bytes; X-Capture-Time carries the capture stamp (agent clock).")
    def snapshot(robot: str, camera: str):
        cam = _camera_or_404(package, robot, camera)
        frame = cam.link.latest.get(cam.stream) or cam.link.wait_newer(cam.stream, -1, 2.0)
        if frame is None:
            raise Unavailable(f"camera {cam.id} has sent no frame yet", code="no_frame")
        return Response(frame.payload, mimetype="image/jpeg",
                        headers={"X-Capture-Time": f"{frame.stamp:.6f}", "Cache-Control": "no-store"})

    @api.get("/<robot>/<camera>/mjpeg", permission=view, query=StreamQuery,
             summary="Live MJPEG stream (multipart/x-mixed-replace) for <img>",
             description="Each part is the newest frame when the client is ready for one; "
                         "?fps= caps the rate, ?width= asks for a smaller (re-encoded) stream.")
    def mjpeg(robot: str, camera: str, query: StreamQuery):
        cam = _camera_or_404(package, robot, camera)
        min_interval = 1.0 / query.fps if query.fps else 0.0
        viewer = current_principal._get_current_object()
        sock = client_socket()
        if sock is not None and not query.width:  # the original bytes: one writer serves all viewers
            return _serve_by_fanout(package, cam, sock, min_interval, viewer, view)
        if sock is not None:  # a small send buffer: a slow viewer waits for the newest frame, not a backlog
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, MJPEG_SEND_BUFFER)
            except OSError:
                pass

        stopping = _stopping_event(package)

        def parts():
            seq, last_sent, checked = -1, 0.0, time.monotonic()
            while not stopping.is_set():
                wait_until_delivered(sock)  # the next frame is the newest once the viewer has this one
                frame = cam.link.wait_newer(cam.stream, seq, timeout=0.5)  # short: the stop is seen soon
                now = time.monotonic()
                if now - checked >= RECHECK_S:
                    checked = now
                    if not still_valid(viewer, view):
                        return  # logged out, revoked or expired: the stream ends
                if frame is None:
                    continue
                if min_interval and now - last_sent < min_interval:
                    time.sleep(min_interval - (now - last_sent))
                    frame = cam.link.latest.get(cam.stream) or frame  # the newest after the pause
                seq, last_sent = frame.seq, time.monotonic()
                jpeg = cameras.downscale(frame.payload, query.width) if query.width else frame.payload
                # one write per part (each yield costs a chunk header and syscalls)
                yield b"".join(((f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n"
                                 f"X-Capture-Time: {frame.stamp:.6f}\r\n\r\n").encode(), jpeg, b"\r\n"))

        return Response(stream_with_context(parts()), mimetype=f"multipart/x-mixed-replace; boundary={BOUNDARY}",
                        headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"}, direct_passthrough=True)

    return api


class CameraNamespace(PackageNamespace):
    """``watch`` {camera: "robot/camera", max_fps?}: the server emits ``frame`` events
    {camera, seq, stamp, clock_offset, data} one at a time, each after the client's
    acknowledgement of the previous one, always the newest frame."""

    def __init__(self, package):
        super().__init__("/camera")
        self.pkg = package
        self._watchers: dict[tuple[str, str], threading.Event] = {}
        self._lock = threading.Lock()

    @require("camera.view")
    def on_watch(self, data=None):
        if not isinstance(data, dict) or not isinstance(data.get("camera"), str) or "/" not in data["camera"]:
            raise Invalid("give camera: 'robot/camera'")
        max_fps = data.get("max_fps")
        if max_fps is not None and (not isinstance(max_fps, (int, float)) or isinstance(max_fps, bool) or not 0 < max_fps <= 60):
            raise Invalid("max_fps must be in (0, 60]")
        robot, camera = data["camera"].split("/", 1)
        cam = cameras.find(self.pkg.robots, robot, camera)
        if cam is None:
            raise NotFound(f"no camera {data['camera']}")
        cameras.ensure_subscribed(cam)
        sid, key = request.sid, (request.sid, cam.id)
        with self._lock:
            if key in self._watchers and not self._watchers[key].is_set():
                return {"ok": True, "camera": cam.id}  # already watching
            stop = threading.Event()
            self._watchers[key] = stop
        min_interval = 1.0 / max_fps if max_fps else 0.0
        channel = direct_channel(self.namespace, sid)
        if channel is not None:  # a WebSocket in this process: the camera's one writer serves it
            writer = socket_fanout.for_camera(current_app._get_current_object(), cam, self.namespace)
            writer.add(socket_fanout.Watcher(channel, socket_principal(), "camera.view", stop, min_interval))
        else:
            self.socketio.start_background_task(self._send_loop, current_app._get_current_object(), sid, cam, stop,
                                                min_interval, socket_principal())
        return {"ok": True, "camera": cam.id}

    @require("camera.view")
    def on_unwatch(self, data=None):
        camera = data.get("camera") if isinstance(data, dict) else None
        with self._lock:
            for key in [k for k in self._watchers if k[0] == request.sid and (camera is None or k[1] == camera)]:
                self._watchers.pop(key).set()
        return {"ok": True}

    def disconnected(self) -> None:
        with self._lock:
            for key in [k for k in self._watchers if k[0] == request.sid]:
                self._watchers.pop(key).set()

    def _send_loop(self, app, sid, cam, stop: threading.Event, min_interval: float, principal) -> None:
        seq, last, checked = -1, 0.0, time.monotonic()
        acked = threading.Event()
        acked.set()
        while not stop.is_set():
            if time.monotonic() - checked >= RECHECK_S:
                checked = time.monotonic()
                with app.app_context():
                    if not still_valid(principal, "camera.view"):
                        break  # logged out, revoked or expired
            if not acked.wait(timeout=2.0):
                acked.set()  # a lost acknowledgement must not stall the stream forever
            frame = cam.link.wait_newer(cam.stream, seq, timeout=1.0)
            if frame is None or stop.is_set():
                continue
            if min_interval:
                wait = min_interval - (time.monotonic() - last)
                if wait > 0 and stop.wait(wait):
                    break
                frame = cam.link.latest.get(cam.stream) or frame
            seq, last = frame.seq, time.monotonic()
            acked.clear()
            self.socketio.emit("frame", {"camera": cam.id, "seq": frame.seq, "stamp": frame.stamp,
                                         "clock_offset": cam.link.clock_offset(), "data": frame.payload},
                               to=sid, namespace=self.namespace, callback=lambda *a: acked.set())


@hookimpl
def dashboard_setup(package):
    package.add_blueprint(create_blueprint(package))
    package.add_namespace(CameraNamespace(package))


@hookimpl
def dashboard_shutdown(package):
    _stopping_event(package).set()
    for viewer in list(_viewers.get(id(package), ())):
        viewer.close()  # its request thread sees it at once


@hookimpl
def dashboard_page_context(package, page):
    return {"cameras": [_describe(package, c) for c in cameras.all_cameras(package.robots)]}
