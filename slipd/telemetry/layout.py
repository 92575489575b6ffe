"""The Foxglove layout slipd ships (``foxglove-layout.json`` beside this
module; Foxglove: Layouts -> Import from file): plots of speed, torque, slip
and mu_hat, the path (reference and estimate, y against x) and a 3D view of
the pose and the reference pose. It fits a recording (its first run: the
demo's runs carry a prefix) and the live view alike.

Built with foxglove-sdk's ``foxglove.layouts`` (the ``[telemetry]`` extra);
``python -m slipd.telemetry.layout`` prints it, a test keeps the shipped
file equal to it.
"""

from __future__ import annotations

import json
from importlib import resources
from typing import Any

LAYOUT_FILE = "foxglove-layout.json"


def shipped_layout() -> dict[str, Any]:
    """The layout file in the installed package."""
    text = resources.files("slipd.telemetry").joinpath(LAYOUT_FILE).read_text()
    doc: dict[str, Any] = json.loads(text)
    return doc


def build_layout(prefix: str = "") -> dict[str, Any]:
    import foxglove.layouts as fl

    def plot(title: str, series: list[tuple[str, str]], y_label: str) -> Any:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=prefix + path, label=label) for path, label in series],
            y_axis_label=y_label, show_legend=True))

    speed = plot("speed", [("/slipd/reference.ref_v_mps", "reference v"),
                           ("/slipd/estimate.v_mps", "estimated v"),
                           ("/slipd/wheels.nu_l_mps", "left rim"),
                           ("/slipd/wheels.nu_r_mps", "right rim")], "m/s")
    torque = plot("torque", [("/slipd/torque.tau_l_nm", "left sent"),
                             ("/slipd/torque.tau_r_nm", "right sent"),
                             ("/slipd/torque.tau_law_l_nm", "left law"),
                             ("/slipd/torque.tau_law_r_nm", "right law")], "N m")
    slip = plot("slip", [("/slipd/wheels.slip_l", "left"), ("/slipd/wheels.slip_r", "right")],
                "slip ratio")
    mu = plot("mu_hat", [("/slipd/traction.mu_hat_l", "left"),
                         ("/slipd/traction.mu_hat_r", "right"),
                         ("/slipd/traction.mu_conf_l", "confidence left")], "-")
    path = fl.PlotPanel(title="path (y against x)", config=fl.PlotConfig(
        x_axis_val="custom", x_axis_label="x [m]", y_axis_label="y [m]", show_legend=True,
        paths=[fl.PlotSeries(value=prefix + "/slipd/reference.ref_y_m", label="reference",
                             x_value_path=prefix + "/slipd/reference.ref_x_m"),
               fl.PlotSeries(value=prefix + "/slipd/estimate.y_m", label="estimate",
                             x_value_path=prefix + "/slipd/estimate.x_m")]))
    view = fl.ThreeDeePanel(title="pose and reference", config=fl.ThreeDeeConfig(
        follow_tf="world", topics={
            prefix + "/slipd/pose": fl.BaseRendererPoseTopicSettings(
                visible=True, type="arrow", color="#1f77b4"),
            prefix + "/slipd/reference/pose": fl.BaseRendererPoseTopicSettings(
                visible=True, type="arrow", color="#ff7f0e")}))

    def split(direction: str, *items: Any) -> Any:
        return fl.SplitContainer(direction=direction,
                                 items=[fl.SplitItem(content=i, proportion=1) for i in items])

    layout = fl.Layout(content=split("row", split("column", speed, torque),
                                     split("column", slip, mu),
                                     split("column", path, view)))
    doc: dict[str, Any] = json.loads(layout.to_json())
    return doc


if __name__ == "__main__":
    print(json.dumps(build_layout(), indent=1, sort_keys=True))
