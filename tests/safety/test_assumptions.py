"""Whether a start lies inside the backup filter's stated assumptions (safety.assumptions)."""

from __future__ import annotations

import numpy as np

from swarmfield.safety.assumptions import start_assumptions
from swarmfield.scenario.load import load_scenario


def _two(v, **cbf):
    scn = load_scenario(
        "case1",
        [
            "swarm.formation=null",
            "swarm.positions=[[0,0,0],[1.5,0,0]]",
            f"swarm.velocities=[[{v},0,0],[0,0,0]]",
            "controller.safety=cbf",
        ]
        + [f"controller.cbf.{k}={val}" for k, val in cbf.items()],
    )
    return scn, np.array(scn.swarm.positions, float), np.array(scn.swarm.velocities, float)


def test_a_start_at_rest_beyond_c_is_inside():
    inside, why = start_assumptions(*_two(0.0))
    assert inside and why == []


def test_a_start_inside_the_braking_cone_is_outside_and_says_so():
    scn, x, v = _two(8.0)  # 1.5 m apart closing at 8 m/s: braking needs about 3 m
    inside, why = start_assumptions(scn, x, v)
    assert not inside and any("agents 0 and 1" in w and "outside the safe set" in w for w in why)


def test_a_speed_above_the_declared_bound_is_outside():
    scn, x, v = _two(-3.0, max_speed=2.0)  # moving apart: safe, but faster than declared
    inside, why = start_assumptions(scn, x, v)
    assert not inside and any("above controller.cbf.max_speed" in w for w in why)


def test_no_filter_means_no_guarantee():
    scn = load_scenario("case1")
    inside, why = start_assumptions(scn, np.zeros((5, 3)), np.zeros((5, 3)))
    assert not inside and "no safety filter" in why[0]


def test_sensing_errors_are_inside_only_when_bounded_and_declared():
    scn, x, v = _two(0.0)
    ok = scn.model_copy(update={"sensing": load_scenario("case1", _sensing("uniform", 0.02)).sensing})
    assert start_assumptions(ok, x, v) == (True, [])
    gauss = scn.model_copy(update={"sensing": load_scenario("case1", _sensing("gaussian", 0.02)).sensing})
    inside, why = start_assumptions(gauss, x, v)
    assert not inside and any("Gaussian" in w for w in why)
    low = load_scenario("case1", _sensing("uniform", 0.02) + ["sensing.bounds.position=0.01"]).sensing
    inside, why = start_assumptions(scn.model_copy(update={"sensing": low}), x, v)
    assert not inside and any("below the uniform noise" in w for w in why)


def _sensing(noise, pos):
    return [f"sensing.noise={noise}", f"sensing.position_noise={pos}"]
