"""slipd.traction_map: grip remembered by floor position (issue 13), its
decay, and its file (checksummed, bounded read, one-line refusals that leave
the map as it was)."""

import math

import msgpack
import numpy as np
import pytest

from slipd.traction_map import MAX_FILE_BYTES, TractionMap, TractionMapError


def _ice_map():
    m = TractionMap(cell_m=0.25, memory_s=100.0)
    for x in np.arange(3.0, 5.0, 0.1):
        assert m.observe(float(x), 0.0, 0.055, t_s=10.0)
    return m


def test_observe_prior_and_decay():
    m = _ice_map()
    assert m.prior(4.0, 0.01, 10.0) == (0.055, 1.0)
    assert m.prior(1.0, 0.0, 10.0) == (math.inf, 0.0)
    mu, conf = m.prior(4.0, 0.0, 10.0 + 100.0 * math.log(2.0))
    assert mu == 0.055 and conf == pytest.approx(0.5)
    along = m.prior_along(np.array([1.0, 4.0]), np.array([0.0, 0.0]), 10.0)
    assert along[0] == math.inf and along[1] == 0.055
    # faded below min_confidence: unknown
    assert m.prior_along(np.array([4.0]), np.array([0.0]), 10.0 + 1000.0)[0] == math.inf
    # a smaller measurement wins while trusted; a faded cell takes the new one
    m.observe(4.0, 0.0, 0.04, 11.0)
    m.observe(4.0, 0.0, 0.9, 12.0)
    assert m.prior(4.0, 0.0, 12.0)[0] == 0.04
    m.observe(4.0, 0.0, 0.9, 2000.0)
    assert m.prior(4.0, 0.0, 2000.0)[0] == 0.9
    assert not m.observe(math.nan, 0.0, 0.1, 0.0) and not m.observe(0.0, 0.0, -1.0, 0.0)
    s = m.summary(12.0)
    assert s["cells"] == len(m) and s["mu_min"] == 0.055


def test_file_roundtrip_keeps_ages(tmp_path):
    m = _ice_map()
    path = tmp_path / "traction_map.msgpack"
    m.save(path, t_s=60.0)                       # cells 50 s old
    n = TractionMap(cell_m=0.25, memory_s=100.0)
    n.load(path, t_s=1000.0)                     # another clock
    mu, conf = n.prior(4.0, 0.0, 1000.0)
    assert mu == 0.055 and conf == pytest.approx(math.exp(-0.5))
    assert len(n) == len(m)


def _refused(path, t=0.0):
    n = _ice_map()
    before = n.summary(10.0)
    with pytest.raises(TractionMapError) as exc:
        n.load(path, t)
    assert "\n" not in str(exc.value) and str(path) in str(exc.value)
    assert n.summary(10.0) == before            # nothing changed
    return str(exc.value)


def test_corrupt_files_refused_in_one_line(tmp_path):
    good = tmp_path / "good.msgpack"
    _ice_map().save(good, 10.0)
    raw = bytearray(good.read_bytes())
    flipped = tmp_path / "flipped.msgpack"
    raw[-5] ^= 0xFF
    flipped.write_bytes(bytes(raw))
    assert "checksum" in _refused(flipped) or "not a slipd" in _refused(flipped)
    torn = tmp_path / "torn.msgpack"
    torn.write_bytes(good.read_bytes()[:20])
    assert "not a slipd traction map" in _refused(torn)
    other = tmp_path / "other.msgpack"
    other.write_bytes(msgpack.packb({"format": "slipd-weights", "version": 1}))
    assert "not a slipd traction map" in _refused(other)
    big = tmp_path / "big.msgpack"
    big.write_bytes(b"\0" * (MAX_FILE_BYTES + 1))
    assert "larger than" in _refused(big)
    assert "cannot read" in _refused(tmp_path / "missing.msgpack")
    coarse = tmp_path / "coarse.msgpack"
    TractionMap(cell_m=1.0).save(coarse, 0.0)
    assert "cells" in _refused(coarse)


def test_bad_parameters():
    for kw in ({"cell_m": 0.0}, {"memory_s": math.inf}, {"min_confidence": 1.0}):
        with pytest.raises(ValueError):
            TractionMap(**kw)


def test_slipctl_status_shows_the_grip_and_the_map():
    from slipd.ctl import status_lines

    lines = status_lines({"state": "running", "traction": {
        "mu_hat": [0.055, 0.06], "confidence": [0.9, 0.8],
        "governor": {"active": True, "mu_lcb": 0.04, "probes": 1, "probing": False},
        "traction_map": {"cells": 10, "trusted_cells": 9, "cell_m": 0.25, "mu_min": 0.048}}})
    text = "\n".join(lines)
    assert "mu_hat 0.055 / 0.060" in text and "probes 1" in text and "bound 0.040" in text
    assert "9 of 10 cells trusted (0.25 m)  least mu 0.048" in text


