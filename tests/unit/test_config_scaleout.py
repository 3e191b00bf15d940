"""The scale-out settings are checked at start: a database the dashboard cannot use, or a
message queue that is not Redis, is a clear configuration error, not a failure later."""

import pytest

from dashboard.config import ConfigError, load_config
from dashboard.storage import Database


@pytest.mark.parametrize("url", ["sqlite:///x.db", "postgresql+psycopg://u@127.0.0.1:5432/d",
                                 "postgresql://u:p@db.example/d"])
def test_supported_database_urls(tmp_path, url):
    assert load_config(tmp_path, database_url=url).database_url == url


@pytest.mark.parametrize("url, says", [("mysql://u@h/d", "'mysql' is not supported"),
                                       ("not a url", "not a database URL")])
def test_unsupported_database_urls_are_refused(tmp_path, url, says):
    with pytest.raises(ConfigError, match=says):
        load_config(tmp_path, database_url=url)


def test_a_plain_postgresql_url_uses_psycopg_3():
    db = Database("postgresql://u:secret@127.0.0.1:1/d")
    assert db.url == "postgresql+psycopg://u:secret@127.0.0.1:1/d" and db.shared
    db.dispose()


def test_the_message_queue_must_be_redis(tmp_path):
    assert load_config(tmp_path, message_queue="redis://127.0.0.1:6379/0").message_queue
    with pytest.raises(ConfigError, match="give a Redis URL"):
        load_config(tmp_path, message_queue="amqp://127.0.0.1")


def test_scale_out_settings_from_the_settings_file(tmp_path):
    (tmp_path / "settings.toml").write_text('database_url = "postgresql+psycopg://u@127.0.0.1/d"\n'
                                            'message_queue = "redis://127.0.0.1:6379/0"\n')
    config = load_config(tmp_path)
    assert config.effective_database_url == "postgresql+psycopg://u@127.0.0.1/d"
    assert config.message_queue == "redis://127.0.0.1:6379/0"


def test_passwords_in_urls_are_not_shown(tmp_path):
    import json

    config = load_config(tmp_path, database_url="postgresql+psycopg://dash:pg-secret@db.lab:5433/dashboard",
                         message_queue="redis://:mq-secret@127.0.0.1:6379/0",
                         rate_limit_storage="redis://127.0.0.1:6379/1")
    shown = json.dumps(config.model_dump(mode="json"))
    assert "pg-secret" not in shown and "mq-secret" not in shown
    assert "postgresql+psycopg://dash:***@db.lab:5433/dashboard" in shown and "redis://:***@127.0.0.1:6379/0" in shown
    assert config.database_url.endswith("dash:pg-secret@db.lab:5433/dashboard")  # what the dashboard uses
    assert config.secret_values() == {"pg-secret", "mq-secret"}
