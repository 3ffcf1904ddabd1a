"""swarmfield: decentralized control of UAV swarms by artificial potential functions.

The method of Chapter 2 of a 2007 PhD thesis (Univ. of Pisa), implemented
array-first: see ``docs/method.md`` for the equations and the readings
taken where the thesis is ambiguous, and
``docs/architecture.md`` for the layout of the package.
"""

# First, before any module loads numba: the thread wait policy and the kernel cache (see runtime).
from swarmfield import runtime as _runtime  # noqa: F401

# isort: split
from swarmfield import catalogue as _catalogue  # noqa: F401  (fills the registries with the built-ins)
from swarmfield.config.scenario import Scenario
from swarmfield.engine.run import simulate, simulate_batch
from swarmfield.errors import ScenarioError, SwarmfieldError
from swarmfield.record.result import SimulationResult, read_trajectory
from swarmfield.scenario.load import load_scenario
from swarmfield.version import __version__

__all__ = [
    "Scenario",
    "ScenarioError",
    "SimulationResult",
    "SwarmfieldError",
    "load_scenario",
    "read_trajectory",
    "simulate",
    "simulate_batch",
    "__version__",
]
