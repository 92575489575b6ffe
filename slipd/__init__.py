"""slipd: slip-compensating motion control for differential-drive robots.

The compiled core (`slipd._core`) is private; use the names re-exported here.
"""

import os as _os

# The control loop must not share two cores with OpenBLAS worker threads that
# spin after every NumPy call; a caller may still override this.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from slipd._core import (  # noqa: E402
    HISTORY_COLUMNS,
    MAX_NODES,
    MAX_PATCHES,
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
    "MAX_PATCHES",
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
