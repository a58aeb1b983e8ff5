"""IM-NDI controller, baselines and metrics (Sun et al. 2022, Section II). numpy/scipy only.

All controllers: ``step(y (p,) mm, y_ref (p,) mm, ref_preview=None) -> u (m,) deg``.
"""

from controller.base import Controller, InputLimits
from controller.baselines import (
    BacklashInverse,
    FeedForward,
    IndiController,
    PidController,
    estimate_backlash_width,
    fit_static_map,
)
from controller.errors import ControllerError
from controller.horizon import HorizonConfig, HorizonImndiController
from controller.imndi import ImndiConfig, ImndiController, error_dynamics_roots
from controller.inversion import bound_effectiveness, safe_inverse_solve
from controller.metrics import (
    LoopMetrics,
    backlash_metrics,
    cycle_metrics,
    improvement_percent,
    loop_geometry,
    rms_error,
    steady_cycle,
)
from controller.rls import IncrementalModel, rls_update

__all__ = [
    "BacklashInverse",
    "estimate_backlash_width",
    "Controller",
    "ControllerError",
    "FeedForward",
    "HorizonConfig",
    "HorizonImndiController",
    "ImndiConfig",
    "ImndiController",
    "IncrementalModel",
    "IndiController",
    "InputLimits",
    "LoopMetrics",
    "PidController",
    "backlash_metrics",
    "bound_effectiveness",
    "cycle_metrics",
    "error_dynamics_roots",
    "fit_static_map",
    "improvement_percent",
    "loop_geometry",
    "steady_cycle",
    "rls_update",
    "rms_error",
    "safe_inverse_solve",
]
