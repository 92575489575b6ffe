"""Learned weights on disk: a versioned msgpack file, written atomically
(write, fsync, rename), refused on load unless it matches the network."""

from __future__ import annotations

import os
import time

import numpy as np

from slipd._core import Controller
from slipd.docfile import read_doc, write_doc

FORMAT = "slipd-weights"
VERSION = 1


class WeightsFileError(ValueError):
    """A weights file that cannot be used with this controller."""


def _network_signature(c: Controller) -> dict[str, object]:
    return {
        "n_nodes": int(c.n_nodes),
        "input_dim": int(np.asarray(c.input_scale).shape[0]),
        "centres": np.asarray(c.centres, float).ravel().tolist(),
        "widths": np.asarray(c.widths, float).ravel().tolist(),
        "input_scale": np.asarray(c.input_scale, float).ravel().tolist(),
    }


def save_weights(path: str | os.PathLike[str], controller: Controller) -> None:
    w = np.asarray(controller.get_weights(), float)
    write_doc(path, FORMAT, VERSION, {
        "kind": controller.kind,
        "saved_unix_s": time.time(),
        "weights": w.ravel().tolist(),
        "shape": list(w.shape),
        **_network_signature(controller),
    })


def load_weights(path: str | os.PathLike[str], controller: Controller) -> None:
    """Load weights into `controller`; any mismatch raises WeightsFileError and
    leaves the controller's weights as they were."""
    doc = read_doc(path, FORMAT, VERSION, WeightsFileError, "weights file")
    sig = _network_signature(controller)
    if doc.get("n_nodes") != sig["n_nodes"] or doc.get("input_dim") != sig["input_dim"]:
        raise WeightsFileError(
            f"{path} holds weights for {doc.get('n_nodes')} nodes x {doc.get('input_dim')} inputs;"
            f" this controller has {sig['n_nodes']} x {sig['input_dim']}"
        )
    for key in ("centres", "widths", "input_scale"):
        if not np.allclose(np.asarray(doc.get(key), float), np.asarray(sig[key]), rtol=1e-12):
            raise WeightsFileError(f"{path} was learned with different RBF {key}; refusing it")
    shape = doc.get("shape")
    w = np.asarray(doc.get("weights"), float)
    if shape != [sig["n_nodes"], 2] or w.size != 2 * int(sig["n_nodes"]):
        raise WeightsFileError(
            f"{path} has weights of shape {shape}, expected [{sig['n_nodes']}, 2]")
    try:
        controller.set_weights(w.reshape(shape))
    except ValueError as exc:
        raise WeightsFileError(f"{path}: {exc}") from None
