"""The dashboard's tables on PostgreSQL as on SQLite: migrations that two processes run at once,
atomic read-then-write transactions, every core and package table, and the shared leases."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import textwrap
import threading
import time

import pytest
from helpers import ROOT, PASSWORD, wait_for
from sqlalchemy import text

from dashboard.auth import audit, embed_links, roles, sessions, setup_link, tokens, users
from dashboard.storage import Database, migrate
from dashboard.storage.migrations import current_version
from dashboard.storage.schema import CORE_MIGRATIONS


pytestmark = pytest.mark.timeout(300)


def _load(package: str, name: str):
    spec = importlib.util.spec_from_file_location(f"{package}_{name}_db", ROOT / "packages" / package / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


lease = _load("teleop", "lease")
autolab_store = _load("autolab", "store")
lti_store = _load("lti", "store")


@pytest.fixture
def db(url):
    database = Database(url)
    yield database
    database.dispose()


def test_two_processes_migrating_an_empty_database_at_once_both_succeed_once(url):
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(ROOT / 'packages' / 'autolab')!r})
        from dashboard.auth import roles
        from dashboard.storage import Database, migrate
        from dashboard.storage.schema import CORE_MIGRATIONS
        import store
        db = Database({url!r})
        print(migrate(db, "core", CORE_MIGRATIONS), migrate(db, "autolab", store.MIGRATIONS))
        roles.ensure_builtin_roles(db)
        roles.seed_default_grants(db, {{"x.view": ["viewer"]}})
    """)
    procs = [subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(4)]
    results = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), [err for _, err in results]
    newest = CORE_MIGRATIONS[-1].version
    assert [out.split() for out, _ in results] == [[str(newest), "1"]] * 4
    db = Database(url)
    assert current_version(db, "core") == newest and current_version(db, "autolab") == 1
    assert {r["name"] for r in roles.list_roles(db)} == set(roles.BUILTIN_ROLES)
    assert roles.permissions_of(db, "viewer") == {"x.view"}  # seeded once, not four times
    db.dispose()


def test_core_tables(db):
    migrate(db, "core", CORE_MIGRATIONS)
    roles.ensure_builtin_roles(db)
    ada = users.create_user(db, "ada", PASSWORD, "operator", "Ada")
    with pytest.raises(users.UserError):
        users.create_user(db, "ada", PASSWORD, "viewer")
    assert users.authenticate(db, "ada", PASSWORD)["id"] == ada["id"]
    sid = sessions.create(db, ada["id"], 3600, "127.0.0.1")
    assert sessions.load(db, sid)["name"] == "ada"
    secret, info = tokens.create(db, ada["id"], "operator", "ci", 3600)
    assert tokens.resolve(db, secret)["user"] == "ada" and info["expires_at"] > time.time()
    roles.create_role(db, "tutor", "Helps")
    roles.set_permissions(db, "tutor", ["a.b"], {"a.b"})
    assert roles.permissions_of(db, "tutor") == {"a.b"}
    audit.record(db, "ada", "login", "", ok=True, ip="127.0.0.1", note="x")
    assert audit.recent(db, 5)[0]["action"] == "login"
    grant = embed_links.create(db, "k" * 32, "camera", "view", "viewer", 60, "ada")
    assert grant
    token = setup_link.issue(db)  # no admin yet
    assert setup_link.is_valid(db, token) and setup_link.claim(db, token) and not setup_link.claim(db, token)
    users.remove_user(db, "ada")
    assert sessions.load(db, sid) is None  # its sessions went with it (foreign keys)


def test_autolab_tables_keep_ids_and_times(db):
    migrate(db, "autolab", autolab_store.MIGRATIONS)
    store = autolab_store.Store(db)
    at = 1797318826.123456  # a UNIX time needs 8 bytes: PostgreSQL's REAL would round it by minutes
    first = store.insert_job("exp", "agent", 1, {"d": 1}, {"a": 2}, "ada", at, "queued")
    second = store.insert_job("exp", "agent", 1, {}, {}, "ada", at, "queued")
    assert second == first + 1
    assert store.job(first, full=True)["created_at"] == at
    store.add_step(first, "start", "ok", "", at)
    store.add_episode(first, 1, "ep1", {"bot": {}}, at)
    store.end_episode(first, 1, "done", "finished", "", at + 1)
    assert store.set_job_state(first, "running", "", at, started=True, only_from=("queued",))
    assert not store.set_job_state(first, "running", "", at, only_from=("queued",))
    assert store.episode(first, 1)["ended_at"] == at + 1 and store.steps(first)[0]["at"] == at


