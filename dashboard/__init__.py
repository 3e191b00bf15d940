"""robot-dashboard: a browser-based robot dashboard and IDE gateway (a small web CMS core)."""

__version__ = "0.1.0"
