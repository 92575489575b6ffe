"""The learnt steady slip on disk (slipd.steady_slip) and in the supervisor:
written with the checkpoints, read back at open, refused with one line when
it cannot be trusted (the estimator then starts from its prior). The effect
on tracking after a restart is in test_hil_model_error.py."""

from __future__ import annotations

import math

import pytest

from hil.lockstep import lockstep_rig
from slipd.ctl import status_lines
from slipd.docfile import write_doc, write_sealed_doc
from slipd.steady_slip import (
    FORMAT,
    MAX_FILE_BYTES,
    VERSION,
    SteadySlip,
    SteadySlipError,
    read_steady_slip,
    save_steady_slip,
)

R, D = 0.0625, 0.412  # the configuration's wheel radius and track [m]
GOOD = SteadySlip(0.03, 0.01, R, D)


def test_round_trip(tmp_path):
    path = tmp_path / "steady_slip.msgpack"
    save_steady_slip(path, GOOD)
    assert read_steady_slip(path, R, D) == GOOD
    assert path.stat().st_mode & 0o777 == 0o600


def _sealed(path, **change):
    fields = {"mean": 0.03, "sigma": 0.01, "wheel_radius_m": R, "track_m": D, **change}
    write_sealed_doc(path, FORMAT, VERSION, fields)


@pytest.mark.parametrize("write,words", [
    (lambda p: p.write_bytes(b""), "not a slipd steady-slip file"),
    (lambda p: p.write_bytes(b"\x93garbage"), "not a slipd steady-slip file"),
    (lambda p: write_doc(p, "slipd-traction-map", 1, {}), "not a slipd steady-slip file"),
    (lambda p: write_doc(p, FORMAT, 9, {}), "format version 9"),
    (lambda p: write_doc(p, FORMAT, VERSION, {"sha256": "0" * 64, "payload": b"\x80"}),
     "checksum mismatch"),
    (lambda p: p.write_bytes(b"\x00" * (MAX_FILE_BYTES + 1)), "larger than"),
    (lambda p: _sealed(p, mean="0.03"), "must be numbers"),
    (lambda p: _sealed(p, sigma=True), "must be numbers"),
    (lambda p: _sealed(p, mean=None), "must be numbers"),
    (lambda p: _sealed(p, mean=0.7), "mean slip 0.7 is not within +-0.5"),
    (lambda p: _sealed(p, mean=math.nan), "mean slip nan"),
    (lambda p: _sealed(p, sigma=0.0), "slip sigma 0.0 is not in (0, 1]"),
    (lambda p: _sealed(p, wheel_radius_m=-1.0), "wheel_radius_m -1.0 is not a length"),
    (lambda p: _sealed(p, wheel_radius_m=0.0644), "robot.wheel_radius_m = 0.0644, the "
     "configuration says 0.0625: not used"),
    (lambda p: _sealed(p, track_m=0.5), "robot.track_m = 0.5"),
])
def test_a_file_that_cannot_be_trusted_is_one_line(tmp_path, write, words):
    path = tmp_path / "steady_slip.msgpack"
    write(path)
    with pytest.raises(SteadySlipError) as exc:
        read_steady_slip(path, R, D)
    assert words in str(exc.value) and "\n" not in str(exc.value), exc.value


def test_a_damaged_byte_fails_the_checksum(tmp_path):
    path = tmp_path / "steady_slip.msgpack"
    save_steady_slip(path, GOOD)
    raw = bytearray(path.read_bytes())
    raw[-3] ^= 0x01  # inside the payload (the mean's last bytes)
    path.write_bytes(bytes(raw))
    with pytest.raises(SteadySlipError, match="checksum mismatch"):
        read_steady_slip(path, R, D)


def test_an_unreadable_file_is_one_line(tmp_path):
    with pytest.raises(SteadySlipError, match="cannot read steady-slip file"):
        read_steady_slip(tmp_path / "missing.msgpack", R, D)


def test_an_absurd_estimate_is_not_written(tmp_path):
    path = tmp_path / "steady_slip.msgpack"
    with pytest.raises(SteadySlipError, match="mean slip"):
        save_steady_slip(path, SteadySlip(0.9, 0.01, R, D))
    assert not path.exists()


def _daemon(state_dir: str, **state):
    return lockstep_rig("floor-a", seed=2, state_dir=state_dir, sections={"state": state})


def test_the_supervisor_restores_it_and_writes_it_back(tmp_path):
    state = tmp_path / "state"
    save_steady_slip(state / "steady_slip.msgpack", GOOD)
    with _daemon(str(state)) as ls:
        st = ls.sup.status()["estimation"]["steady_slip"]
        assert st["note"].startswith("restored steady slip +0.0300 (sigma 0.0100)"), st
        assert st["mean"] == pytest.approx(0.03) and st["sigma"] >= 0.01
        row = [ln for ln in status_lines(ls.sup.status()) if ln.startswith("steady slip")]
        assert len(row) == 1 and "0.0300 +- 0.0100" in row[0] and "restored" in row[0], row
        ls.wait_ready()
    # closing checkpointed what the estimator holds now: the same mean (the
    # robot stood still), a sigma grown by the channel's random walk
    back = read_steady_slip(state / "steady_slip.msgpack", R, D)
    assert back.mean == pytest.approx(0.03) and back.sigma > 0.01


@pytest.mark.parametrize("setup,words", [
    (lambda p: _sealed(p, wheel_radius_m=0.07), "robot.wheel_radius_m = 0.07"),
    (lambda p: p.write_bytes(b"torn"), "not a slipd steady-slip file"),
])
def test_the_supervisor_refuses_a_bad_file_with_a_warning(tmp_path, setup, words):
    state = tmp_path / "state"
    state.mkdir()
    setup(state / "steady_slip.msgpack")
    with _daemon(str(state)) as ls:
        st = ls.sup.status()
        note = st["estimation"]["steady_slip"]["note"]
        assert note.startswith("steady slip not restored: ") and words in note, note
        assert any(w["message"] == note for w in st["warnings"]), st["warnings"]
        assert st["estimation"]["steady_slip"]["mean"] == 0.0  # the prior


def test_restore_off_starts_from_the_prior(tmp_path):
    state = tmp_path / "state"
    save_steady_slip(state / "steady_slip.msgpack", GOOD)
    with _daemon(str(state), restore_steady_slip=False) as ls:
        st = ls.sup.status()["estimation"]["steady_slip"]
        assert st["mean"] == 0.0 and st["note"] == "", st


def test_a_long_idle_keeps_the_mean_with_sigma_at_most_1(tmp_path):
    """Without information the steady channel's variance grows by its random
    walk (0.01 / sqrt(s)) up to the estimator's cap (sigma 1, the largest a
    file may hold); the checkpoint after a long idle still keeps the mean.
    (No position fixes here: the idle robot's disturbance rolls it, and
    fixes of that would teach the channel.)"""
    state = tmp_path / "state"
    save_steady_slip(state / "steady_slip.msgpack", SteadySlip(0.03, 0.999, R, D))
    with lockstep_rig("floor-a", seed=2, state_dir=str(state), fixes=False) as ls:
        ls.run_for(100.0)  # 0.999^2 + 1e-4 * 100 > 1: at the cap
        assert ls.sup.estimator.steady_slip_sigma == 1.0
        assert ls.sup.estimator.steady_slip_mean == pytest.approx(0.03)
    back = read_steady_slip(state / "steady_slip.msgpack", R, D)
    assert back.mean == pytest.approx(0.03) and back.sigma == 1.0
