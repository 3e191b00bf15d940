"""A small robot's memory (issue 18): a started dashboard with every bundled package has not
loaded what only some requests need: numpy and duckietown_map (the Autolab console's metrics,
~15 MiB) and PyJWT (LTI launches and the tool's key; with cryptography ~8 MiB more). The
tool's key is read or made when it is first used, and is the same key for a second reader."""

import json
import subprocess
import sys

import jwt
from helpers import ROOT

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


def _keys_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("lti_keys", ROOT / "packages" / "lti" / "keys.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_tool_key_is_made_on_first_use_and_signs_what_its_jwks_verifies(tmp_path):
    keys = _keys_module()
    key = keys.ToolKey.load_or_create(tmp_path)
    assert not (tmp_path / keys.KEY_FILE).exists()  # nothing yet: a dashboard no course uses
    jwks = key.jwks()
    path = tmp_path / keys.KEY_FILE
    assert path.exists() and path.stat().st_mode & 0o777 == 0o600
    token = key.sign({"sub": "tool", "aud": "platform"})
    public = jwt.PyJWKSet.from_dict(jwks)[key.kid].key
    assert jwt.decode(token, public, algorithms=["RS256"], audience="platform")["sub"] == "tool"
    assert jwt.get_unverified_header(token)["kid"] == key.kid
    again = keys.ToolKey.load_or_create(tmp_path)  # another process, or a restart: the same key
    assert again.kid == key.kid and again.jwks() == jwks