class Clock:
    def __init__(self):
        self.now = 1_800_000_000.0

    def __call__(self):
        return self.now


ISSUER = "https://lms.example"


def _platform(store, client_id="tool-1"):
    return store.add_platform(ISSUER, client_id, ["dep-1"], f"{ISSUER}/auth", f"{ISSUER}/token",
                              f"{ISSUER}/jwks", "learner")


def test_lti_tables_keep_a_launch_s_one_time_states_ids_and_times(db):
    """What one LTI launch stores, in the order a launch does it: the registered platform, the
    login's state and nonce (used once, within their time), the launch and its grade, and the
    one-time codes that hand it to a new window."""
    from sqlalchemy.exc import IntegrityError

    assert migrate(db, "lti", lti_store.MIGRATIONS) == len(lti_store.MIGRATIONS)
    clock = Clock()
    clock.now += 0.123456  # a UNIX time needs 8 bytes: PostgreSQL's REAL would round it by minutes
    store = lti_store.Store(db, clock=clock)
    first, second = _platform(store), _platform(store, "tool-2")
    assert second["id"] == first["id"] + 1 and first["created_at"] == clock.now
    assert first["deployment_ids"] == ["dep-1"] and [p["client_id"] for p in store.platforms_of(ISSUER)] == \
        ["tool-1", "tool-2"]
    with pytest.raises(IntegrityError):
        _platform(store)  # one registration per issuer and client id
    assert store.update_platform(first["id"], learner_role="tutor")["learner_role"] == "tutor"

    state, nonce = store.new_login(first["id"], 300, "storage", {"login_hint": "42"})
    late, _ = store.new_login(first["id"], 60, "cookie", {})
    login = store.use_login(state)
    assert (login["platform_id"], login["nonce"], login["binding"], login["params"]) == \
        (first["id"], nonce, "storage", {"login_hint": "42"})
    assert store.use_login(state) is None  # a replayed state
    with pytest.raises(IntegrityError):  # a nonce is never given to two logins
        with db.transaction() as conn:
            conn.execute(text("INSERT INTO lti_logins (state, nonce, platform_id, expires_at) "
                              "VALUES ('other', :n, :p, :e)"), {"n": nonce, "p": first["id"], "e": clock.now + 60})
    clock.now += 60.5
    assert store.use_login(late) is None  # expired half a second ago

    launch_id = store.add_launch(first["id"], "lti-ada", "sub-7", "drive", {"lineitem": f"{ISSUER}/li/1"})
    store.add_launch(second["id"], "lti-bob", "sub-8", "drive", {})
    found = store.launch(launch_id)
    assert (found["user"], found["sub"], found["exercise"], found["ags"], found["created_at"]) == \
        ("lti-ada", "sub-7", "drive", {"lineitem": f"{ISSUER}/li/1"}, clock.now)
    assert store.learner_platform_ids("lti-ada") == [first["id"]]
    store.record_grade(launch_id, 0.75, None)
    assert (store.launch(launch_id)["score"], store.launch(launch_id)["graded_at"]) == (0.75, clock.now)
    assert store.launch("nope") is None

    code = store.new_code("window", {"launch": launch_id}, 30)
    assert store.use_code(code, "deep_link") is None  # a code of another kind
    assert store.use_code(code, "window") == {"launch": launch_id}
    assert store.use_code(code, "window") is None  # used once
    expired = store.new_code("window", {}, 30)
    clock.now += 30.5
    assert store.use_code(expired, "window") is None
    assert store.remove_platform(second["id"]) and not store.remove_platform(second["id"])
    assert [p["id"] for p in store.platforms()] == [first["id"]]


def test_lti_launches_written_before_the_user_column_was_renamed_are_kept(db):
    migrate(db, "lti", lti_store.MIGRATIONS[:2])  # an installation of before the rename
    with db.transaction() as conn:
        conn.execute(text('INSERT INTO lti_launches (id, platform_id, "user", sub, exercise, created_at) '
                          "VALUES ('l1', 1, 'lti-ada', 's', 'drive', 1.5)"))
    assert migrate(db, "lti", lti_store.MIGRATIONS) == len(lti_store.MIGRATIONS)
    store = lti_store.Store(db)
    assert store.launch("l1")["user"] == "lti-ada" and store.learner_platform_ids("lti-ada") == [1]


