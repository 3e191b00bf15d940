"""gunicorn's master process of ``dashboard serve``, in an interpreter of its own.

``dashboard.server.serve`` validates the configuration in the command's process, then execs
``python -P .../dashboard/server_master.py FD``: FD is an unlinked file holding gunicorn's
options and the pickled configuration. This process imports gunicorn and ``dashboard.server``
only (not click, pydantic or the app); the forked worker builds the app."""

import os
import sys

if __name__ == "__main__":
    if len(sys.argv) != 2 or not sys.argv[1].isdigit():
        sys.exit("usage: python -P server_master.py FD (started by `dashboard serve`)")
    # the dashboard this file belongs to, the one that exec'd it: where the command found it
    # (already on sys.path when installed; first, as the working directory was, in a checkout)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if root not in sys.path:
        sys.path.insert(0, root)
    from dashboard.server import run_master

    run_master(int(sys.argv[1]))
