"""The reproduction's N study, run as studies: each row as its own runs give it."""

from __future__ import annotations

from dataclasses import replace

from swarmfield.engine.run import simulate
from swarmfield.metrics.summary import summary
from swarmfield.reproduction.chapter2 import QUICK, case1_scenario
from swarmfield.reproduction.n_study import n_study
from swarmfield.studies.rmin import parse_radii, rmin


def test_n_study_rows_equal_their_runs():
    plan = replace(QUICK, n_values=(3,), n_radii="7:8:1")
    study = n_study(plan, log=lambda msg: None)
    for pot, rows in study.items():
        (row,) = rows
        scn = case1_scenario(pot, {"swarm.formation.ring.count": 3})
        own = summary(simulate(scn))
        assert row["duration"] == 5.0  # what the report prints for a run that did not converge
        assert (row["t_c"], row["min_distance"], row["violation"]) == (
            own.convergence_time,
            own.min_distance,
            own.security_violation,
        )
        assert row["r_min"] == rmin(scn, parse_radii("7:8:1")).r_min
