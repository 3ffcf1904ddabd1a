"""Contract checks for a component, as library code: a plugin's tests call them on its own classes.

As PettingZoo ships ``api_test`` for environments, swarmfield ships one check per kind of
component that a third party writes (``docs/extending.md``):

- :func:`check_law`: a control law (:class:`swarmfield.laws.base.Law`);
- :func:`check_vehicle`: a vehicle model (:class:`swarmfield.dynamics.vehicles.base.VehicleModel`);
- :func:`check_metric`: a metric (:class:`swarmfield.metrics.base.Metric`).

Each runs the component through its contract, on its own and in a short closed-loop run, and
raises :class:`AssertionError` naming the component and the step that failed (the declarations, the
``Params``, the shapes (B, N, 3), finite outputs, the same output for the same input and seed, a
declared compiled form against the numpy reference, a metric fed sample by sample against the
whole record). A component that cannot run here (a law's ``unavailable()``, or an optional package
it needs missing: :class:`~swarmfield.extras.MissingExtra`) raises :class:`unittest.SkipTest`,
which pytest reports as a skip. A component that is not registered is
registered for the check's duration under a private name, and removed after it::

    from swarmfield.testing import check_law

    def test_my_law_meets_the_contract():
        check_law(MyLaw)
"""

from swarmfield.testing.laws import check_law
from swarmfield.testing.metrics import check_metric
from swarmfield.testing.vehicles import check_vehicle

__all__ = ["check_law", "check_vehicle", "check_metric"]
