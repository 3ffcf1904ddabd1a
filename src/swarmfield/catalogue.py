"""The built-in components, registered by name (one line each).

This is the only module that lists them. Adding a built-in is one file plus one
line here; a third party registers through entry points instead
(:mod:`swarmfield.registry`). Imported by the package, so the registries are
full before any scenario is checked.
"""

from __future__ import annotations

from swarmfield.dynamics.integrators import EULER, RK4
from swarmfield.dynamics.vehicles.fixed_wing import FixedWing
from swarmfield.dynamics.vehicles.multirotor import Multirotor
from swarmfield.dynamics.vehicles.point_mass import PointMass
from swarmfield.dynamics.vehicles.rotorpy import RotorPy
from swarmfield.laws.apf import GradientAPF
from swarmfield.laws.boids import Reynolds
from swarmfield.laws.flocking import OlfatiSaber
from swarmfield.laws.formation import FormationLaw
from swarmfield.laws.orca import ORCA, ORCAPyRVO
from swarmfield.laws.potentials import Gaussian, Gradient, NoPotential, Sinusoidal
from swarmfield.laws.thesis import ThesisLaw
from swarmfield.metrics.commands import CommandResponse
from swarmfield.metrics.distances import ClosestApproach, ObstacleClearance, SecurityViolations
from swarmfield.metrics.faults import FaultResponse
from swarmfield.metrics.lyapunov import Lyapunov
from swarmfield.metrics.motion import (
    ControlEffort,
    Convergence,
    FailsafeCount,
    InfeasibleCount,
    JamTime,
    LimitedCount,
    Liveness,
    SaturatedFraction,
    ShortfallCount,
)
from swarmfield.metrics.summary import RunSize
from swarmfield.metrics.swept import SweptApproach
from swarmfield.registry import (
    INTEGRATORS,
    LAWS,
    METRICS,
    POTENTIALS,
    SAFETY_FILTERS,
    SAFETY_FORMS,
    SATURATIONS,
    SEARCHES,
    VEHICLES,
)
from swarmfield.safety.filter import BackupForm, CBFFilter, PairwiseForm
from swarmfield.safety.saturation import saturate_component, saturate_norm
from swarmfield.sensing.cells import CellList
from swarmfield.sensing.neighbours import BruteForce

__all__: list[str] = []

LAWS.register("thesis", ThesisLaw)
LAWS.register("gradient_apf", GradientAPF)
LAWS.register("olfati_saber", OlfatiSaber)
LAWS.register("reynolds", Reynolds)
LAWS.register("orca", ORCA)
LAWS.register("orca_pyrvo", ORCAPyRVO)
LAWS.register("formation", FormationLaw)

POTENTIALS.register("gradient", Gradient())
POTENTIALS.register("gaussian", Gaussian())
POTENTIALS.register("sinusoidal", Sinusoidal())
POTENTIALS.register("none", NoPotential())

VEHICLES.register("point_mass", PointMass)
VEHICLES.register("multirotor", Multirotor)
VEHICLES.register("fixed_wing", FixedWing)
VEHICLES.register("rotorpy", RotorPy)

SAFETY_FILTERS.register("cbf", CBFFilter)
SAFETY_FORMS.register("backup", BackupForm())
SAFETY_FORMS.register("braking", PairwiseForm("braking"))
SAFETY_FORMS.register("exponential", PairwiseForm("exponential"))

INTEGRATORS.register("rk4", RK4)
INTEGRATORS.register("euler", EULER)

SEARCHES.register("brute_force", BruteForce)
SEARCHES.register("cell_list", CellList)

SATURATIONS.register("norm", saturate_norm)
SATURATIONS.register("component", saturate_component)

# in the order of the JSON keys of ``run --json``
METRICS.register("convergence_time", Convergence)
METRICS.register("liveness", Liveness)
METRICS.register("jam_time", JamTime)
METRICS.register("min_distance", ClosestApproach)
METRICS.register("security_violation", SecurityViolations)
METRICS.register("swept_approach", SweptApproach)
METRICS.register("obstacle_clearance", ObstacleClearance)
METRICS.register("control_effort", ControlEffort)
METRICS.register("saturated_fraction", SaturatedFraction)
METRICS.register("infeasible_count", InfeasibleCount)
METRICS.register("limited_count", LimitedCount)
METRICS.register("failsafe_count", FailsafeCount)
METRICS.register("filter_shortfall_count", ShortfallCount)
METRICS.register("fault_response", FaultResponse)
METRICS.register("command_response", CommandResponse)
METRICS.register("lyapunov_nonincreasing", Lyapunov)
METRICS.register("run", RunSize)
