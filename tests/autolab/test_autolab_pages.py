"""In-process: a bad definition file reaches the operator (REST and the Lab page) and loads
nothing; the Lab page's parts per role."""

from __future__ import annotations

from helpers import login


def test_a_bad_definition_file_is_reported_and_loads_nothing(make_app, accounts_for, tmp_path):
    data_dir = tmp_path / "data"
    folder = data_dir / "package-data" / "autolab" / "experiments"
    folder.mkdir(parents=True)
    bad = folder / "broken.toml"
    bad.write_text('id = "broken"\ntitle = "Broken"\nmap = "loop"\nduration_s = "long"\n')
    app = make_app(data_dir=data_dir)
    tokens = accounts_for(app)
    client = app.test_client()
    auth = {"Authorization": f"Bearer {tokens['operator']}"}
    listed = client.get("/api/autolab/experiments", headers=auth)
    assert listed.status_code == 422
    error = listed.get_json()["error"]
    assert error["code"] == "invalid_definitions"
    assert error["details"] == [f"{bad}: duration_s: Input should be a valid number, unable to parse string as a "
                                "number; robots: Field required"]
    submitted = client.post("/api/autolab/jobs", json={"experiment": "lf-loop", "agent": "x"}, headers=auth)
    assert submitted.status_code == 422  # not even the bundled lf-loop while a file is bad
    assert client.get("/api/autolab/jobs", headers=auth).get_json() == []
    login(client, "operator")
    page = client.get("/autolab/lab").get_data(as_text=True)
    assert "Experiment definitions are invalid; none is loaded." in page and str(bad) in page
    bad.unlink()
    assert {e["id"] for e in client.get("/api/autolab/experiments", headers=auth).get_json()} >= {"lf-loop"}


def test_the_run_form_is_for_operators_only(app, accounts):
    from helpers import login as log_in

    for role, has_form in (("viewer", False), ("operator", True)):
        client = app.test_client()
        log_in(client, role)
        page = client.get("/autolab/lab")
        assert page.status_code == 200
        html = page.get_data(as_text=True)
        assert ('id="run-form"' in html) is has_form, role
        assert 'id="estop-all"' in html and 'id="map"' in html