_stores: list = []


@pytest.fixture(autouse=True)
def _no_heartbeat_outlives_its_test():
    yield
    while _stores:
        _stores.pop().close()


def _leases(db, clock, timeout=30.0):
    """What one dashboard process makes (its own object, the shared database)."""
    store = lease.DatabaseStore(db, clock=clock)
    _stores.append(store)
    return lease.Leases(exists=lambda robot: robot == "bot", timeout_s=lambda: timeout, clock=time.monotonic,
                        wall_clock=clock, store=store)


def test_the_requests_of_a_process_that_died_are_gone_after_the_lease_timeout(db):
    migrate(db, "teleop", lease.MIGRATIONS)
    clock = Clock()
    a, b, c = _leases(db, clock, timeout=5), _leases(db, clock, timeout=5), _leases(db, clock, timeout=5)
    a.acquire("bot", "ada", "sid-a")
    for who, process in (("bob", b), ("cy", c)):
        with pytest.raises(lease.LeaseHeld):
            process.acquire("bot", who, f"sid-{who}")
    for _ in range(4):  # ada drives; both processes that asked are alive (their heartbeats)
        clock.now += 2
        assert a.touch("bot", "sid-a")
        assert b.store.beat() and c.store.beat()
    assert a.view("bot")["requests"] == ["bob", "cy"]
    b.store.close()  # b dies: no heartbeat any more
    for _ in range(3):
        clock.now += 2
        assert a.touch("bot", "sid-a") and c.store.beat()
    assert a.view("bot") == {"holder": "ada", "since": 1_800_000_000.0, "requests": ["cy"]}  # 6 s > 5 s
    assert c.view("bot")["requests"] == ["cy"]
    with pytest.raises(lease.NotAllowed, match="bob has not asked"):
        a.grant("bot", "sid-a", "bob", may_override=False)
    a.grant("bot", "sid-a", "cy", may_override=False)
    assert c.holds("bot", "sid-cy") and a.view("bot")["requests"] == []
    assert not c.store.beat()  # nothing of c waits any more: its heartbeat stops


def test_a_process_that_asked_beats_on_its_own_until_nothing_of_it_waits(db):
    """Real heartbeats (every HEARTBEAT_S): a request outlives the timeout while its process is
    alive, and the heartbeat thread ends once the request is gone."""
    migrate(db, "teleop", lease.MIGRATIONS)
    a, b = (lease.Leases(exists=lambda robot: robot == "bot", timeout_s=lambda: 5.0,
                         store=lease.DatabaseStore(db)) for _ in range(2))
    _stores.extend([a.store, b.store])
    a.acquire("bot", "ada", "sid-a")
    with pytest.raises(lease.LeaseHeld):
        b.acquire("bot", "bob", "sid-b")
    deadline = time.monotonic() + 8  # longer than the timeout: only the heartbeats keep bob's request
    while time.monotonic() < deadline:
        assert a.touch("bot", "sid-a") and a.view("bot")["requests"] == ["bob"]
        time.sleep(0.5)
    assert b.dropped("sid-b") == []
    assert wait_for(lambda: not any(t.name == "teleop-heartbeat" and t.is_alive() for t in threading.enumerate()),
                    10 * lease.HEARTBEAT_S)


def test_a_lease_is_shared_by_processes_through_the_database(db):
    migrate(db, "teleop", lease.MIGRATIONS)
    clock = Clock()
    a, b = _leases(db, clock), _leases(db, clock)
    a.acquire("bot", "ada", "sid-a")
    with pytest.raises(lease.LeaseHeld):
        b.acquire("bot", "bob", "sid-b")
    assert b.holds("bot", "sid-a") and not b.touch("bot", "sid-b")
    assert b.view("bot", "sid-b") == {"holder": "ada", "since": clock.now, "requests": ["bob"], "yours": False}
    assert b.driver_connection("bot") == "sid-a"
    a.grant("bot", "sid-a", "bob", may_override=False)
    assert a.holds("bot", "sid-b") and b.view("bot")["requests"] == []
    assert b.dropped("sid-b") == ["bot"] and a.view("bot")["holder"] is None
    with pytest.raises(lease.NoSuchRobot):
        a.view("ghost")


