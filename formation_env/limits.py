"""The robots' default control period and actuator limits (our choice, the paper gives
none).

Why a module of its own: the task config needs these numbers, and importing them from
:mod:`formation_env.dynamics` would load numba (the dynamics are compiled code) for anyone
who only builds a config.

``DEFAULT_DT = 0.05 s``: the fastest closed-loop rate of the controller is λ = 3 1/s
(eq. (20), (28)) and the Samson gains are of the same order, so λ·dt = 0.15 keeps the
sampled loop well inside its stability region and the filter of eq. (10) with η ≈ 0.9
has a time constant of ≈ 0.5 s ≫ dt. 40 s of simulation is then 800 steps.
``DEFAULT_V_MAX = 1.0``: shapes are about unit size (architecture), so a robot crosses
a shape in about 2 s, and the paper's start (2.5, −2) reaches the curve in a few
seconds, as in Fig. 5 and Fig. 8.
``DEFAULT_W_MAX = 3.0 rad/s``: lets a unicycle at full speed turn on a radius of
v_max/w_max ≈ 0.33, smaller than the features of the 7-harmonic star, i.e. the
curvature of the formation curves is feasible with margin.
"""

from __future__ import annotations

__all__ = ["DEFAULT_DT", "DEFAULT_V_MAX", "DEFAULT_W_MAX"]

#: control / integration period in seconds (see the module docstring)
DEFAULT_DT: float = 0.05
#: maximum linear speed (units of shape size per second) for both robot models
DEFAULT_V_MAX: float = 1.0
#: maximum angular rate of a unicycle in rad/s
DEFAULT_W_MAX: float = 3.0
