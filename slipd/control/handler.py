"""Map control-socket requests onto the supervisor's command API."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from slipd.control.protocol import Request
from slipd.control.server import HandlerRejection


class SupervisorAPI(Protocol):
    def status(self) -> dict[str, Any]: ...
    def odometry(self) -> dict[str, Any]: ...
    def start(self, spec: dict[str, Any],
              commit: Callable[[], bool] | None = None) -> dict[str, Any]: ...
    def set_velocity(self, v_mps: float, w_radps: float,
                     timeout_s: float | None = None) -> dict[str, Any]: ...
    def stop(self) -> dict[str, Any]: ...
    def estop(self) -> dict[str, Any]: ...
    def reset(self) -> dict[str, Any]: ...
    def clear_errors(self) -> dict[str, Any]: ...
    def set_gains(self, values: dict[str, Any]) -> dict[str, Any]: ...
    def get_gains(self) -> dict[str, Any]: ...
    def save_weights(self, name: str | None = None) -> dict[str, Any]: ...
    def load_weights(self, name: str | None = None,
                     commit: Callable[[], bool] | None = None) -> dict[str, Any]: ...
    def position_fix(self, x_m: float, y_m: float, t_s: float | None = None,
                     sigma_m: float | None = None) -> Any: ...
    def fix(self, x_m: float, y_m: float, sigma_m: float | None = None,
            wait_s: float = 1.0) -> dict[str, Any]: ...
    def pose_set(self, x_m: float, y_m: float,
                 theta_rad: float | None = None) -> dict[str, Any]: ...
    def relocalise(self) -> dict[str, Any]: ...
    def record(self, seconds: float | None, name: str | None) -> dict[str, Any]: ...
    def record_stop(self) -> dict[str, Any]: ...


class CommandHandler:
    """Callable for ControlServer: a request in, a result (or a rejection) out.
    `rejections` are the supervisor's own exception types for refused commands."""

    def __init__(self, supervisor: SupervisorAPI, rejections: tuple[type[Exception], ...]) -> None:
        self.sup = supervisor
        self.rejections = rejections + (ValueError,)

    def __call__(self, req: Request) -> Any:
        a = req.args
        s = self.sup
        try:
            if req.cmd == "ping":
                return {"pong": True}
            if req.cmd == "status":
                return s.status()
            if req.cmd == "odometry":
                return s.odometry()
            if req.cmd == "start":
                return s.start(a["trajectory"], commit=req.commit)
            if req.cmd == "velocity":
                return s.set_velocity(a["v_mps"], a["w_radps"], a.get("timeout_s"))
            if req.cmd == "stop":
                return s.stop()
            if req.cmd == "estop":
                return s.estop()
            if req.cmd == "reset":
                return s.reset()
            if req.cmd == "clear_errors":
                return s.clear_errors()
            if req.cmd == "gains_get":
                return s.get_gains()
            if req.cmd == "gains_set":
                return s.set_gains(a["values"])
            if req.cmd == "weights_save":
                return s.save_weights(a.get("name"))
            if req.cmd == "weights_load":
                return s.load_weights(a.get("name"), commit=req.commit)
            if req.cmd == "record_start":
                return s.record(a.get("seconds"), a.get("name"))
            if req.cmd == "record_stop":
                return s.record_stop()
            if req.cmd == "position_fix":
                s.position_fix(a["x_m"], a["y_m"], a.get("t_s"), a.get("sigma_m"))
                return {"accepted": True}
            if req.cmd == "fix":
                if req.commit is not None and not req.commit():
                    raise HandlerRejection("fix: past its deadline; not sent")
                return s.fix(a["x_m"], a["y_m"], a.get("sigma_m"))
            if req.cmd == "pose_set":
                return s.pose_set(a["x_m"], a["y_m"], a.get("theta_rad"))
            if req.cmd == "relocalise":
                return s.relocalise()
        except self.rejections as exc:
            raise HandlerRejection(str(exc)) from None
        raise HandlerRejection(f"{req.cmd} is not implemented by this daemon")
