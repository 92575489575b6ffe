"""`slipd demo` as the README's first command runs it: lockstep, so the same
figures every run, on an idle or a loaded machine."""

import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

SLIPD = str(Path(sys.executable).parent / "slipd")


def _demo(tmp_path: Path, name: str, *extra: str) -> tuple[subprocess.CompletedProcess, dict]:
    out = tmp_path / f"{name}.json"
    out_dir = tmp_path / name / "plots"  # a missing --output-dir is created before the run
    p = subprocess.run([SLIPD, "demo", "--output-dir", str(out_dir), "--json", str(out),
                        *extra], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    return p, json.loads(out.read_text())


def _burn(n: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def _mcap_counts(path: Path) -> dict[str, dict[str, int]]:
    """Message count by run prefix and topic; every run's metadata record."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    runs: dict[str, dict[str, int]] = {}
    for cid, c in summary.channels.items():
        prefix = "/".join(c.topic.split("/")[:3])
        runs.setdefault(prefix, {})[c.topic[len(prefix):]] = \
            summary.statistics.channel_message_counts.get(cid, 0)
    assert set(meta) == {f"slipd:{r}" for r in runs}
    for r, topics in runs.items():
        rows = int(meta[f"slipd:{r}"]["rows"])
        assert all(n == rows for t, n in topics.items() if t != "/slipd/events"), (r, topics)
    return runs


def _rush_claims(stdout: str, rush: dict) -> None:
    off, on = rush["governor off"], rush["governor on"]
    assert off["faulted"] == 1.0 and off["fault"] == "40 TRACKING_ERROR", off
    assert off["overshoot"] > 0.3, rush
    assert on["faulted"] == 0.0 and on["stop_outcome"] == "at rest", on
    assert on["overshoot"] < 0.02 and on["final_position_error"] < 0.03, rush
    for m in (off, on):  # the run goes on until the truth is at rest
        assert m["came_to_rest"] == 1.0 and m["final_true_speed"] <= 0.03, m
        assert m["final_estimate_error"] <= 0.05, m
    # nothing loosened, and said so; a verdict per comparison
    assert stdout.count("limits: the daemon's defaults, none changed") == 4, stdout
    assert "verdict ice-rush: governor on better than governor off" in stdout, stdout
    assert "verdict ice-strip: nn better than pd" in stdout, stdout


def test_max_slip_counts_only_while_a_wheel_or_its_contact_moves():
    """A slip ratio of 1.47 at 1 cm/s (the plant's denominator floor) is not
    a slip; one of 0.3 at 0.5 m/s is."""
    import numpy as np

    from slipd.metrics import max_slip

    slip = np.array([0.1, 1.47, 0.3, 2.0])
    nu = np.array([1.0, 0.01, 0.5, 0.0])
    u = np.array([0.9, 0.004, 0.35, 0.049])
    assert max_slip(slip, nu, u) == 0.3
    assert max_slip(slip[[1, 3]], nu[[1, 3]], u[[1, 3]]) == 0.0


def _check_rosbags(bags: Path, doc: dict) -> None:
    """Every run a rosbag2 directory rosbags' own Reader and typestore read:
    odom at 50 Hz ending where the run's estimate ended, tf, joint_states,
    diagnostics."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    from slipd.demo import ICE_RUSH_LINE, ICE_STRIP_LINE

    ts = get_typestore(Stores.ROS2_JAZZY)
    names = sorted(p.name for p in bags.iterdir())
    assert names == ["ice-rush_governor-off", "ice-rush_governor-on", "ice-strip_nn",
                     "ice-strip_pd"], names
    for name in names:
        assert "storage_identifier: mcap" in (bags / name / "metadata.yaml").read_text()
        with Reader(bags / name) as reader:
            types = {c.topic: c.msgtype for c in reader.connections}
            assert types == {"/odom": "nav_msgs/msg/Odometry", "/tf": "tf2_msgs/msg/TFMessage",
                             "/joint_states": "sensor_msgs/msg/JointState",
                             "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"}
            assert all(c.ext.serialization_format == "cdr" for c in reader.connections)
            counts = {c.topic: c.msgcount for c in reader.connections}
            duration_s = reader.duration * 1e-9
            last = None
            for conn, _, raw in reader.messages(
                    connections=[c for c in reader.connections if c.topic == "/odom"]):
                last = ts.deserialize_cdr(raw, conn.msgtype)
        assert counts["/odom"] == counts["/tf"] == counts["/joint_states"]
        assert abs(counts["/odom"] - 50 * duration_s) <= 2, (name, counts, duration_s)
        assert counts["/diagnostics"] >= duration_s  # diagnostics_rate_hz 1
        experiment, run = name.split("_")
        m = doc[experiment][{"governor-off": "governor off",
                             "governor-on": "governor on"}.get(run, run)]
        # the last odom is the run's final estimate: off the goal by at most
        # the truth's distance to it plus the estimate's to the truth
        goal = (ICE_STRIP_LINE if experiment == "ice-strip" else ICE_RUSH_LINE)["length_m"]
        pos = last.pose.pose.position
        assert math.hypot(pos.x - goal, pos.y) <= \
            m["final_position_error"] + m["final_estimate_error"] + 0.01, (name, pos, m)
        assert last.header.frame_id == "odom" and last.child_frame_id == "base_link"


def test_demo_figures_are_identical_on_an_idle_and_a_loaded_machine(tmp_path):
    # rosbag2 directories of the same runs, when the [ros2] extra is installed
    bags = ["--rosbag", str(tmp_path / "bags")] if importlib.util.find_spec("rosbags") else []
    p, doc = _demo(tmp_path, "first", "--mcap", str(tmp_path / "first.mcap"), *bags)
    if bags:
        assert f"wrote 4 rosbag2 directories in {tmp_path / 'bags'}" in p.stdout
        _check_rosbags(tmp_path / "bags", doc)
    assert "\r" not in p.stdout  # not a terminal: progress lines, not a redrawn bar
    assert "lockstep" in p.stdout and "true" in p.stdout
    assert doc["clock"] == "lockstep"
    strip, rush = doc["ice-strip"], doc["ice-rush"]
    assert set(strip) == {"nn", "pd"} and set(rush) == {"governor off", "governor on"}
    for m in strip.values():
        assert m["faulted"] == 0.0, p.stdout
        assert m["final_position_error"] < 0.03, p.stdout
        assert m["max_position_error"] < 0.1, p.stdout
    assert strip["nn"]["final_weight_norm"] > 0 and strip["pd"]["final_weight_norm"] == 0
    # The adaptive controller tracks better than pd across the strip.
    assert strip["nn"]["rms_position_error"] < strip["pd"]["rms_position_error"], strip
    # On ice, the infeasible profile runs away from the robot without the
    # governor (a tracking fault, the robot sliding 0.3 m and more past the
    # goal) and stops at the goal with it; the daemon's own limits both times.
    _rush_claims(p.stdout, rush)
    png = tmp_path / "first" / "plots" / "slipd-demo.png"
    assert png.exists() or "no plot" in p.stdout

    # Every core busy: a burner per core, less the other xdist workers' cores
    # (they run tests meanwhile).
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    burners = _burn(max(1, (os.cpu_count() or 2) - (workers - 1)))
    try:
        _, again = _demo(tmp_path, "loaded", "--no-plot", "--mcap", str(tmp_path / "again.mcap"))
    finally:
        for b in burners:
            b.kill()
            b.wait()
    assert again == doc
    # Both runs of each experiment in one MCAP file, each with its own
    # channels and metadata, every cycle of each run in each topic; lockstep
    # on an idle and a loaded machine writes the same bytes.
    runs = _mcap_counts(tmp_path / "first.mcap")
    assert set(runs) == {"/ice-strip/nn", "/ice-strip/pd", "/ice-rush/governor-off",
                         "/ice-rush/governor-on"}
    for topics in runs.values():
        assert len(topics) == 16 and topics["/slipd/wheels"] > 3000
    assert (tmp_path / "first.mcap").read_bytes() == (tmp_path / "again.mcap").read_bytes()


def test_unusable_output_paths_are_refused_before_the_run(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    for extra in (["--output-dir", str(blocker / "sub")],
                  ["--output-dir", str(tmp_path), "--json", str(tmp_path / "missing" / "d.json")]):
        p = subprocess.run([SLIPD, "demo", *extra], capture_output=True, text=True, timeout=60)
        assert p.returncode == 2, p.stdout + p.stderr
        assert p.stdout == ""  # refused before the run started
        err = p.stderr.strip()
        assert "\n" not in err and err.startswith("slipd demo: --"), err


def test_missing_output_dir_is_created_before_the_run(tmp_path):
    from slipd.commands.demo import check_outputs

    out = tmp_path / "new" / "dir"
    assert check_outputs(str(out), str(out / "demo.json"), plot=True) is None
    assert out.is_dir()
    assert check_outputs(str(tmp_path / "unused"), None, plot=False) is None
    assert not (tmp_path / "unused").exists()  # no plot: the directory is not needed


def test_demo_on_cia402_drives_prints_the_same_table(tmp_path):
    """`slipd demo --drives cia402`: the same scenarios and table rows on the
    virtual CiA 402 nodes, the same claims as on the ODrives."""
    p, doc = _demo(tmp_path, "cia402", "--no-plot", "--drives", "cia402")
    assert "virtual CiA 402 drives" in p.stdout
    odrive_rows = [line.split("  ")[0] for line in p.stdout.splitlines() if " [" in line]
    assert odrive_rows.count("rms_position_error [m]") == 2
    strip, rush = doc["ice-strip"], doc["ice-rush"]
    assert set(strip) == {"nn", "pd"} and set(rush) == {"governor off", "governor on"}
    assert all(m["faulted"] == 0.0 for m in strip.values()), p.stdout
    assert strip["nn"]["rms_position_error"] < strip["pd"]["rms_position_error"], strip
    _rush_claims(p.stdout, rush)


def test_unusable_rosbag_directories_are_refused_before_the_run(tmp_path):
    """--rosbag DIR: DIR may exist (the runs' directories go in it), but not
    a run's own directory (rosbag2 writes a new one), nor DIR as a file."""
    if importlib.util.find_spec("rosbags") is None:
        return  # the [ros2] extra's; its absence is refused in one line too
    from slipd.commands.demo import check_rosbag_dir

    kinds = ("nn", "pd")
    assert check_rosbag_dir(str(tmp_path / "bags"), kinds) is None
    assert not (tmp_path / "bags").exists()  # created by the run, not the check
    (tmp_path / "bags" / "ice-rush_governor-on").mkdir(parents=True)
    err = check_rosbag_dir(str(tmp_path / "bags"), kinds)
    assert err is not None and "ice-rush_governor-on exists" in err and "\n" not in err
    (tmp_path / "file").write_text("")
    assert "not a directory" in check_rosbag_dir(str(tmp_path / "file"), kinds)
    assert "does not exist" in check_rosbag_dir(str(tmp_path / "no" / "bags"), kinds)
    p = subprocess.run([SLIPD, "demo", "--no-plot", "--rosbag", str(tmp_path / "bags")],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and p.stdout == "", p.stdout + p.stderr
    assert p.stderr.strip().startswith("slipd demo: --rosbag "), p.stderr
