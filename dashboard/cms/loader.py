"""Finding and loading packages: bundled ``packages/``, installed distributions (entry point
group ``robot_dashboard.packages``) and the data dir's packages folder. A package that cannot be
loaded is recorded with its error and skipped; the dashboard always starts."""

from __future__ import annotations

import ast
import importlib
import importlib.machinery
import sys
import tomllib
import traceback
import types
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path

from pydantic import ValidationError

from .. import __version__
from ..paths import BUNDLED_PACKAGES_DIR
from .manifest import Manifest

MANIFEST_FILE = "package.toml"
ENTRY_POINT_GROUP = "robot_dashboard.packages"
MODULE_ROOT = "robot_dashboard_packages"


@dataclass
class Candidate:
    folder: Path
    source: str  # "bundled" | "installed" | "folder"
    module: types.ModuleType | None = None  # installed packages are already importable


@dataclass
class Broken:
    """A package that could not even be read; shown on the admin Packages page."""

    id: str
    folder: Path
    source: str
    error: str
    state: str = "error"

    def describe(self) -> dict:
        return {"id": self.id, "name": self.id, "version": "", "description": "", "source": self.source,
                "state": self.state, "error": self.error, "folder": str(self.folder),
                "permissions": [], "pages": [], "conditions": [], "requires": [], "has_settings": False}


def discover(packages_dir: Path | None, safe_mode: bool, extra_dirs: list[Path] = ()) -> tuple[list[Candidate], list[Broken]]:
    found = [Candidate(d, "bundled") for d in _folders(BUNDLED_PACKAGES_DIR)]
    broken: list[Broken] = []
    if safe_mode:
        return found, broken
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            module = ep.load()
            found.append(Candidate(Path(module.__file__).resolve().parent, "installed", module))
        except Exception as exc:  # a broken distribution must not stop the dashboard
            broken.append(Broken(ep.name, Path(ep.value), "installed", f"cannot import {ep.value}: {exc!r}"))
    for d in [packages_dir, *extra_dirs]:
        if d is not None:
            found.extend(Candidate(f, "folder") for f in _folders(d))
    return found, broken


def _folders(root: Path) -> list[Path]:
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if p.is_dir() and (p / MANIFEST_FILE).is_file())


def read_manifest(folder: Path) -> Manifest:
    """Parse and validate ``package.toml``; raises ValueError with a readable message."""
    path = folder / MANIFEST_FILE
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{MANIFEST_FILE}: cannot read: {exc}") from exc
    try:
        return Manifest.model_validate(data)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '(root)'}: {e['msg']}" for e in exc.errors()
        )
        raise ValueError(f"invalid manifest: {problems}") from exc


def check_compatible(manifest: Manifest) -> None:
    if not manifest.compatible_with(__version__):
        raise ValueError(
            f"incompatible: needs robot-dashboard {manifest.requires_dashboard}, this is {__version__}"
        )


def import_hooks(manifest: Manifest, candidate: Candidate) -> types.ModuleType | None:
    """Import the package's hooks module. Folder packages become ``robot_dashboard_packages.<id>``
    so that their modules can import each other relatively."""
    if candidate.module is not None:
        return candidate.module
    hooks = manifest.hooks or ("hooks" if (candidate.folder / "hooks.py").is_file() else None)
    if hooks is None:
        return None
    if MODULE_ROOT not in sys.modules:
        root = types.ModuleType(MODULE_ROOT)
        root.__path__ = []
        sys.modules[MODULE_ROOT] = root
    name = f"{MODULE_ROOT}.{manifest.id}"
    for loaded in [m for m in sys.modules if m == name or m.startswith(name + ".")]:
        del sys.modules[loaded]  # a fresh app (tests, reload) imports the package afresh
    pkg_module = types.ModuleType(name)
    pkg_module.__path__ = [str(candidate.folder)]
    pkg_module.__spec__ = importlib.machinery.ModuleSpec(name, None, is_package=True)
    pkg_module.__spec__.submodule_search_locations = [str(candidate.folder)]
    sys.modules[name] = pkg_module
    return importlib.import_module(f"{name}.{hooks}")


PUBLIC_MODULE = "dashboard.api"
PROJECT_ROOTS = ("dashboard", "robot_agent", "robot_link", "duckietown_map")


def internal_imports(folder: Path) -> list[str]:
    """Where the package's Python files import the project other than ``dashboard.api`` (the rule
    import-linter enforces on the bundled packages, applied to any package's folder)."""
    found = []
    for path in sorted(folder.rglob("*.py")):
        try:
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        except (OSError, SyntaxError, UnicodeDecodeError):
            continue  # importing it reports the problem
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                # ``from dashboard import api`` names the module it imports
                names = [f"{node.module}.{a.name}" for a in node.names] if node.module == "dashboard" \
                    else [node.module]
            else:
                names = []
            for name in names:
                if name.split(".")[0] in PROJECT_ROOTS and name != PUBLIC_MODULE:
                    found.append(f"{path.relative_to(folder)}:{node.lineno}: imports {name}")
    return found


def describe_exception(exc: BaseException) -> str:
    """One line for the Packages page: the exception and where in the package it came from."""
    frames = traceback.extract_tb(exc.__traceback__)
    where = next((f"{Path(f.filename).name}:{f.lineno}" for f in reversed(frames)), "")
    return f"{type(exc).__name__}: {exc}" + (f" (at {where})" if where else "")
