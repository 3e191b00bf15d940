"""The LTI tool's key is one per installation, kept in the database every process shares
(packages/lti/keys.py, store.py): processes on one real PostgreSQL or one SQLite file publish
the same kid and JWKS, processes making it at once end with one key, and the ``tool-key.pem``
of an older installation is imported with its kid."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import subprocess
import sys
import textwrap
import threading

import jwt
import pytest
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric import rsa
from helpers import ROOT
from sqlalchemy import text

from dashboard.storage import Database, migrate

LTI = ROOT / "packages" / "lti"
pytestmark = pytest.mark.timeout(300)


def _load(path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


keys = _load(LTI / "keys.py", "lti_keys_shared")
lti_store = _load(LTI / "store.py", "lti_store_shared")




def _handles(url: str, n: int) -> list[Database]:
    handles = [Database(url) for _ in range(n)]
    migrate(handles[0], "lti", lti_store.MIGRATIONS)
    return handles


def _rows(db: Database) -> list:
    with db.read() as conn:
        return conn.execute(text("SELECT kid, origin FROM lti_tool_key")).all()


def _verified(token: str, jwks: dict) -> dict:
    kid = jwt.get_unverified_header(token)["kid"]
    return jwt.decode(token, jwt.PyJWKSet.from_dict(jwks)[kid].key, algorithms=["RS256"], audience="platform")


# Each process: its own Database and Store on the URL, migrates, says it is ready, waits for
# "go" (all of them at once on an empty database), then uses the key for the first time.
PROCESS = """
import json, sys
sys.path.insert(0, {lti!r})
from pathlib import Path
from dashboard.storage import Database, migrate
import keys, store
db = Database({url!r})
migrate(db, "lti", store.MIGRATIONS)
key = keys.ToolKey(store.Store(db), legacy_file=Path({folder!r}) / keys.KEY_FILE)
print("ready", flush=True)
sys.stdin.readline()
token = key.sign({{"sub": "tool", "aud": "platform"}})
print(json.dumps({{"kid": key.kid, "jwks": key.jwks(), "token": token}}), flush=True)
db.dispose()
"""


def _processes(url: str, folders: list) -> list[dict]:
    procs = [subprocess.Popen([sys.executable, "-c", PROCESS.format(lti=str(LTI), url=url, folder=str(f))],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for f in folders]
    try:
        for p in procs:
            assert p.stdout.readline().strip() == "ready", p.stderr.read()
        for p in procs:  # all of them ready: now at once
            p.stdin.write("go\n")
            p.stdin.flush()
        results = [p.communicate(timeout=120) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    assert all(p.returncode == 0 for p in procs), [err for _, err in results]
    return [json.loads(out.strip().splitlines()[-1]) for out, _ in results]


def test_processes_on_one_database_starting_at_once_publish_one_key(url, tmp_path):
    folders = [tmp_path / name for name in "abc"]  # each its own data dir, none with a key file
    for folder in folders:
        folder.mkdir()
    got = _processes(url, folders)
    assert len({g["kid"] for g in got}) == 1 and all(g["jwks"] == got[0]["jwks"] for g in got)
    jwks = got[0]["jwks"]
    assert [k["kid"] for k in jwks["keys"]] == [got[0]["kid"]]
    assert not {"d", "p", "q", "dp", "dq", "qi"} & set(jwks["keys"][0])  # the public half only
    for g in got:  # what any process signed, the JWKS of any process verifies
        assert _verified(g["token"], jwks)["sub"] == "tool"
    db = Database(url)
    assert _rows(db) == [(got[0]["kid"], "generated")]
    assert not any((f / keys.KEY_FILE).exists() for f in folders)  # nothing in a process's data dir
    again = keys.ToolKey(lti_store.Store(db))  # a restart, or a process started later
    assert again.kid == got[0]["kid"] and again.jwks() == jwks
    db.dispose()


class _AtOnce:
    """A real store whose first uses all find no key, and store theirs at the same moment: the
    race of processes starting together, every time."""

    def __init__(self, store, barrier: threading.Barrier):
        self.store, self.barrier, self.first = store, barrier, True

    def tool_key(self, private: bool = False):
        if self.first:
            self.first = False
            return None
        return self.store.tool_key(private)

    def keep_tool_key(self, *args):
        self.barrier.wait(60)
        return self.store.keep_tool_key(*args)


def test_first_uses_that_all_make_a_key_at_once_end_with_the_one_stored(url):
    handles = _handles(url, 4)
    barrier = threading.Barrier(len(handles))
    tool_keys = [keys.ToolKey(_AtOnce(lti_store.Store(h), barrier)) for h in handles]
    got, errors = [], []

    def use(key):
        try:
            got.append((key.kid, key.jwks(), key.sign({"sub": "tool", "aud": "platform"})))
        except Exception as exc:  # an insert that lost the race must not fail
            errors.append(exc)

    threads = [threading.Thread(target=use, args=(k,)) for k in tool_keys]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert errors == [] and len(got) == 4
    assert len({kid for kid, _, _ in got}) == 1 and all(j == got[0][1] for _, j, _ in got)
    for _, _, token in got:
        assert _verified(token, got[0][1])["sub"] == "tool"
    assert _rows(handles[0]) == [(got[0][0], "generated")]
    for h in handles:
        h.dispose()


def _old_key_file(folder):
    """A ``tool-key.pem`` as the dashboard wrote it before the key was shared, and its kid."""
    key = rsa.generate_private_key(public_exponent=65537, key_size=2048)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "tool-key.pem"
    path.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                       serialization.NoEncryption()))
    der = key.public_key().public_bytes(serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo)
    return key, hashlib.sha256(der).hexdigest()[:16]


def test_an_older_installation_s_key_file_is_imported_with_its_kid(url, tmp_path):
    old, kid = _old_key_file(tmp_path / "a")
    _, other_kid = _old_key_file(tmp_path / "c")
    [db] = _handles(url, 1)
    key = keys.ToolKey(lti_store.Store(db), legacy_file=tmp_path / "a" / keys.KEY_FILE)
    assert key.kid == kid
    token = key.sign({"sub": "tool", "aud": "platform"})
    assert jwt.decode(token, old.public_key(), algorithms=["RS256"], audience="platform")["sub"] == "tool"
    assert _rows(db) == [(kid, f"imported from {tmp_path / 'a' / keys.KEY_FILE}")]
    # the other processes: one without a file, one with another (its own old key): the stored one
    got = _processes(url, [tmp_path / "b", tmp_path / "c"])
    assert {g["kid"] for g in got} == {kid} and other_kid != kid
    for g in got:
        assert g["jwks"] == key.jwks() and _verified(g["token"], key.jwks())["sub"] == "tool"
    assert len(_rows(db)) == 1
    db.dispose()


def test_publishing_the_stored_jwks_loads_neither_pyjwt_nor_cryptography_s_primitives(tmp_path):
    url = f"sqlite:///{tmp_path / 'd.db'}"
    [db] = _handles(url, 1)
    made = keys.ToolKey(lti_store.Store(db)).jwks()  # the first use makes it
    db.dispose()
    script = textwrap.dedent(f"""
        import json, sys
        sys.path.insert(0, {str(LTI)!r})
        from dashboard.storage import Database
        import keys, store
        key = keys.ToolKey(store.Store(Database({url!r})))
        print(json.dumps([key.jwks(), sorted(m for m in ("jwt", "cryptography.hazmat") if m in sys.modules)]))
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout.strip().splitlines()[-1]) == [made, []]


