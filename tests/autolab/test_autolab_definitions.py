"""Experiment definitions: the bundled ones load; a bad file is reported with its path, the
field and the reason, and nothing of that load is used."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from helpers import ROOT

sys.path.insert(0, str(ROOT / "packages"))
from autolab import definitions  # noqa: E402  (a package module, imported for its pure logic)

GOOD = (definitions.BUNDLED_DIR / "lf-loop.toml").read_text()


def write(folder: Path, name: str, text: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


def test_the_bundled_experiments_load():
    found = definitions.load_all([definitions.BUNDLED_DIR])
    assert {"lf-loop", "lf-passive"} <= set(found)
    loop, passive = found["lf-loop"], found["lf-passive"]
    assert loop.map == "loop" and loop.duration_s == 30 and len(loop.robots) == 1
    assert [r.role.value for r in passive.robots] == ["active", "passive", "passive"]
    assert all(r.passive_behaviour == "parked" for r in passive.robots[1:])
    assert [m.metric for m in loop.scoring][:2] == ["driven_lanedir_consec", "survival_time"]
    assert loop.time_limit_s == 30


@pytest.mark.parametrize("change, field, reason", [
    (lambda t: t.replace("duration_s = 30", "duration_s = -1"), "duration_s", "greater than 0"),
    (lambda t: t.replace('role = "active"', 'role = "driver"'), "robots.0.role", "'active' or 'passive'"),
    (lambda t: t.replace("x = 1.4625", 'x = "left"'), "robots.0.pose.x", "valid number"),
    (lambda t: t + "\ncolour = 'red'\n", "colour", "Extra inputs are not permitted"),
    (lambda t: t.replace('direction = "higher"', 'direction = "up"', 1), "scoring.0.direction", "'higher' or 'lower'"),
    (lambda t: t.replace('role = "active"', 'role = "passive"'), "robots", "at least one robot must be active"),
    (lambda t: t.replace("not_moving_s = 10", "not_moving_s = 0"), "termination.not_moving_s", "greater than 0"),
    (lambda t: t.replace('id = "lf-loop"', 'id = "other"'), "id", "must be the file's name"),
    (lambda t: t.replace("[termination]", "[termination"), "(file)", "not valid TOML"),
])
def test_a_bad_file_names_the_file_the_field_and_the_reason(tmp_path, change, field, reason):
    path = write(tmp_path, "lf-loop", change(GOOD))
    with pytest.raises(definitions.DefinitionError) as err:
        definitions.load_file(path)
    message = str(err.value)
    assert message.startswith(f"{path}: ") and f"{field}: " in message and reason in message, message


def test_one_bad_file_loads_nothing(tmp_path):
    write(tmp_path, "good-one", GOOD.replace('id = "lf-loop"', 'id = "good-one"'))
    bad = write(tmp_path, "bad-one", GOOD.replace('id = "lf-loop"', 'id = "bad-one"').replace("map = \"loop\"", ""))
    with pytest.raises(definitions.DefinitionsInvalid) as err:
        definitions.load_all([definitions.BUNDLED_DIR, tmp_path])
    assert err.value.errors == [f"{bad}: map: Field required"]


def test_an_id_may_not_be_defined_twice(tmp_path):
    twin = write(tmp_path, "lf-loop", GOOD)
    with pytest.raises(definitions.DefinitionsInvalid) as err:
        definitions.load_all([definitions.BUNDLED_DIR, tmp_path])
    assert err.value.errors[0].startswith(f"{twin}: id: 'lf-loop' is already defined by ")


def test_the_schema_is_published_and_matches_the_docs():
    schema = definitions.json_schema()
    assert schema["title"] == "Autolab experiment definition"
    assert set(schema["required"]) >= {"id", "title", "map", "duration_s", "robots"}
    documented = (ROOT / "docs" / "autolab-experiment.schema.json").read_text()
    assert json.loads(documented) == json.loads(json.dumps(schema)), \
        "docs/autolab-experiment.schema.json is stale: dashboard autolab experiments schema > it"
