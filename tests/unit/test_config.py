"""Layered configuration: defaults < settings file < environment < CLI, validated."""

import os
import stat

import pytest

from dashboard.config import ConfigError, load_config, secret_key, update_settings_file


def test_layers_in_order(tmp_path, monkeypatch):
    assert load_config(tmp_path).port == 8000  # default
    (tmp_path / "settings.toml").write_text('port = 8100\nhost = "127.0.0.2"\n[packages.core]\nsite_name = "Lab"\n')
    cfg = load_config(tmp_path)
    assert (cfg.port, cfg.host, cfg.packages["core"]["site_name"]) == (8100, "127.0.0.2", "Lab")
    monkeypatch.setenv("DASHBOARD_PORT", "8200")
    monkeypatch.setenv("DASHBOARD_PROXY_FIX__X_PREFIX", "1")
    cfg = load_config(tmp_path)
    assert cfg.port == 8200 and cfg.host == "127.0.0.2" and cfg.proxy_fix.x_prefix == 1
    assert load_config(tmp_path, port=8300).port == 8300  # CLI wins
    assert load_config(tmp_path, port=None).port == 8200  # an option not given does not override


def test_data_dir_from_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("DASHBOARD_DATA_DIR", str(tmp_path / "from-env"))
    assert load_config().data_dir == (tmp_path / "from-env").resolve()


@pytest.mark.parametrize("content,where", [
    ("port = 'eighty'", "port"),
    ("port = 70000", "port"),
    ("unknown_option = 1", "unknown_option"),
    ("proxy_fix = { x_for = 9 }", "proxy_fix.x_for"),
    ("port = [", "not valid TOML"),
])
def test_invalid_settings_file_gives_clear_error(tmp_path, content, where):
    (tmp_path / "settings.toml").write_text(content)
    with pytest.raises(ConfigError) as info:
        load_config(tmp_path)
    assert where in str(info.value)


def test_secret_key_generated_private_and_stable(tmp_path):
    cfg = load_config(tmp_path)
    key = secret_key(cfg)
    assert len(key) == 64 and secret_key(cfg) == key
    mode = stat.S_IMODE(os.stat(tmp_path / "secret_key").st_mode)
    assert mode == 0o600


def test_update_settings_file_keeps_other_sections(tmp_path):
    path = tmp_path / "settings.toml"
    path.write_text('port = 8100\n[packages.other]\nx = 1\n')
    update_settings_file(path, ("packages", "core"), {"site_name": "Lab"})
    cfg = load_config(tmp_path)
    assert cfg.port == 8100 and cfg.packages == {"other": {"x": 1}, "core": {"site_name": "Lab"}}
    assert not list(tmp_path.glob(".settings-*"))  # no temporary file left behind
