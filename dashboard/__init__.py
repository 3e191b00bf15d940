"""robot-dashboard: a browser-based robot dashboard and IDE gateway (a small web CMS core)."""

from robot_link import __version__  # noqa: F401  (one version for the project, kept there)
