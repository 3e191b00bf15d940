"""``shout`` is broadcast to every client of ``/relay`` as ``heard``, with the process id of the
dashboard process that handled it."""

import os

from dashboard.api import PackageNamespace, hookimpl, require


class RelayNamespace(PackageNamespace):
    def __init__(self, package):
        super().__init__(f"/{package.id}")
        self.pkg = package

    @require("relay.use")
    def on_shout(self, data):
        text = data.get("text") if isinstance(data, dict) else None
        if not isinstance(text, str) or not 0 < len(text) <= 100:
            return {"ok": False, "error": {"code": "invalid", "message": "text: 1-100 characters", "status": 422}}
        self.pkg.emit("heard", {"text": text, "pid": os.getpid()})
        return {"ok": True, "pid": os.getpid()}

    @require("relay.use")
    def on_whoami(self, data=None):
        return {"ok": True, "pid": os.getpid()}


@hookimpl
def dashboard_setup(package):
    package.add_namespace(RelayNamespace(package))
