"""${SLIPD_RUNTIME_DIR} in configuration paths: each user gets their own
directory (etc/virtual.toml, `slipd virtual-robot --imu-link`, slipctl's
socket agree on it), and a directory someone else made is refused."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from slipd import config
from slipd.commands.virtual_robot import DEFAULT_IMU_LINK
from slipd.control import client

VIRTUAL = Path(__file__).resolve().parents[2] / "etc" / "virtual.toml"


@pytest.fixture
def users(tmp_path, monkeypatch):
    """Two users' environments: their own XDG_RUNTIME_DIR each."""
    monkeypatch.delenv(config.RUNTIME_DIR_ENV, raising=False)
    monkeypatch.delenv(client.SOCKET_ENV, raising=False)
    envs = {}
    for name in ("alice", "bob"):
        run = tmp_path / "run" / name
        run.mkdir(parents=True, mode=0o700)
        envs[name] = {"XDG_RUNTIME_DIR": str(run)}
    return envs


def _load_as(monkeypatch, env: dict[str, str]) -> config.Config:
    monkeypatch.setenv("XDG_RUNTIME_DIR", env["XDG_RUNTIME_DIR"])
    return config.load(VIRTUAL)


def test_two_users_resolve_the_virtual_config_to_their_own_directories(users, monkeypatch):
    cfgs = {name: _load_as(monkeypatch, env) for name, env in users.items()}
    for name, cfg in cfgs.items():
        own = Path(users[name]["XDG_RUNTIME_DIR"]) / "slipd"
        assert Path(cfg.imu.port) == own / "imu0"
        assert Path(cfg.state.directory) == own / "state"
        assert Path(cfg.socket.path) == own / "slipd.sock"
        st = os.lstat(own)  # created at load, private
        assert stat.S_ISDIR(st.st_mode) and stat.S_IMODE(st.st_mode) == 0o700
        assert st.st_uid == os.getuid()
    assert cfgs["alice"].socket.path != cfgs["bob"].socket.path
    assert cfgs["alice"].imu.port != cfgs["bob"].imu.port
    assert "$" not in str(cfgs["alice"].as_dict())


def test_fallback_without_xdg_is_per_uid():
    assert config.runtime_dir({}, uid=1000) == Path("/tmp/slipd-1000")
    assert config.runtime_dir({}, uid=1001) == Path("/tmp/slipd-1001")
    # a relative XDG_RUNTIME_DIR is to be ignored (XDG base directory spec)
    assert config.runtime_dir({"XDG_RUNTIME_DIR": "run"}, uid=7) == Path("/tmp/slipd-7")
    assert config.runtime_dir({"XDG_RUNTIME_DIR": "/run/user/7"}, uid=7) == \
        Path("/run/user/7/slipd")
    assert config.runtime_dir({"SLIPD_RUNTIME_DIR": "/srv/x", "XDG_RUNTIME_DIR": "/run/user/7"},
                              uid=7) == Path("/srv/x")


def test_another_users_directory_is_refused(tmp_path):
    theirs = tmp_path / "slipd-1001"
    theirs.mkdir(mode=0o700)  # made by "someone else": we ask as a uid that does not own it
    with pytest.raises(config.ConfigError, match="owned by uid"):
        config.ensure_runtime_dir(theirs, uid=os.getuid() + 1)
    with pytest.raises(config.ConfigError, match="socket.path.*owned by uid"):
        config.expand_path("socket.path", "${SLIPD_RUNTIME_DIR}/slipd.sock",
                           {"SLIPD_RUNTIME_DIR": str(theirs)}, uid=os.getuid() + 1)


def test_open_or_symlinked_directory_is_refused(tmp_path):
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o755)
    with pytest.raises(config.ConfigError, match="chmod 700"):
        config.ensure_runtime_dir(shared)
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "elsewhere")
    (tmp_path / "elsewhere").mkdir(mode=0o700)
    with pytest.raises(config.ConfigError, match="not a directory"):
        config.ensure_runtime_dir(link)


def test_only_the_documented_placeholder(users, monkeypatch):
    with pytest.raises(config.ConfigError, match=r"imu.port.*only placeholder"):
        config.from_dict({"can": {"interface": "virtual", "channel": "x"},
                          "imu": {"port": "${HOME}/imu0"}})
    cfg = config.from_dict({"can": {"interface": "virtual", "channel": "x"},
                            "imu": {"port": "/dev/ttyUSB0"}})
    assert cfg.imu.port == "/dev/ttyUSB0"  # no placeholder: untouched, nothing created


def test_cli_defaults_agree_with_the_virtual_config(users, monkeypatch, tmp_path):
    cfg = _load_as(monkeypatch, users["alice"])
    assert config.expand_path("--imu-link", DEFAULT_IMU_LINK) == cfg.imu.port
    assert client.default_socket_path() == client.DEFAULT_SOCKET  # alice's daemon is not up
    Path(cfg.socket.path).touch()  # alice's daemon is up
    assert client.default_socket_path() == cfg.socket.path
    monkeypatch.setenv("XDG_RUNTIME_DIR", users["bob"]["XDG_RUNTIME_DIR"])
    assert client.default_socket_path() == client.DEFAULT_SOCKET  # bob does not reach it
    monkeypatch.setenv(client.SOCKET_ENV, str(tmp_path / "other.sock"))
    assert client.default_socket_path() == str(tmp_path / "other.sock")
