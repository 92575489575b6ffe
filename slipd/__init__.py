"""slipd: slip-compensating motion control for differential-drive robots.

The compiled core (`slipd._core`) is private; use the names re-exported here.
"""

from slipd._core import (
    HISTORY_COLUMNS,
    MAX_NODES,
    SURFACES,
    Controller,
    Floor,
    Gains,
    PaperPlant,
    PaperPlantParams,
    PlantState,
    RateTimer,
    RobotParams,
    SensorModel,
    SensorParams,
    StepResult,
    Surface,
    TimerStats,
    TractionPlant,
    TractionPlantParams,
    __version__,
    kinematic_step,
    simulate,
    wrap_angle,
)

__all__ = [
    "HISTORY_COLUMNS",
    "MAX_NODES",
    "SURFACES",
    "Controller",
    "Floor",
    "Gains",
    "PaperPlant",
    "PaperPlantParams",
    "PlantState",
    "RateTimer",
    "RobotParams",
    "SensorModel",
    "SensorParams",
    "StepResult",
    "Surface",
    "TimerStats",
    "TractionPlant",
    "TractionPlantParams",
    "__version__",
    "kinematic_step",
    "simulate",
    "wrap_angle",
]
