"""Where the shell's templates, static files and the bundled packages live.

In a source checkout (or an editable install) they are the top-level folders of the project;
in a wheel they travel inside the ``dashboard`` package under ``_data`` (see pyproject.toml).
"""

from pathlib import Path

_HERE = Path(__file__).resolve().parent
_INSTALLED = _HERE / "_data"
_ROOT = _INSTALLED if _INSTALLED.is_dir() else _HERE.parent

TEMPLATES_DIR = _ROOT / "templates"
STATIC_DIR = _ROOT / "static"
BUNDLED_PACKAGES_DIR = _ROOT / "packages"
