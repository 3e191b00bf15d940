"""A small robot's memory (issue 18): a started dashboard with every bundled package has not
loaded what only some requests need: numpy and duckietown_map (the Autolab console's metrics,
~15 MiB) and PyJWT (LTI launches and the tool's key; with cryptography ~8 MiB more). The
tool's key is read or made when it is first used, and is the same key for a second reader.

Started as gunicorn's worker starts it (dashboard/server.py: the validated configuration
handed over pickled, not read again), it has not loaded pydantic-settings and python-dotenv
(~5 MiB: only ``load_config`` needs them), PyYAML (LTI exercises, read when a course opens
one), nor, on a machine without a Docker engine, the Docker SDK (the IDE's orphan cleanup)."""

import json
import os
import pickle
import subprocess
import sys

import jwt
from helpers import ROOT

from dashboard.config import load_config

STARTED = """
import json, sys, tempfile
from dashboard.app import create_app
from dashboard.config import load_config
from dashboard.state import EXTENSION
app = create_app(load_config(tempfile.mkdtemp()))
active = [p.id for p in app.extensions[EXTENSION].registry.active()]
assert {"autolab", "lti", "diagnostics", "camera"} <= set(active), active
print(json.dumps(sorted(m for m in ("numpy", "duckietown_map", "jwt", "cv2", "rerun") if m in sys.modules)))
"""


def test_a_started_dashboard_with_every_package_has_not_loaded_numpy_or_pyjwt():
    result = subprocess.run([sys.executable, "-c", STARTED], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout.strip().splitlines()[-1]) == []


AS_THE_WORKER = """
import json, pickle, sys
from dashboard.app import create_app
from dashboard.state import EXTENSION
config = pickle.loads(sys.stdin.buffer.read())
app = create_app(config)
active = [p.id for p in app.extensions[EXTENSION].registry.active()]
assert {"autolab", "lti", "diagnostics", "camera", "ide"} <= set(active), active
print(json.dumps(sorted(m for m in sys.argv[1:] if m in sys.modules)))
"""


def test_a_dashboard_started_as_the_worker_has_not_loaded_the_config_loaders_yaml_or_docker(tmp_path):
    lazy = ["pydantic_settings", "dotenv", "yaml", "numpy", "jwt"]
    env = {k: v for k, v in os.environ.items() if k != "DOCKER_HOST"}
    if not os.path.exists("/var/run/docker.sock"):  # no engine here: the SDK is not needed to know it
        lazy.append("docker")
    config = pickle.dumps(load_config(tmp_path))
    result = subprocess.run([sys.executable, "-c", AS_THE_WORKER, *lazy, "pydantic", "flask"], input=config,
                            capture_output=True, timeout=120, cwd=ROOT, env=env)
    assert result.returncode == 0, result.stderr.decode()
    assert json.loads(result.stdout.decode().strip().splitlines()[-1]) == ["flask", "pydantic"]  # the check sees