def test_a_shared_lease_lapses_on_the_shared_clock_and_commands_keep_it(db):
    migrate(db, "teleop", lease.MIGRATIONS)
    clock = Clock()
    a, b = _leases(db, clock), _leases(db, clock)
    a.acquire("bot", "ada", "sid-a")
    for _ in range(40):  # a driver sending commands for 40 s keeps it (written once a second)
        clock.now += 1
        assert a.touch("bot", "sid-a")
    clock.now += 29
    assert b.view("bot")["holder"] == "ada"
    clock.now += 2  # 31 s since the last written command
    assert b.view("bot")["holder"] is None
    b.acquire("bot", "bob", "sid-b")  # the dead process's lease is free
    assert not a.touch("bot", "sid-a")


def test_of_many_concurrent_takes_in_two_processes_exactly_one_wins(db):
    migrate(db, "teleop", lease.MIGRATIONS)
    clock = Clock()
    processes = [_leases(db, clock), _leases(db, clock)]
    won, held, start = [], [], threading.Barrier(8)

    def take(i):
        start.wait()
        try:
            processes[i % 2].acquire("bot", f"user{i}", f"sid-{i}")
            won.append(i)
        except lease.LeaseHeld:
            held.append(i)

    threads = [threading.Thread(target=take, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert len(won) == 1 and len(held) == 7
    assert processes[1].view("bot")["holder"] == f"user{won[0]}"
    assert sorted(processes[0].view("bot")["requests"]) == sorted(f"user{i}" for i in held)


def test_postgres_write_transactions_are_serialized(postgres):
    """The rule the code above relies on: a read-then-write transaction never interleaves with
    another writer (PostgreSQL: the advisory lock every write transaction takes first)."""
    db = Database(postgres.new_database())
    with db.transaction() as conn:
        conn.execute(text("CREATE TABLE counter (n INTEGER NOT NULL)"))
        conn.execute(text("INSERT INTO counter VALUES (0)"))

    def bump():
        for _ in range(20):
            with db.transaction() as conn:
                n = conn.execute(text("SELECT n FROM counter")).scalar_one()
                conn.execute(text("UPDATE counter SET n = :n"), {"n": n + 1})

    threads = [threading.Thread(target=bump) for _ in range(5)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    with db.read() as conn:
        assert conn.execute(text("SELECT n FROM counter")).scalar_one() == 100  # no lost update
    db.dispose()


BUNDLED = sorted(p.name for p in (ROOT / "packages").iterdir() if (p / "package.toml").exists())


@pytest.fixture(scope="module")
def full_app_on_postgres(postgres, tmp_path_factory):
    """A dashboard with every bundled package on an empty PostgreSQL database."""
    from dashboard.app import create_app
    from dashboard.config import load_config

    app = create_app(load_config(tmp_path_factory.mktemp("full"),
                                 database_url=postgres.new_database()))
    st = app.extensions["robot_dashboard"]
    yield st
    st.registry.shutdown()
    st.db.dispose()


@pytest.mark.parametrize("package", BUNDLED)
def test_every_bundled_package_migrates_and_starts_on_postgresql(full_app_on_postgres, package):
    pkg = full_app_on_postgres.registry.packages[package]
    assert pkg.state == "active", pkg.describe()


def test_postgres_reads_are_read_only_and_writes_wait_at_most_the_lock_timeout(postgres):
    from sqlalchemy.exc import DBAPIError, OperationalError

    db = Database(postgres.new_database())
    with db.transaction() as conn:
        conn.execute(text("CREATE TABLE t (n INTEGER)"))
    with pytest.raises(DBAPIError, match="read-only transaction"):
        with db.read() as conn:
            conn.execute(text("INSERT INTO t VALUES (1)"))
    with db.transaction() as conn:  # the connection went back to the pool writable
        conn.execute(text("INSERT INTO t VALUES (1)"))
    held, release = threading.Event(), threading.Event()

    def hold():
        with db.transaction():
            held.set()
            release.wait(20)

    holder = threading.Thread(target=hold)
    holder.start()
    assert held.wait(10)
    started = time.monotonic()
    try:
        with pytest.raises(OperationalError, match="lock timeout"):
            with db.transaction():
                pass
        waited = time.monotonic() - started
    finally:
        release.set()
        holder.join(20)
    assert 4 < waited < 15  # 5 s, like SQLite's busy_timeout
    db.dispose()


def test_the_postgres_change_marker_moves_with_writes_only(postgres):
    """socket_principal reuses a resolved principal while the marker stands still: it must move
    when any process commits a write, and should stand still while only reads run."""
    url = postgres.new_database()
    here, elsewhere = Database(url), Database(url)  # two processes' handles
    with elsewhere.transaction() as conn:
        conn.execute(text("CREATE TABLE t (n INTEGER)"))
    before = here.change_marker()
    assert before is not None
    for _ in range(3):
        with here.read() as conn:
            conn.execute(text("SELECT count(*) FROM t"))
        with elsewhere.transaction() as conn:  # a write transaction that writes nothing
            conn.execute(text("SELECT 1"))
    assert here.change_marker() == before
    with elsewhere.transaction() as conn:
        conn.execute(text("INSERT INTO t VALUES (1)"))
    after = here.change_marker()
    assert after != before
    assert here.change_marker() == after
    here.dispose()
    elsewhere.dispose()


def _count_reads(db) -> list:
    """A list that gets an item for each read transaction ``db`` opens from now on."""
    opened, read = [], db.read

    def counting_read():
        opened.append(1)
        return read()

    db.read = counting_read
    return opened


def test_lease_reads_are_reused_only_while_nothing_was_written(db):
    migrate(db, "teleop", lease.MIGRATIONS)
    clock = Clock()
    a, b = _leases(db, clock), _leases(db, clock)
    opened = _count_reads(db)
    for turn in range(6):  # the lease changes hands through the other process every turn
        driver, other = (a, b) if turn % 2 == 0 else (b, a)
        assert not other.holds("bot", f"sid-{turn}")
        driver.take_over("bot", "ada", f"sid-{turn}")
        assert other.holds("bot", f"sid-{turn}") and other.driver_connection("bot") == f"sid-{turn}"
    assert a.holds("bot", "sid-5") and b.holds("bot", "sid-5")  # each process has read the newest
    opened.clear()
    for _ in range(20):  # a driver's commands check the unchanged lease: no read transaction
        assert a.holds("bot", "sid-5") and b.holds("bot", "sid-5")
    assert opened == []


def test_the_settings_revision_is_read_only_after_a_write_and_sees_every_process_s(url):
    """Every process asks for the packages' settings revision about once a second (the registry's
    poll): with nothing written since its last look it answers without a read transaction; a
    save through another process's handle is seen at the very next look."""
    from dashboard.storage.package_settings import PackageSettings

    here, elsewhere = Database(url), Database(url)  # two processes' handles
    try:
        migrate(here, "core", CORE_MIGRATIONS)
        with here.transaction() as conn:
            conn.execute(text("CREATE TABLE other (n INTEGER)"))
        mine, theirs = PackageSettings(here), PackageSettings(elsewhere)
        opened = _count_reads(here)
        assert mine.revision() == 0
        opened.clear()
        for _ in range(20):  # nothing written: no read transaction
            assert mine.revision() == 0
        assert opened == []
        saved = theirs.save_settings("hello", {"greeting": "Moin"}, "admin")
        assert mine.revision() == saved == 1 and opened == [1]
        assert mine.revision() == 1 and opened == [1]
        with elsewhere.transaction() as conn:  # a write elsewhere in the database: one read, same revision
            conn.execute(text("INSERT INTO other VALUES (1)"))
        assert mine.revision() == 1 and opened == [1, 1]
        assert theirs.save_disabled("hello", True, "admin") == 2
        assert mine.revision() == 2
        assert mine.choices()[0] == 2 and mine.choices()[1]["hello"].disabled
    finally:
        here.dispose()
        elsewhere.dispose()


def test_a_shared_secret_is_made_once_for_every_process(url):
    from dashboard.storage.shared_secret import shared_secret

    handles = [Database(url) for _ in range(4)]
    migrate(handles[0], "core", CORE_MIGRATIONS)
    got, start = [], threading.Barrier(4)

    def ask(db):
        start.wait()
        got.append(shared_secret(db, "secret_key"))

    threads = [threading.Thread(target=ask, args=(h,)) for h in handles]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert len(got) == 4 and len(set(got)) == 1 and len(got[0]) == 64
    assert shared_secret(handles[1], "other") != got[0]
    for h in handles:
        h.dispose()
