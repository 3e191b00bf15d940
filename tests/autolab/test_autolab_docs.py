"""docs/autolab.md names every route and setting the package has."""

import re
import sys

from helpers import ROOT

sys.path.insert(0, str(ROOT / "packages"))
from autolab.hooks import Settings  # noqa: E402

DOC = (ROOT / "docs" / "autolab.md").read_text()


def test_every_route_is_documented(app):
    missing = []
    for rule in app.url_map.iter_rules():
        if rule.rule.startswith("/api/autolab/"):
            path = re.sub(r"<(?:\w+:)?(\w+)>", r"<\1>", rule.rule).replace("<job_id>", "<id>")
            for method in rule.methods - {"HEAD", "OPTIONS"}:
                if f"`{method} {path}`" not in DOC:
                    missing.append(f"{method} {path}")
    assert missing == []


def test_every_setting_is_documented():
    assert [f for f in Settings.model_fields if f"`{f}`" not in DOC] == []