def _lti_module(name: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"lti_{name}", ROOT / "packages" / "lti" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_tool_key_is_made_on_first_use_and_signs_what_its_jwks_verifies(tmp_path):
    from dashboard.storage import Database, migrate

    keys, store = _lti_module("keys"), _lti_module("store")
    db = Database(f"sqlite:///{tmp_path / 'd.db'}")
    migrate(db, "lti", store.MIGRATIONS)
    key = keys.ToolKey(store.Store(db))
    assert store.Store(db).tool_key() is None  # nothing yet: a dashboard no course uses
    jwks = key.jwks()
    token = key.sign({"sub": "tool", "aud": "platform"})
    public = jwt.PyJWKSet.from_dict(jwks)[key.kid].key
    assert jwt.decode(token, public, algorithms=["RS256"], audience="platform")["sub"] == "tool"
    assert jwt.get_unverified_header(token)["kid"] == key.kid
    again = keys.ToolKey(store.Store(db))  # another process, or a restart: the same key (tests/lti/test_lti_tool_key.py)
    assert again.kid == key.kid and again.jwks() == jwks
    db.dispose()


NO_ENGINE = """
import importlib, importlib.util, json, logging, sys, types
spec = importlib.util.spec_from_file_location("ide_runners", sys.argv[1] + "/__init__.py",
                                              submodule_search_locations=[sys.argv[1]])
sys.modules["ide_runners"] = runners = importlib.util.module_from_spec(spec)
spec.loader.exec_module(runners)
docker_runner = importlib.import_module("ide_runners.docker")
default = docker_runner.DEFAULT_SOCKET
docker_runner.DEFAULT_SOCKET = sys.argv[2]  # this machine may run an engine; a robot without one has no socket
runner = docker_runner.DockerRunner("install", lambda: types.SimpleNamespace(docker_url=None), logging.getLogger())
try:
    runner.client
    raise SystemExit("no engine, and yet a client")
except runners.RunnerUnavailable as exc:
    message = str(exc)
loaded = "docker" in sys.modules
import docker.constants
print(json.dumps({"message": message, "sdk_loaded": loaded, "default": default,
                  "sdk_default": docker.constants.DEFAULT_UNIX_SOCKET}))
"""


def test_without_a_docker_engine_the_ide_says_so_without_loading_the_sdk(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "DOCKER_HOST"}
    result = subprocess.run([sys.executable, "-c", NO_ENGINE, str(ROOT / "packages" / "ide" / "runners"),
                             str(tmp_path / "docker.sock")], capture_output=True, text=True, timeout=60, env=env)
    assert result.returncode == 0, result.stderr
    got = json.loads(result.stdout.strip().splitlines()[-1])
    assert not got["sdk_loaded"]
    assert "no Docker engine answers" in got["message"] and "set the IDE runner to 'local'" in got["message"]
    # the socket the SDK itself would try (docker.from_env without DOCKER_HOST): fails loudly if it moves
    assert got["sdk_default"] == "http+unix://" + got["default"]


MASTER = """
import json, sys
from dashboard import server
options = json.loads(sys.argv[1])
application = server._gunicorn_app(options, b"")  # configured as the master has it, not run
application.cfg.worker_class  # the arbiter loads its worker class in the master
print(json.dumps(sorted(m for m in sys.argv[2:] if m in sys.modules)))
"""


def test_gunicorns_master_loads_neither_the_configuration_nor_the_app(tmp_path):
    """The exec'd master (dashboard/server_master.py) imports dashboard.server, gunicorn and its
    worker class only: not pydantic (the Config type is for annotations), click, Flask or SQLAlchemy."""
    from dashboard.server import ServerSettings, gunicorn_options

    options = gunicorn_options(load_config(tmp_path), ServerSettings())
    heavy = ["pydantic", "pydantic_settings", "click", "flask", "sqlalchemy", "dashboard.config", "dashboard.app"]
    result = subprocess.run([sys.executable, "-c", MASTER, json.dumps(options), *heavy, "gunicorn.workers.gthread"],
                            capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout.strip().splitlines()[-1]) == ["gunicorn.workers.gthread"]


BUILT_BY_THE_SERVER = """
import json, pickle, sys
from dashboard import server
config = pickle.loads(sys.stdin.buffer.read())
app, st = server._build(config)  # as gunicorn's worker (and --dev) build it
print(json.dumps(sorted(m for m in sys.argv[1:] if sys.modules.get(m) is not None)))
"""


def test_a_dashboard_built_by_the_server_has_not_loaded_engineios_client_libraries(tmp_path):
    """dashboard/web/socketio_import.py: requests, urllib3 and charset_normalizer (~5 MiB on a
    robot, where the Docker SDK installs them), websocket-client and aiohttp are libraries of
    engine.io's clients only; the server's app has not loaded them (the Docker SDK still can:
    tests/serving/test_library_contracts.py)."""
    clients = ["requests", "urllib3", "charset_normalizer", "websocket", "aiohttp"]
    result = subprocess.run([sys.executable, "-c", BUILT_BY_THE_SERVER, *clients, "engineio", "flask_socketio"],
                            input=pickle.dumps(load_config(tmp_path)), capture_output=True, timeout=120, cwd=ROOT)
    assert result.returncode == 0, result.stderr.decode()
    assert json.loads(result.stdout.decode().strip().splitlines()[-1]) == ["engineio", "flask_socketio"]



SERVING = """
import json, pickle, sys, time
from dashboard import server
config = pickle.loads(sys.stdin.buffer.read())
import threading
app, st = server._build(config)
packages = "robot_dashboard_packages."
console = sys.modules[packages + "autolab.hooks"].consoles["autolab"]
looked, next_job = threading.Event(), console.jobs.next_job
def watched():
    try:
        return next_job()
    finally:
        looked.set()
console.jobs.next_job = watched  # to know when the runner has looked for a job
assert app.test_client().get("/login").status_code == 200  # a viewer's first request starts the lab's runner
assert looked.wait(30), "the runner did not look for a job"
time.sleep(0.2)  # and found none: it waits
idle = sorted(m for m in sys.argv[1:] if packages + m in sys.modules)
with app.app_context():  # first use: loaded now
    console.experiments(), console.agents(), console.metrics
    lti = sys.modules[packages + "lti.hooks"]
    lti.tool_of(next(p for p in st.registry.active() if p.id == "lti")).exercises()
used = sorted(m for m in sys.argv[1:] if packages + m in sys.modules)
print(json.dumps({"idle": idle, "used": used}))
"""


def test_a_serving_dashboard_loads_job_steps_metrics_and_exercise_models_on_first_use(tmp_path):
    """Autolab's runner idles until a job is queued: the steps of a job (workflow.py), the agents,
    the experiment definitions, the recorder and the metrics, tables and reports are loaded when
    first used, not by a started, serving dashboard; likewise LTI's exercise models, checks and
    grade service (a course reading an exercise, a learner's check)."""
    lazy = [f"autolab.{m}" for m in ("workflow", "agents", "definitions", "recorder", "recording", "metrics_service",
                                     "compare", "report", "evaluator")] + ["lti.exercises", "lti.checks", "lti.ags"]
    result = subprocess.run([sys.executable, "-c", SERVING, *lazy], input=pickle.dumps(load_config(tmp_path)),
                            capture_output=True, timeout=120, cwd=ROOT)
    assert result.returncode == 0, result.stderr.decode()
    got = json.loads(result.stdout.decode().strip().splitlines()[-1])
    assert got["idle"] == []
    assert {"autolab.agents", "autolab.definitions", "autolab.metrics_service", "lti.exercises"} <= set(got["used"])
