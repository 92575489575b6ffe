"""Learned weights on disk: a versioned msgpack file, written atomically
(write, fsync, rename), checksummed, refused on load unless it is intact and
matches the network.

Version 2 (written): ``{"format": "slipd-weights", "version": 2, "payload":
<bin>, "sha256": <bin, 32 bytes>}`` where ``payload`` is the msgpack map of
the fields (weights, shape, network signature, kind, time) and ``sha256`` its
SHA-256, over the stored bytes as they are: any changed bit of the payload or
the digest fails the check, one of the envelope breaks the format. Version 1
(the fields at the top level, no checksum) is refused (LegacyWeightsError):
nothing could tell a damaged one from an intact one. ``slipd
migrate-weights`` rewrites one as version 2 once, at an operator's word,
after checking its norm against the controller's projection bound
(:func:`migrate_weights`).

Reads are bounded (MAX_BYTES), non-blocking and of regular files only, never
through a symbolic link (slipd.safeio).
"""

from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

from slipd.docfile import atomic_write
from slipd.safeio import UnsafeFileError, read_bounded
from slipd_core import Controller

FORMAT = "slipd-weights"
VERSION = 2
READS = (2,)
MIGRATE_HINT = ("check it and rewrite it as version 2 with `slipd migrate-weights --config "
                "<slipd.toml> <file>` (its norm is checked), or delete it to start from zero "
                "weights")
# 128 nodes x 2 weights and the signature are ~20 kB; anything far larger is not ours.
MAX_BYTES = 1 << 20


class WeightsFileError(ValueError):
    """A weights file that cannot be used with this controller."""


class LegacyWeightsError(WeightsFileError):
    """A version 1 weights file: no checksum, so never loaded as it is."""


def _network_signature(c: Controller) -> dict[str, object]:
    return {
        "n_nodes": int(c.n_nodes),
        "input_dim": int(np.asarray(c.input_scale).shape[0]),
        "centres": np.asarray(c.centres, float).ravel().tolist(),
        "widths": np.asarray(c.widths, float).ravel().tolist(),
        "input_scale": np.asarray(c.input_scale, float).ravel().tolist(),
    }


def encode_weights(controller: Controller, weights: np.ndarray | None = None) -> bytes:
    """The file's bytes for ``weights`` (default: the controller's)."""
    w = np.asarray(controller.get_weights() if weights is None else weights, float)
    payload = msgpack.packb({
        "kind": controller.kind,
        "saved_unix_s": time.time(),
        "weights": w.ravel().tolist(),
        "shape": list(w.shape),
        **_network_signature(controller),
    }, use_bin_type=True)
    return msgpack.packb({"format": FORMAT, "version": VERSION, "payload": payload,
                          "sha256": hashlib.sha256(payload).digest()}, use_bin_type=True)


def save_weights(path: str | os.PathLike[str], controller: Controller,
                 weights: np.ndarray | None = None) -> None:
    atomic_write(path, encode_weights(controller, weights))


