"""slipd: slip-compensating motion control for differential-drive robots.

The compiled core is the package beneath, `slipd_core` (shared with
firmware_io); the names a user needs are re-exported here.
"""

import os as _os

# The control loop must not share two cores with OpenBLAS worker threads that
# spin after every NumPy call; a caller may still override this.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

try:
    import slipd_core as _core_check  # noqa: F401
except ImportError as _exc:  # the source tree has no compiled core
    raise ImportError(
        "slipd's compiled core (slipd_core) is not installed: install the package"
        " (pip install .) and run it from the environment, e.g. .venv/bin/pytest rather"
        " than python -m pytest inside the source tree"
    ) from _exc

from slipd_core import (  # noqa: E402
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
