"""The package manifest model."""

import pytest
from pydantic import ValidationError

from dashboard.cms.manifest import Manifest

BASE = {"id": "demo", "name": "Demo", "version": "1"}


def test_minimal_manifest_and_permission_names():
    m = Manifest.model_validate({**BASE, "permissions": [{"verb": "use"}],
                                 "pages": [{"id": "main", "title": "Main", "permission": "use"}]})
    assert m.permission_name("use") == "demo.use" and m.permission_name("core.view") == "core.view"
    assert m.compatible_with("0.1.0")


@pytest.mark.parametrize("change", [
    {"id": "Demo"}, {"id": "x"}, {"id": "has-dash"}, {"surprise": 1},
    {"requires_dashboard": "not a spec"},
    {"permissions": [{"verb": "use"}, {"verb": "use"}]},
    {"pages": [{"id": "main", "title": "Main", "permission": "undeclared"}]},
    {"pages": [{"id": "main", "title": "M", "permission": "core.view"}, {"id": "main", "title": "M", "permission": "core.view"}]},
    {"pages": [{"id": "main", "title": "M", "permission": "core.view", "menu": {"icon": "<svg>"}}]},
])
def test_invalid_manifests(change):
    with pytest.raises(ValidationError):
        Manifest.model_validate({**BASE, **change})


def test_incompatible_version():
    assert not Manifest.model_validate({**BASE, "requires_dashboard": ">=99"}).compatible_with("0.1.0")
