"""Weight files that survive (issue 12, item 4): every single-bit flip of a
stored file is detected (exhaustively, over every bit), reads are bounded and
of regular files only, and version 1 files (no checksum) are refused unless
migrated once, their norm checked."""

import os
import time

import msgpack
import numpy as np
import pytest

from slipd import scenarios, simulation
from slipd.weights import (
    MAX_BYTES,
    LegacyWeightsError,
    WeightsFileError,
    encode_weights,
    load_weights,
    migrate_weights,
    read_weights,
    save_weights,
    set_aside,
)


@pytest.fixture(scope="module")
def trained():
    sc = scenarios.build("floor-a")
    c = simulation.make_controller("nn", sc)
    simulation.run(sc, "nn", controller=c)
    assert np.linalg.norm(c.get_weights()) > 0
    return sc, c


def test_every_single_bit_flip_is_detected(trained, tmp_path):
    sc, c = trained
    good = encode_weights(c)
    w0 = np.asarray(c.get_weights())
    fresh = simulation.make_controller("nn", sc)
    path = tmp_path / "w.msgpack"
    path.write_bytes(good)
    np.testing.assert_array_equal(read_weights(path, fresh), w0)
    bits = len(good) * 8
    detected = 0
    undetected = []
    t0 = time.monotonic()
    for i in range(bits):
        flipped = bytearray(good)
        flipped[i // 8] ^= 1 << (i % 8)
        path.write_bytes(flipped)
        try:
            read_weights(path, fresh)
        except WeightsFileError as exc:
            assert "\n" not in str(exc)
            detected += 1
        else:
            undetected.append(i)
    print(f"bit flips: {detected} of {bits} detected in {time.monotonic() - t0:.1f} s "
          f"({len(good)} byte file)")
    assert undetected == [] and detected == bits
    assert np.all(fresh.get_weights() == 0)  # read_weights changes nothing


def _v1(c, path, scale: float = 1.0):
    doc = msgpack.unpackb(msgpack.unpackb(encode_weights(c))["payload"])
    doc["weights"] = [x * scale for x in doc["weights"]]
    path.write_bytes(msgpack.packb({"format": "slipd-weights", "version": 1, **doc}))


def test_version_1_files_are_refused_with_how_to_migrate(trained, tmp_path):
    sc, c = trained
    path = tmp_path / "v1.msgpack"
    _v1(c, path)
    raw = path.read_bytes()
    fresh = simulation.make_controller("nn", sc)
    with pytest.raises(LegacyWeightsError) as e:
        load_weights(path, fresh)
    msg = str(e.value)
    assert "\n" not in msg and "slipd migrate-weights" in msg and "version 1" in msg
    assert np.all(fresh.get_weights() == 0) and path.read_bytes() == raw


def test_migration_checks_the_norm_and_keeps_the_original(trained, tmp_path):
    sc, c = trained
    w = np.asarray(c.get_weights(), float)
    norm = float(np.linalg.norm(w))
    path = tmp_path / "v1.msgpack"
    _v1(c, path)
    raw = path.read_bytes()
    fresh = simulation.make_controller("nn", sc)
    kept, got = migrate_weights(path, fresh, norm_bound=norm * 2)
    assert got == pytest.approx(norm) and kept.read_bytes() == raw
    np.testing.assert_array_equal(read_weights(path, fresh), w)  # version 2 now
    assert np.all(fresh.get_weights() == 0)
    with pytest.raises(WeightsFileError, match="not a version 1"):
        migrate_weights(path, fresh, norm_bound=norm * 2)
    # a damaged file (a bit flip blowing one weight up) is not migrated
    bad = tmp_path / "bad.msgpack"
    _v1(c, bad, scale=100.0)
    raw = bad.read_bytes()
    with pytest.raises(WeightsFileError, match="norm"):
        migrate_weights(bad, fresh, norm_bound=norm * 2)
    assert bad.read_bytes() == raw and not (tmp_path / "bad.msgpack.v1").exists()


def test_migrate_weights_command(trained, tmp_path, capsys):
    from slipd import config
    from slipd.cli import main

    sc, c = trained
    cfgfile = tmp_path / "slipd.toml"
    cfgfile.write_text(f'[state]\ndirectory = "{tmp_path}"\n')
    cfg = config.load(cfgfile)
    ctrl = simulation.make_controller("nn", sc)
    # the configured network: what the daemon would load into
    from slipd_core import Controller
    layout = cfg.rbf_layout()
    ctrl = Controller(cfg.controller.kind, cfg.robot_params(), cfg.gains(), layout.centres,
                      layout.widths, layout.input_scale)
    ctrl.set_weights(np.full((ctrl.n_nodes, 2), 0.1))
    _v1(ctrl, cfg.weights_path)
    assert main(["migrate-weights", "--config", str(cfgfile)]) == 0
    out = capsys.readouterr().out
    assert "rewritten as version 2" in out
    fresh = Controller(cfg.controller.kind, cfg.robot_params(), cfg.gains(), layout.centres,
                       layout.widths, layout.input_scale)
    np.testing.assert_allclose(read_weights(cfg.weights_path, fresh), 0.1)
    assert main(["migrate-weights", "--config", str(cfgfile)]) == 1  # once only


@pytest.mark.parametrize("kind", ["fifo", "dev-zero", "symlink", "directory", "huge"])
def test_unsafe_files_are_refused_at_once(trained, tmp_path, kind):
    sc, c = trained
    path = tmp_path / "w.msgpack"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "dev-zero":
        os.symlink("/dev/zero", path)
    elif kind == "symlink":
        save_weights(tmp_path / "real.msgpack", c)
        os.symlink(tmp_path / "real.msgpack", path)
    elif kind == "directory":
        path.mkdir()
    else:
        with open(path, "wb") as f:
            f.truncate(MAX_BYTES + 1)
    t0 = time.monotonic()
    with pytest.raises(WeightsFileError) as e:
        read_weights(path, simulation.make_controller("nn", sc))
    assert time.monotonic() - t0 < 1.0  # neither blocked nor read it all
    assert "\n" not in str(e.value)


def test_set_aside_keeps_the_file(tmp_path):
    p = tmp_path / "weights.msgpack"
    p.write_bytes(b"learned")
    kept = set_aside(p, now_unix_s=0.0)
    again = tmp_path / "weights.msgpack"
    again.write_bytes(b"second")
    kept2 = set_aside(again, now_unix_s=0.0)
    assert kept.name == "weights.msgpack.rejected-19700101T000000Z000"
    assert kept2 != kept and kept.read_bytes() == b"learned" and kept2.read_bytes() == b"second"
    assert not p.exists()
