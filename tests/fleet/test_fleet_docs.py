"""docs/fleet.md names what the package has: every setting, the route, the permission."""

import tomllib

from helpers import ROOT

from packages.fleet.hooks import Settings


def test_fleet_doc_lists_every_setting_route_and_permission():
    doc = (ROOT / "docs" / "fleet.md").read_text()
    assert [f for f in Settings.model_fields if f"`{f}`" not in doc] == []
    assert "`GET /api/fleet/robots`" in doc
    manifest = tomllib.loads((ROOT / "packages" / "fleet" / "package.toml").read_text())
    for permission in manifest["permissions"]:
        assert f"`fleet.{permission['verb']}`" in doc
        assert all(f"`{role}`" in doc for role in permission["roles"])
    assert "docs/fleet.md" in (ROOT / "README.md").read_text()