def _fields(path: Path, raw: bytes, allow_v1: bool = False) -> dict[str, Any]:
    try:
        doc = msgpack.unpackb(raw, raw=False)
    except Exception as exc:  # msgpack raises several unrelated types
        raise WeightsFileError(f"{path} is not a slipd weights file "
                               f"({type(exc).__name__})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise WeightsFileError(f"{path} is not a slipd weights file")
    version = doc.get("version")
    if version == 1 and not isinstance(version, bool):
        if allow_v1:
            return doc
        raise LegacyWeightsError(f"{path} is a version 1 weights file (no checksum) and is "
                                 f"not loaded: {MIGRATE_HINT}")
    if version not in READS or isinstance(version, bool):
        raise WeightsFileError(f"{path} has weights file format version {version!r}; "
                               f"this slipd reads {', '.join(map(str, READS))}")
    payload, digest = doc.get("payload"), doc.get("sha256")
    if set(doc) != {"format", "version", "payload", "sha256"} or \
            not isinstance(payload, bytes) or not isinstance(digest, bytes):
        raise WeightsFileError(f"{path} is not a well-formed version 2 weights file")
    if hashlib.sha256(payload).digest() != digest:
        raise WeightsFileError(f"{path} fails its checksum (SHA-256): the file is damaged")
    try:
        fields = msgpack.unpackb(payload, raw=False)
    except Exception:  # noqa: BLE001 - a checksummed payload that does not parse
        raise WeightsFileError(f"{path} holds an unreadable payload") from None
    if not isinstance(fields, dict):
        raise WeightsFileError(f"{path} holds an unreadable payload")
    return fields


def read_weights(path: str | os.PathLike[str], controller: Controller,
                 *, allow_v1: bool = False) -> np.ndarray:
    """The weights in ``path`` if the file is intact and was learned by a
    network like ``controller``'s; WeightsFileError (one line) otherwise.
    A version 1 file raises LegacyWeightsError unless ``allow_v1`` (the
    migration, which checks the norm itself). Changes nothing."""
    p = Path(path)
    try:
        raw = read_bounded(p, MAX_BYTES, "weights file", follow_symlinks=False)
    except UnsafeFileError as exc:
        raise WeightsFileError(str(exc)) from None
    doc = _fields(p, raw, allow_v1)
    sig = _network_signature(controller)
    if doc.get("n_nodes") != sig["n_nodes"] or doc.get("input_dim") != sig["input_dim"]:
        raise WeightsFileError(
            f"{p} holds weights for {doc.get('n_nodes')} nodes x {doc.get('input_dim')} inputs;"
            f" this controller has {sig['n_nodes']} x {sig['input_dim']}"
        )
    try:
        for key in ("centres", "widths", "input_scale"):
            theirs = np.asarray(doc.get(key), float)
            if theirs.shape != np.asarray(sig[key]).shape or \
                    not np.allclose(theirs, np.asarray(sig[key]), rtol=1e-12):
                raise WeightsFileError(f"{p} was learned with different RBF {key}; refusing it")
        shape = doc.get("shape")
        w = np.asarray(doc.get("weights"), float)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, WeightsFileError):
            raise
        raise WeightsFileError(f"{p} holds malformed fields ({exc})") from None
    if shape != [sig["n_nodes"], 2] or w.size != 2 * int(sig["n_nodes"]):
        raise WeightsFileError(
            f"{p} has weights of shape {shape}, expected [{sig['n_nodes']}, 2]")
    if not np.all(np.isfinite(w)):
        raise WeightsFileError(f"{p} holds non-finite weights")
    return w.reshape(shape)


def load_weights(path: str | os.PathLike[str], controller: Controller) -> None:
    """Load weights into `controller`; any mismatch raises WeightsFileError and
    leaves the controller's weights as they were."""
    w = read_weights(path, controller)
    try:
        controller.set_weights(w)
    except ValueError as exc:
        raise WeightsFileError(f"{path}: {exc}") from None


def migrate_weights(path: str | os.PathLike[str], controller: Controller,
                    norm_bound: float) -> tuple[Path, float]:
    """Rewrite the version 1 file ``path`` as version 2, once: its weights
    must fit ``controller``'s network, be finite and have a Frobenius norm
    of at most ``norm_bound`` (the projection bound the loop keeps them
    within); the original is kept beside it as ``<name>.v1``. Returns (the
    kept original, the norm). WeightsFileError, changing nothing, otherwise."""
    p = Path(path)
    try:
        raw = read_bounded(p, MAX_BYTES, "weights file", follow_symlinks=False)
    except UnsafeFileError as exc:
        raise WeightsFileError(str(exc)) from None
    doc = _fields(p, raw, allow_v1=True)
    if doc.get("version") != 1:
        raise WeightsFileError(f"{p} is not a version 1 weights file; nothing to migrate")
    w = read_weights(p, controller, allow_v1=True)
    norm = float(np.linalg.norm(w))
    if not norm <= norm_bound:
        raise WeightsFileError(f"{p} holds weights of norm {norm:.4g}, above the bound "
                               f"{norm_bound:.6g}: damaged or not this robot's; not migrated")
    kept = p.with_name(p.name + ".v1")
    if kept.exists() or kept.is_symlink():
        raise WeightsFileError(f"{kept} exists already; move it away first")
    os.link(p, kept)
    atomic_write(p, encode_weights(controller, w))
    return kept, norm


def set_aside(path: str | os.PathLike[str], now_unix_s: float | None = None) -> Path:
    """Rename a refused weights file to ``<name>.rejected-<UTC time>`` beside
    it, so that no checkpoint overwrites what it holds; returns the new path."""
    p = Path(path)
    t = time.time() if now_unix_s is None else now_unix_s
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(t)) + f"{int(t * 1000) % 1000:03d}"
    target = p.with_name(f"{p.name}.rejected-{stamp}")
    n = 1
    while target.exists():
        target = p.with_name(f"{p.name}.rejected-{stamp}-{n}")
        n += 1
    os.replace(p, target)
    return target


__all__ = ["FORMAT", "MAX_BYTES", "VERSION", "LegacyWeightsError", "WeightsFileError",
           "encode_weights", "load_weights", "migrate_weights", "read_weights", "save_weights",
           "set_aside"]