def test_traction_map_command_lists_and_plots_the_cells(tmp_path):
    import importlib.util
    import subprocess
    import sys
    from pathlib import Path

    slipd_bin = str(Path(sys.executable).parent / "slipd")
    m = TractionMap(cell_m=0.25, memory_s=3600.0)
    for x in (3.1, 3.4, 3.6):          # the ice tail, measured
        m.observe(x, 0.0, 0.05, t_s=100.0)
    m.observe(1.0, 0.0, 0.9, t_s=100.0 - 3600.0)  # an hour old: confidence 1/e
    path = tmp_path / "traction_map.msgpack"
    m.save(path, t_s=100.0)
    p = subprocess.run([slipd_bin, "traction-map", "--file", str(path)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "4 cells of 0.25 m, 3 trusted" in p.stdout
    rows = [ln for ln in p.stdout.splitlines() if ln.strip().startswith(("1.00", "3."))]
    assert len(rows) == 4
    assert "0.050" in rows[1] and rows[0].split()[-1] == "0.368"  # e^-1
    # The plot needs matplotlib (the plot extra); without it, one line and exit 3.
    png = tmp_path / "map.png"
    p = subprocess.run([slipd_bin, "traction-map", "--file", str(path), "--plot", str(png)],
                       capture_output=True, text=True, timeout=120)
    if importlib.util.find_spec("matplotlib") is None:
        assert p.returncode == 3 and "pip install" in p.stderr, p.stderr
        assert not png.exists()
    else:
        assert p.returncode == 0, p.stderr
        assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    # From the daemon's configuration: the map in its state directory.
    cfg = tmp_path / "slipd.toml"
    cfg.write_text(f'[state]\ndirectory = "{tmp_path}"\n')
    p = subprocess.run([slipd_bin, "traction-map", "--config", str(cfg)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and "4 cells" in p.stdout, p.stdout + p.stderr
    # A bad file: one line, exit 2, nothing written.
    (tmp_path / "bad.msgpack").write_bytes(b"\x00garbage")
    p = subprocess.run([slipd_bin, "traction-map", "--file", str(tmp_path / "bad.msgpack"),
                        "--plot", str(tmp_path / "bad.png")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stderr.count("\n") == 1, p.stderr
    assert not (tmp_path / "bad.png").exists()


def test_read_takes_the_files_own_cell_size(tmp_path):
    m = TractionMap(cell_m=0.5)
    m.observe(1.2, 0.3, 0.2, t_s=5.0)
    m.save(tmp_path / "m.msgpack", t_s=5.0)
    got = TractionMap.read(tmp_path / "m.msgpack", t_s=7.0)
    assert got.cell_m == 0.5 and got.cells(7.0) == [(1.0, 0.0, 0.2, got.cells(7.0)[0][3])]
    with pytest.raises(TractionMapError, match="0.5 m cells"):
        TractionMap(cell_m=0.25).load(tmp_path / "m.msgpack", t_s=7.0)


def test_grip_shown_raises_or_forgets_a_cell_and_writes_none():
    from slipd.traction_map import FORGET_RATIO

    m = _ice_map()                                   # 0.055 over x in [3, 5)
    n = len(m)
    # Grip shown where nothing was measured: no cell (only slides write one).
    assert not m.show_grip(1.0, 0.0, 0.5, 11.0) and len(m) == n
    # Less than remembered: the wheels did not ask for more; nothing changes.
    assert not m.show_grip(4.0, 0.0, 0.03, 11.0)
    assert m.prior(4.0, 0.0, 11.0)[0] == 0.055
    # More: the floor there gives at least that (a rolling wheel on ice reads
    # up to ~20 % high, so the cell is raised, not yet forgotten) ...
    assert m.show_grip(4.0, 0.0, 0.066, 11.0)
    assert m.prior(4.0, 0.0, 11.0) == (0.066, 1.0)
    # ... and FORGET_RATIO times the remembered value: not the floor the slide
    # measured (dry floor where a misplaced slide wrote ice): forgotten.
    assert m.show_grip(4.6, 0.0, FORGET_RATIO * 0.055, 11.0)
    assert m.prior(4.6, 0.0, 11.0) == (math.inf, 0.0) and len(m) == n - 1
    assert not m.show_grip(math.nan, 0.0, 0.5, 11.0) and not m.show_grip(4.0, 0.0, 0.0, 11.0)


def test_prior_along_a_path_carries_a_remembered_value_forward():
    m = TractionMap(cell_m=0.25)
    m.observe(2.1, 0.0, 0.05, t_s=0.0)               # one cell: x in [2.0, 2.25)
    x = np.arange(0.0, 5.0, 0.01)
    y = np.zeros_like(x)
    plain = m.prior_along(x, y, 0.0)
    assert np.isfinite(plain).sum() == 25            # the cell alone
    carried = m.prior_along(x, y, 0.0, carry_m=1.5)
    known = x[np.isfinite(carried)]
    assert known.min() == pytest.approx(2.0) and known.max() == pytest.approx(3.74, abs=0.011)
    assert np.all(carried[np.isfinite(carried)] == 0.05)
    # Backwards along the same points: the carry follows the path's order.
    back = m.prior_along(x[::-1], y, 0.0, carry_m=1.5)[::-1]
    assert x[np.isfinite(back)].min() == pytest.approx(0.5, abs=0.011)
    # The least value in reach wins; the map itself is unchanged.
    m.observe(2.6, 0.0, 0.03, t_s=0.0)
    c2 = m.prior_along(x, y, 0.0, carry_m=1.5)
    assert c2[np.searchsorted(x, 2.4)] == 0.05 and c2[np.searchsorted(x, 3.0)] == 0.03
    assert len(m) == 2


def test_plot_colour_scale_follows_the_map():
    from slipd.plotting import traction_map_colour_range

    ice = [(2.0, 0.0, 0.044, 1.0), (2.5, 0.0, 0.051, 1.0), (3.0, 0.0, 0.089, 0.9)]
    assert traction_map_colour_range(ice) == (0.044, 0.089)
    lo, hi = traction_map_colour_range(ice[:1])
    assert lo < 0.044 < hi and hi - lo == pytest.approx(0.02)
    assert traction_map_colour_range([]) == (0.0, 1.2)
