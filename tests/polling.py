"""Waiting on a condition in tests: poll with a deadline instead of sleeping
a fixed time, so tests are fast on an idle machine and patient on a busy one."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import pytest


def wait_until(predicate: Callable[[], Any], timeout: float = 2.0, period: float = 0.002,
               what: str = "condition") -> Any:
    """Poll ``predicate`` until truthy; return its value or fail the test."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            pytest.fail(f"{what} not met within {timeout} s")
        time.sleep(period)
