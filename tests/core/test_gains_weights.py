"""Gains by name, and learned weights on disk."""

import msgpack
import numpy as np
import pytest

import slipd
from slipd import rbf, scenarios, simulation
from slipd.gains import gains_from_dict, gains_to_dict, parse_assignments
from slipd.weights import WeightsFileError, load_weights, save_weights


def test_gains_round_trip_through_dicts():
    g = gains_from_dict({"kv": "60,70", "lambda": 4, "F": 150, "phi": 0.01})
    d = gains_to_dict(g)
    assert d["kv"] == [60.0, 70.0] and d["lambda"] == [4.0, 4.0]
    assert d["adapt_gain"] == 150.0 and d["phi"] == 0.01
    assert gains_to_dict(gains_from_dict(d)) == d


def test_gains_from_dict_keeps_base_values():
    base = gains_from_dict({"kv": 80})
    g = gains_from_dict({"k1": 3}, base=base)
    assert gains_to_dict(g)["kv"] == [80.0, 80.0] and g.k1 == 3


@pytest.mark.parametrize("values,msg", [
    ({"kvv": 1}, "unknown gain 'kvv'"),
    ({"kv": "fast"}, "invalid gain kv='fast': not a number"),
    ({"kv": "1,2,3"}, "give one value or two"),
    ({"k1": "nan"}, "must be finite"),
    ({"k1": -2}, "invalid gain k1=-2"),
])
def test_bad_gains_are_refused_with_the_name(values, msg):
    with pytest.raises(ValueError, match=msg):
        gains_from_dict(values)


def test_parse_assignments():
    assert parse_assignments(["kv=60", "lambda=5,6"]) == {"kv": "60", "lambda": "5,6"}
    with pytest.raises(ValueError, match="expected name=value"):
        parse_assignments(["kv"])


def trained_controller():
    sc = scenarios.build("floor-a")
    c = simulation.make_controller("nn", sc)
    simulation.run(sc, "nn", controller=c)
    return sc, c


def test_weights_round_trip(tmp_path):
    sc, c = trained_controller()
    path = tmp_path / "w.msgpack"
    save_weights(path, c)
    fresh = simulation.make_controller("nn", sc)
    load_weights(path, fresh)
    np.testing.assert_array_equal(fresh.get_weights(), c.get_weights())
    assert not list(tmp_path.glob(".w.msgpack.*"))  # no temporary left behind


def test_mismatched_weights_files_are_refused(tmp_path):
    sc, c = trained_controller()
    path = tmp_path / "w.msgpack"
    save_weights(path, c)
    lay3 = rbf.grid_layout(rbf.InputScale(), levels=3)
    other = slipd.Controller("nn", sc.robot, sc.gains, lay3.centres, lay3.widths,
                             lay3.input_scale)
    with pytest.raises(WeightsFileError, match="16 nodes x 8 inputs; this controller has 81"):
        load_weights(path, other)
    moved = simulation.make_controller("nn", sc)
    lay = sc.layout
    shifted = slipd.Controller("nn", sc.robot, sc.gains, lay.centres * 0.9, lay.widths,
                               lay.input_scale)
    with pytest.raises(WeightsFileError, match="different RBF centres"):
        load_weights(path, shifted)
    doc = msgpack.unpackb(path.read_bytes())
    doc["version"] = 99
    path.write_bytes(msgpack.packb(doc))
    with pytest.raises(WeightsFileError, match="version 99"):
        load_weights(path, moved)
    path.write_bytes(b"\x00garbage")
    with pytest.raises(WeightsFileError, match="not a slipd weights file"):
        load_weights(path, moved)
    with pytest.raises(WeightsFileError, match="cannot read"):
        load_weights(tmp_path / "missing", moved)
    assert np.all(moved.get_weights() == 0)  # nothing was loaded
