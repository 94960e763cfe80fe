"""The analytic formation controller of Esin & Ünel, sections 3-4, vectorised over (B, N).

* :mod:`.params` — :class:`ControllerParams`, every parameter with its source.
* :mod:`.coordination` — eq. (18), springs to the two nearest neighbours.
* :mod:`.formation` — eq. (19)-(25) phase 1 (paper / robust) and eq. (26)-(31) phase 2.
* :mod:`.tracking` — eq. (8)-(15), filter, backward differences, Samson's law.
* :mod:`.controller` — :class:`ControllerState` and :func:`controller_step`.
"""

from __future__ import annotations

from formation_env.control.controller import (
    ControllerState,
    RingInputs,
    controller_step,
    init_controller_state,
    point_law,
)
from formation_env.control.params import ControllerParams, desired_spacing

__all__ = [
    "ControllerParams",
    "ControllerState",
    "RingInputs",
    "controller_step",
    "desired_spacing",
    "init_controller_state",
    "point_law",
]
