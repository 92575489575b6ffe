"""Weight files that survive (issue 12, item 4): every single-bit flip of a
stored file is detected (exhaustively, over every bit), reads are bounded and
of regular files only, and version 1 files (no checksum) still load."""

import os
import time

import msgpack
import numpy as np
import pytest

from slipd import scenarios, simulation
from slipd.weights import (
    MAX_BYTES,
    WeightsFileError,
    encode_weights,
    load_weights,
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


def test_version_1_files_still_load(trained, tmp_path):
    sc, c = trained
    w = np.asarray(c.get_weights(), float)
    doc = msgpack.unpackb(msgpack.unpackb(encode_weights(c))["payload"])
    path = tmp_path / "v1.msgpack"
    path.write_bytes(msgpack.packb({"format": "slipd-weights", "version": 1, **doc}))
    fresh = simulation.make_controller("nn", sc)
    load_weights(path, fresh)
    np.testing.assert_array_equal(fresh.get_weights(), w)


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
