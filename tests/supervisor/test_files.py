"""Files and names (issue 12, items 2 and 4), on the lockstep rig: refused
checkpoints are kept aside, stale temporaries go, restore respects w_max,
clients name files and never path them, status fits its frame whatever the
warnings, and the configuration is read bounded (no /dev/zero, no FIFO)."""

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from slipd import config
from slipd.control import protocol as P
from slipd.supervisor import CommandError
from slipd.weights import read_weights, save_weights


def _state(tmp_path: Path) -> Path:
    d = tmp_path / "state"
    d.mkdir(exist_ok=True)
    return d


def test_a_damaged_checkpoint_is_kept_aside_and_not_overwritten(make_rig, tmp_path):
    state = _state(tmp_path)
    damaged = b"\x85not weights at all"
    (state / "weights.msgpack").write_bytes(damaged)
    (state / ".weights.msgpack.abc123.tmp").write_bytes(b"torn")  # a crash's leftover
    rig = make_rig()
    assert not rig.sup.weights_restored and "kept as weights.msgpack.rejected-" in \
        rig.sup.weights_note
    kept = list(state.glob("weights.msgpack.rejected-*"))
    assert len(kept) == 1 and kept[0].read_bytes() == damaged
    assert not list(state.glob(".*.tmp"))
    rig.drive_and_measure({"type": "line", "length_m": 0.5})
    rig.wait_until(lambda: (state / "weights.msgpack").exists(), 3.0, what="checkpoint")
    assert kept[0].read_bytes() == damaged  # the next checkpoint wrote beside it
    read_weights(state / "weights.msgpack", rig.sup.controller)


def test_a_version_1_checkpoint_is_not_loaded_and_says_how_to_migrate(make_rig, tmp_path):
    import msgpack

    from slipd.weights import encode_weights

    rig = make_rig()
    c = rig.sup.controller
    c.set_weights(np.full_like(np.asarray(c.get_weights()), 0.01))
    doc = msgpack.unpackb(msgpack.unpackb(encode_weights(c))["payload"])
    rig.sup.close()
    path = _state(tmp_path) / "weights.msgpack"
    path.write_bytes(msgpack.packb({"format": "slipd-weights", "version": 1, **doc}))
    raw = path.read_bytes()
    rig2 = make_rig()
    note = rig2.sup.weights_note
    assert not rig2.sup.weights_restored and "\n" not in note
    assert "version 1" in note and "slipd migrate-weights" in note
    assert np.linalg.norm(rig2.sup.controller.get_weights()) == 0
    assert any("migrate-weights" in w["message"] for w in rig2.sup.status()["warnings"])
    assert path.read_bytes() == raw  # left in place for the migration
    assert rig2.sup._checkpoint("test") is None and path.read_bytes() == raw


def test_restore_accepts_only_norms_within_w_max(make_rig, tmp_path):
    rig = make_rig()
    c = rig.sup.controller
    w_max = float(c.gains.w_max)
    assert w_max > 0
    big = np.full_like(np.asarray(c.get_weights()), 1.0)
    big *= 1.5 * w_max / np.linalg.norm(big)  # within weight_norm_max? not needed: above w_max
    rig.sup.close()
    save_weights(_state(tmp_path) / "weights.msgpack", c, big)
    rig2 = make_rig()
    assert not rig2.sup.weights_restored and "exceeds" in rig2.sup.weights_note
    assert np.linalg.norm(rig2.sup.controller.get_weights()) == 0
    assert list(_state(tmp_path).glob("weights.msgpack.rejected-*"))
    save_weights(_state(tmp_path) / "big.msgpack", c, big)
    with pytest.raises(CommandError, match="exceeds"):
        rig2.sup.load_weights("big.msgpack")
    assert np.linalg.norm(rig2.sup.controller.get_weights()) == 0


@pytest.mark.parametrize("name", ["/etc/shadow", "../weights.msgpack", "a/b", ".hidden",
                                  "nul\x00byte", "", "x" * 200, "-rf"])
def test_clients_name_files_and_never_path_them(make_rig, name):
    rig = make_rig()
    for call in (rig.sup.save_weights, rig.sup.load_weights):
        with pytest.raises(CommandError, match="plain file name"):
            call(name)
    with pytest.raises(CommandError, match="plain file name"):
        rig.sup.record(1.0, name)


def test_status_fits_its_frame_whatever_the_warnings(make_rig):
    rig = make_rig()
    for i in range(30):
        rig.sup._warn(f"warning {i}: " + "/very/long/path" * 4000)  # 60 kB each
    st = rig.sup.status()
    assert len(P.pack(P.ok_reply(1, st))) < P.MAX_FRAME_BYTES // 4
    assert len(st["warnings"]) == 20 and st["warnings_dropped"] >= 10
    assert "more characters]" in st["warnings"][-1]["message"]


@pytest.mark.parametrize("kind", ["dev-zero", "fifo", "directory", "huge"])
def test_config_file_must_be_a_small_regular_file(tmp_path, kind):
    path = tmp_path / "slipd.toml"
    if kind == "dev-zero":
        path = Path("/dev/zero")
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "directory":
        path.mkdir()
    else:
        path.write_bytes(b"#" * (config.MAX_CONFIG_BYTES + 1))
    t0 = time.monotonic()
    with pytest.raises(config.ConfigError) as e:
        config.load(path)
    assert time.monotonic() - t0 < 1.0 and "\n" not in str(e.value)
    slipd = Path(sys.executable).parent / "slipd"
    p = subprocess.run([str(slipd), "check-config", str(path)], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode != 0 and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1, p.stderr


@pytest.mark.parametrize("extra,key", [
    ('[socket]\ngroup = "no-such-group-slipd"', "socket.group"),
    ("[socket]\nmode = 0o666", "socket.mode"),
    ("[socket]\nmode = 0", "socket.mode"),
    ("[socket]\ncontrol_uids = [-1]", "socket.control_uids"),
    ("[loop]\nrate_hz = 2000\n[telemetry]\nrecorder_s = 600", "telemetry.recorder_s"),
])
def test_check_config_catches_what_operators_get_wrong(tmp_path, extra, key):
    path = tmp_path / "slipd.toml"
    path.write_text('[can]\ninterface = "virtual"\nchannel = "x"\n' + extra + "\n")
    slipd = Path(sys.executable).parent / "slipd"
    p = subprocess.run([str(slipd), "check-config", str(path)], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2 and f"check-config: {key}:" in p.stderr, p.stderr


def test_recordings_stay_within_keep_files_and_status_shows_the_use(make_rig, tmp_path):
    rig = make_rig(sections={"recorder": {"keep_files": 2},
                             "telemetry": {"recorder_s": 1.0}})
    sup = rig.sup
    rig.run_for(0.2)
    paths = []
    for i in range(4):
        paths.append(Path(sup.record(0.1, f"r{i}.mcap")["path"]))
        rig.run_for(0.2)
        sup.flush_recordings()
        assert paths[-1].exists()  # the newest is never the one removed
    d = sup.cfg.recordings_dir
    assert sorted(p.name for p in d.glob("*.mcap")) == ["r2.mcap", "r3.mcap"]
    rec = sup.status()["recording"]
    assert rec["directory_files"] == 2 and rec["removed"] == 2
    assert rec["directory_bytes"] == sum(p.stat().st_size for p in d.glob("*.mcap"))
    from slipd.ctl import status_lines

    line = [x for x in status_lines(sup.status()) if "recordings" in x]
    assert line and "2 files" in line[0] and "keeps 2 files" in line[0]
