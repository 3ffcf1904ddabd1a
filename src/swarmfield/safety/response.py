"""The vehicle's response in the ``backup`` filter's assumptions: a lag, a tracking error, a jerk bound.

The backup filter (:mod:`swarmfield.safety.backup`) plans each agent as a double integrator: the
command it holds is its acceleration. A vehicle under its own controller (``swarm.vehicle: rotorpy``,
an autopilot) realises a command late and not exactly. ``controller.cbf.vehicle`` declares how far
(``docs/laws.md``, "The vehicle's response", derives the margin):

- ``lag`` t_d (s): after each change of the command the realised acceleration is within
  ``acceleration_error`` of it once t_d has passed, and stays so while the command is held;
- ``acceleration_error`` e_a (m/s^2): that tracking error, |a_real - a_c| <= e_a after the lag;
- ``jerk`` J (m/s^3): the realised jerk bound; a full reversal of a bound-a command takes at least
  2a/J, so a declared lag shorter than that is a contradiction (refused, one line).

Over an agent's backup horizon H = T + S/a (hold the command for one period T, then brake from a
speed of at most S = ``controller.cbf.max_speed`` at a), at most three changes of command come (to
the held command, to braking, to the last period's -v/T), each followed by a lag during which the
realised acceleration is off by at most 2a + e_a, and e_a elsewhere. The realised path then stays
within

    D = 3 (2a + e_a) t_d H + e_a H^2 / 2

of the planned one for every tau in the horizon, and the pair's offset within 2D: the filter keeps
the planned pair c + 2D apart (``margin`` + 2D), so that the realised one stays c apart over the
plan. It is the last plan's guarantee, re-made from the true state at each sample (the docs say
what that leaves).
"""

from __future__ import annotations

import math

from swarmfield.errors import ScenarioError

__all__ = ["response_margin", "check_response"]


def response_margin(spec, a: float, speed: float, period: float) -> float:
    """2D, m: the margin the declared response ``spec`` adds to every pair (module docstring), for the
    largest bound ``a`` (m/s^2), speed bound ``speed`` (m/s) and control period ``period`` (s)."""
    H = period + speed / a
    D = 3.0 * (2.0 * a + spec.acceleration_error) * spec.lag * H + 0.5 * spec.acceleration_error * H * H
    return 2.0 * D


def check_response(scn) -> None:
    """The declared response's preconditions: a speed bound, a lag no shorter than the jerk allows."""
    ctl = scn.controller
    spec = ctl.cbf.vehicle
    if spec is None or ctl.safety == "none":
        return
    if ctl.cbf.form != "backup":
        raise ScenarioError(
            "controller.cbf.vehicle", f"only the backup form takes a vehicle response, not {ctl.cbf.form!r}"
        )
    if ctl.cbf.max_speed is None:
        raise ScenarioError(
            "controller.cbf.vehicle", "needs controller.cbf.max_speed: the backup horizon's speed bound"
        )
    bound = scn.swarm.max_acceleration
    if bound is None:
        return  # the backup form's own check names swarm.max_acceleration
    a = float(max(bound) if isinstance(bound, list) else bound)
    if spec.jerk is not None and spec.lag < 2.0 * a / spec.jerk - 1e-12:
        raise ScenarioError(
            "controller.cbf.vehicle.lag",
            f"{spec.lag:g} s is shorter than a reversal of the command takes at jerk {spec.jerk:g} m/s^3: "
            f"2a/J = {2.0 * a / spec.jerk:.3g} s",
        )
    if not math.isfinite(response_margin(spec, a, ctl.cbf.max_speed, ctl.sample_period or scn.dt)):
        raise ScenarioError("controller.cbf.vehicle", "the margin it implies is not finite")
