"""The ``hil`` marker: tests that run a virtual robot or the daemon.

A test is marked ``hil`` when it (its body, the fixtures it uses, or the
helpers, helper modules and scripts they reach in tests/ and bench/) builds a
``VirtualRobot``, a ``Supervisor``, a lockstep rig, or runs ``slipd
virtual-robot`` / ``slipd demo`` / a ``--lockstep`` command. Found from the
code at collection, so a new test needs no decorator; ``pytest -m "not hil"``
is then the quick tier (core, protocols, codecs, config, references).

The marking is checked as the tests run: a test left unmarked that builds a
VirtualRobot or a Supervisor in this process fails and says so, so the quick
tier never quietly runs a robot.
"""

from __future__ import annotations

import inspect
import types
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent

# Names whose use in a test's code means a virtual robot or the daemon runs.
HIL_NAMES = frozenset({"VirtualRobot", "Supervisor", "Lockstep", "lockstep_rig"})
# String constants that start one as a command (slipd's subcommands, options).
HIL_STRINGS = frozenset({"virtual-robot", "demo", "--lockstep"})
# The same, as text in a script a test runs by path (tests/, bench/).
HIL_TEXT = ("VirtualRobot(", "Supervisor(", "lockstep_rig", "\"virtual-robot\"")
LIBRARY = ("slipd.", "firmware_io.")


def _in_tests(obj: Any) -> bool:
    try:
        f = inspect.getsourcefile(obj)
    except TypeError:
        return False
    return f is not None and Path(f).resolve().is_relative_to(TESTS)


def _codes(code: types.CodeType) -> Iterator[types.CodeType]:
    yield code
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            yield from _codes(c)


class _Finder:
    """Whether code reaches HIL_NAMES / HIL_STRINGS, following what it uses
    in tests/ (functions, classes, modules, script paths) once each."""

    def __init__(self) -> None:
        self.seen: dict[Any, bool] = {}
        # What an id() key names stays alive while it is a key: a freed
        # object's id is reused, and a stale verdict under it would make the
        # classification depend on memory layout (and so differ between
        # xdist workers, which must all collect alike).
        self._alive: list[Any] = []

    def obj(self, o: Any) -> bool:
        key: Any = ("path", str(o)) if isinstance(o, Path) else id(o)
        if not isinstance(o, Path):
            self._alive.append(o)
        if key in self.seen:
            return self.seen[key]
        self.seen[key] = False  # a cycle counts as "not (yet) found"
        found = self._obj(o)
        self.seen[key] = found
        return found

    def _obj(self, o: Any) -> bool:
        if isinstance(o, Path):
            return (o.suffix == ".py" and o.resolve().is_relative_to(ROOT) and o.is_file()
                    and any(t in o.read_text() for t in HIL_TEXT))
        if isinstance(o, types.ModuleType):
            if not _in_tests(o):
                return False
            return any(self.obj(v) for v in vars(o).values()
                       if isinstance(v, (types.FunctionType, type))
                       and getattr(v, "__module__", None) == o.__name__)
        if isinstance(o, type):
            return _in_tests(o) and any(self.obj(v) for v in vars(o).values()
                                        if isinstance(v, (types.FunctionType, property,
                                                          staticmethod, classmethod)))
        if isinstance(o, (staticmethod, classmethod)):
            return self.obj(o.__func__)
        if isinstance(o, property):
            return any(self.obj(f) for f in (o.fget, o.fset) if f is not None)
        func = getattr(o, "__wrapped__", o)
        code = getattr(func, "__code__", None)
        if code is None:
            return False
        ours = _in_tests(func)
        # slipd's and firmware_io's own functions are followed by name only
        # (their strings are not commands): identify_lockstep runs a rig.
        if not ours and not str(getattr(func, "__module__", "")).startswith(LIBRARY):
            return False
        glb = getattr(func, "__globals__", {})
        for c in _codes(code):
            names = set(c.co_names)
            if names & HIL_NAMES:
                return True
            if ours and any(isinstance(k, str) and k in HIL_STRINGS for k in c.co_consts):
                return True
            # A script loaded by file name ("rollout.py" under bench/ or tests/).
            if ours and any(self.obj(d / k) for k in c.co_consts
                            if isinstance(k, str) and k.endswith(".py") and "/" not in k
                            for d in (ROOT / "bench", TESTS)):
                return True
            # In the code's own order, never a set's: a cycle is memoised as
            # not found, so the walk's order must not depend on the hash seed
            # (each xdist worker has its own, and all must collect alike).
            for n in dict.fromkeys(c.co_names):
                v = glb.get(n)
                if v is None:
                    continue
                if isinstance(v, types.ModuleType):
                    if ours and self.obj(v):
                        return True
                    continue
                if (ours or isinstance(v, types.FunctionType)) and self.obj(v):
                    return True
        return False


def _is_hil(item: pytest.Function, finder: _Finder) -> bool:
    if finder.obj(item.function):
        return True
    info = getattr(item, "_fixtureinfo", None)
    defs = info.name2fixturedefs if info is not None else {}
    for name in item.fixturenames:
        if name == "_hil_marker_holds":
            continue  # the check below names what it refuses
        for fd in defs.get(name, ()):
            if finder.obj(fd.func):
                return True
    return False


def _shares_a_fixture(item: pytest.Function) -> bool:
    """Whether the test uses a module-, package- or session-scoped fixture of
    tests/ (one set-up that its module's tests share)."""
    info = getattr(item, "_fixtureinfo", None)
    defs = info.name2fixturedefs if info is not None else {}
    return any(fd.scope in ("module", "package", "session") and _in_tests(fd.func)
               for name in item.fixturenames for fd in defs.get(name, ()))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    finder = _Finder()
    for item in items:
        if not isinstance(item, pytest.Function):
            continue
        if item.get_closest_marker("hil") is None and _is_hil(item, finder):
            item.add_marker(pytest.mark.hil)
        # Under pytest-xdist (--dist loadgroup) the tests of a module that
        # share a set-up run on one worker, so it is made once.
        if _shares_a_fixture(item):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
    # Modules with hil tests (the long ones) first, each module's tests kept
    # together and in order: the workers then finish on short tests, not on
    # one long one started last.
    slow = {i.nodeid.split("::")[0] for i in items if i.get_closest_marker("hil") is not None}
    items.sort(key=lambda i: i.nodeid.split("::")[0] not in slow)


def _refuse(what: str) -> Any:
    def refuse(*args: Any, **kwargs: Any) -> Any:
        pytest.fail(f"this test builds a {what} but is not marked hil: mark it "
                    "(@pytest.mark.hil) or reach it through a fixture tests/conftest.py knows",
                    pytrace=False)
    return refuse


@pytest.fixture(autouse=True)
def _hil_marker_holds(request: pytest.FixtureRequest) -> Iterator[None]:
    """An unmarked test builds no VirtualRobot and no Supervisor here."""
    if request.node.get_closest_marker("hil") is not None:
        yield
        return
    from hil.robot import VirtualRobot
    from slipd.supervisor import Supervisor

    mp = pytest.MonkeyPatch()
    mp.setattr(VirtualRobot, "__init__", _refuse("VirtualRobot"))
    mp.setattr(Supervisor, "__init__", _refuse("Supervisor"))
    try:
        yield
    finally:
        mp.undo()
