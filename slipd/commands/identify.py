"""`slipd identify`: measure the robot's inertias and losses (slipd.identify).

On a robot: stop the daemon (identify opens the drives itself, as `slipd run`
does), put the robot on blocks and run ``--stage wheels``, then put it on the
floor with room around it and run ``--stage body``. The wheels stage's fit is
kept in the state directory for the body stage. ``--lockstep`` runs both
stages against the in-process virtual robot (``--plant`` makes its plant
unlike the configuration).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

EXIT_REFUSED = 3
_WHEELS_FILE = "identify_wheels.npy"
_READY_TIMEOUT_S = 10.0


def _say_refused(text: str) -> int:
    print(f"slipd identify: refused: {' '.join(text.split())}", file=sys.stderr)
    return EXIT_REFUSED


def _fail(text: str, code: int = 2) -> int:
    print(f"slipd identify: {' '.join(text.split())}", file=sys.stderr)
    return code


def _report(result: Any, cfg: Any, args: argparse.Namespace) -> int:
    print(result.table())
    kept = result.kept_from_config()
    if kept:
        print(f"kept from the configuration (95 % interval wider than a quarter of the value): "
              f"{', '.join(kept)}")
    fragment = result.toml_fragment(cfg)
    if args.write:
        Path(args.write).write_text(fragment)
        print(f"wrote {args.write}")
    else:
        print()
        print(fragment, end="")
    if args.json:
        doc = {"parameters": [{"name": p.name, "value": p.value, "ci95": p.ci95,
                               "unit": p.unit, "key": p.key} for p in result.parameters],
               "fits": result.fits, "robot": result.robot_values()}
        Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
    return 0


def _run_lockstep(args: argparse.Namespace) -> int:
    from slipd import config as config_mod
    from slipd.identify import IdentifyRefused, identify_lockstep
    from slipd.plant_overrides import parse_plant_overrides

    try:
        plant = parse_plant_overrides(args.plant)
    except ValueError as exc:
        return _fail(str(exc))
    sections = None
    if args.config:
        try:
            cfg = config_mod.load(args.config)
        except config_mod.ConfigError as exc:
            return _fail(str(exc))
        # The daemon's model and limits from the file; devices from the rig.
        sections = {k: cfg.as_dict()[k] for k in ("robot", "limits", "controller", "loop")}
        sections["loop"] = {"rate_hz": cfg.loop.rate_hz}
    try:
        result, cfg = identify_lockstep(plant, floor=args.floor, seed=args.seed,
                                        sections=sections, distance_max_m=args.distance_max_m,
                                        speed_fraction=args.speed_fraction,
                                        protocol=args.drives)
    except IdentifyRefused as exc:
        return _say_refused(str(exc))
    except ValueError as exc:
        return _fail(str(exc))
    if plant:
        print(f"virtual robot's plant: {plant.describe()}")
    return _report(result, cfg, args)


def _run_robot(args: argparse.Namespace) -> int:
    from hil.lockstep import heard_from
    from slipd import config as config_mod
    from slipd.excitation import ExcitationLimits
    from slipd.identify import IdentifyRefused, IdentifyResult, fit_stages, fit_wheels, run_stage
    from slipd.safety import State
    from slipd.supervisor import CommandError, Supervisor

    if args.plant:
        return _fail("--plant changes the virtual robot: use it with --lockstep")
    if args.stage is None:
        return _fail("on a robot give --stage wheels (on blocks) or --stage body (on the floor)")
    try:
        cfg = config_mod.load(args.config)
        if args.position_fix_udp:
            cfg = config_mod.replace(cfg, position={"udp": args.position_fix_udp})
        limits = ExcitationLimits.from_config(cfg, args.distance_max_m, args.speed_fraction)
    except (config_mod.ConfigError, ValueError) as exc:
        return _fail(str(exc))
    wheels_file = Path(cfg.state.directory) / _WHEELS_FILE
    if args.stage == "body" and not wheels_file.exists():
        return _fail(f"no wheels stage yet ({wheels_file}): run --stage wheels with the "
                     "robot on blocks first")
    try:
        sup = Supervisor(cfg).open()
    except Exception as exc:  # noqa: BLE001 - device open errors are one-line messages
        return _fail(str(exc), 1)
    try:
        deadline = time.monotonic() + _READY_TIMEOUT_S
        while not heard_from(sup):
            if time.monotonic() > deadline:
                return _say_refused(f"the drives and the IMU were not ready within "
                                    f"{_READY_TIMEOUT_S:g} s ({sup.arm_check_pending() or ''})")
            time.sleep(0.05)

        def wait_idle(timeout_s: float) -> None:
            sup.wait_for_state({State.IDLE, State.FAULT, State.ESTOP}, timeout_s)

        try:
            samples = run_stage(sup, args.stage, limits, wait_idle)
        except CommandError as exc:
            return _say_refused(str(exc))
        except IdentifyRefused as exc:
            return _say_refused(str(exc))
    finally:
        sup.close()
    try:
        if args.stage == "wheels":
            params, figures, _ = fit_wheels(samples, cfg.robot.wheel_radius_m, cfg.loop.rate_hz)
            np.save(wheels_file, samples)
            print(f"wheels stage kept in {wheels_file}; now put the robot on the floor and "
                  "run --stage body")
            return _report(IdentifyResult(params, {"wheels": figures}), cfg, args)
        result = fit_stages(cfg, np.load(wheels_file), samples)
    except IdentifyRefused as exc:
        return _say_refused(str(exc))
    return _report(result, cfg, args)


def run(args: argparse.Namespace) -> int:
    return _run_lockstep(args) if args.lockstep else _run_robot(args)


def register(sub: argparse._SubParsersAction) -> None:
    from slipd.config import DEFAULT_CONFIG_PATH
    from slipd.scenarios import FLOORS

    p = sub.add_parser(
        "identify",
        help="measure wheel inertia and friction, mass and yaw inertia; print them and the "
             "[robot] section",
        description="A scripted, bounded torque excitation through the drives (speed, "
                    "distance and torque limits from the configuration; refused unless the "
                    "control loop is IDLE and the drives can arm), then a least-squares fit "
                    "with 95 % intervals. Refused, with the reason, when the excitation was "
                    "too small or the fit inconsistent. On a robot stop the daemon first: "
                    "identify opens the drives itself.")
    p.add_argument("--config", default=None, metavar="PATH",
                   help=f"configuration (default {DEFAULT_CONFIG_PATH}; with --lockstep the "
                        "built-in one unless given)")
    p.add_argument("--stage", choices=("wheels", "body"),
                   help="on a robot: wheels (robot on blocks) or body (on the floor)")
    p.add_argument("--lockstep", action="store_true",
                   help="both stages against the in-process virtual robot, simulated time")
    p.add_argument("--plant", action="append", default=[], metavar="NAME=VALUE",
                   help="--lockstep: the virtual robot's plant unlike the configuration, "
                        "e.g. wheel_inertia=x0.4, mass=x1.3; repeatable")
    p.add_argument("--floor", default="floor-a", choices=list(FLOORS),
                   help="--lockstep: the floor of the body stage")
    p.add_argument("--drives", default="odrive", choices=("odrive", "cia402"),
                   help="--lockstep: the virtual robot's drive protocol")
    p.add_argument("--seed", type=int, default=1, help="--lockstep: sensor noise seed")
    p.add_argument("--distance-max-m", type=float, default=0.5,
                   help="the body stage stays within this distance of its start [m]")
    p.add_argument("--speed-fraction", type=float, default=0.5,
                   help="excitation speeds as this fraction of limits.v_max_mps and "
                        "limits.w_max_radps")
    p.add_argument("--position-fix-udp", metavar="HOST:PORT",
                   help="on a robot: take position fixes on this address ([position] udp)")
    p.add_argument("--write", metavar="FILE", help="write the [robot] section (TOML) here")
    p.add_argument("--json", metavar="FILE", help="write the parameters as JSON")
    p.set_defaults(func=_with_default_config(DEFAULT_CONFIG_PATH))


def _with_default_config(default: str) -> Any:
    def go(args: argparse.Namespace) -> int:
        if not args.lockstep and args.config is None:
            args.config = default
        return run(args)
    return go