def test_two_dashboards_on_one_database_serve_one_jwks_the_old_key_file_s(make_app, tmp_path):
    """The real apps (the LTI package's Tool and its /lti/jwks.json): A, upgraded, has the key
    file of before; B, a data dir of its own on the same database, serves A's old key."""
    url = f"sqlite:///{tmp_path / 'shared.db'}"
    old, kid = _old_key_file(tmp_path / "a" / "package-data" / "lti")
    a = make_app(data_dir=tmp_path / "a", database_url=url)
    b = make_app(data_dir=tmp_path / "b", database_url=url)
    served = [app.test_client().get("/lti/jwks.json") for app in (a, b)]
    assert [r.status_code for r in served] == [200, 200] and served[0].json == served[1].json
    assert [k["kid"] for k in served[1].json["keys"]] == [kid]
    assert jwt.PyJWKSet.from_dict(served[1].json)[kid].key.public_numbers() == old.public_key().public_numbers()
    assert not (tmp_path / "b" / "package-data" / "lti" / keys.KEY_FILE).exists()


def test_a_broken_old_key_file_is_named_and_no_key_is_made_in_its_place(tmp_path):
    [db] = _handles(f"sqlite:///{tmp_path / 'd.db'}", 1)
    broken = tmp_path / keys.KEY_FILE
    broken.write_text("-----BEGIN PRIVATE KEY-----\nnot a key\n-----END PRIVATE KEY-----\n")
    with pytest.raises(ValueError, match="tool-key.pem: not a readable private key"):
        keys.ToolKey(lti_store.Store(db), legacy_file=broken).jwks()
    assert _rows(db) == []  # the platforms' kid is not silently replaced
    broken.unlink()  # moved away, as the message says: a new key
    assert keys.ToolKey(lti_store.Store(db), legacy_file=broken).kid == _rows(db)[0][0]
    db.dispose()
