"""Hypothesis strategies for CAN Simple frames (every message type the codec
knows, every field kind), shared by the codec, DBC and fuzz tests."""

from __future__ import annotations

import enum

from hypothesis import strategies as st

from firmware_io.odrive import codec

F32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


def field_values(kind: object, code: str) -> st.SearchStrategy:
    """Valid constructor values for one LAYOUT field."""
    if kind == "f32":
        return F32
    if kind == "bool":
        return st.booleans()
    if kind == "ff16":  # int16 counts of 0.001
        return st.integers(-32768, 32767).map(lambda n: n * 0.001)
    bits = {"B": 8, "H": 16, "I": 32, "6s": 48}[code]
    if kind in ("u8", "u16", "u32", "u48"):
        return st.integers(0, (1 << bits) - 1)
    assert isinstance(kind, type)
    if issubclass(kind, enum.IntFlag):
        return st.integers(0, 2**32 - 1)
    # known members and values no table knows (kept as plain ints)
    return st.one_of(st.sampled_from(list(kind)), st.integers(0, (1 << bits) - 1))


ANY_NODE = st.integers(0, 63)


@st.composite
def frames(draw, nodes=ANY_NODE, types=codec.MESSAGE_TYPES):
    cls = draw(st.sampled_from(types))
    node = draw(nodes)
    args = [draw(field_values(kind, code)) for _name, code, kind in cls.LAYOUT]
    return cls(node, *args)
