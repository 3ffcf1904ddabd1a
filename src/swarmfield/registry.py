"""The extension points: one registry per kind of component, all in one style.

A registry maps a name (the one a scenario file writes) to a component. This
module lists no component and imports none: the built-ins are registered by
:mod:`swarmfield.catalogue`, and an installed package adds its own through
an entry-point group (``swarmfield.laws``, ``swarmfield.vehicles``, ...; in
its ``pyproject.toml``, ``[project.entry-points."swarmfield.laws"]`` with
``my_law = "my_package.my_module:MyLaw"``), loaded the first time a name is
not found. Registering by hand works too::

    from swarmfield.registry import LAWS

    LAWS.register("my_law", MyLaw)

What each registry holds (its contract is documented where the base lives):

=================  =========================================  ==============================
registry           a component is                             contract
=================  =========================================  ==============================
``LAWS``           a law class                                :class:`swarmfield.laws.base.Law`
``POTENTIALS``     a potential family instance                :class:`swarmfield.laws.potentials.PotentialFamily`
``VEHICLES``       a vehicle model class                      :class:`swarmfield.dynamics.vehicles.base.VehicleModel`
``SAFETY_FILTERS`` a safety filter class                      :class:`swarmfield.safety.filter.CBFFilter`
``SAFETY_FORMS``   a filter form, ``(desired, nb, gains)``    :mod:`swarmfield.safety.filter`
``INTEGRATORS``    an explicit Runge-Kutta method             :class:`swarmfield.dynamics.integrators.ExplicitRungeKutta`
``SEARCHES``       a nearest-neighbour search class           :class:`swarmfield.sensing.neighbours.NeighbourSearch`
``SATURATIONS``    ``(acceleration, bound) -> (a, active)``   :mod:`swarmfield.safety.saturation`
``METRICS``        a metric class                             :class:`swarmfield.metrics.base.Metric`
=================  =========================================  ==============================
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from importlib.metadata import entry_points
from typing import Any, Generic, TypeVar

from swarmfield.errors import ScenarioError

__all__ = [
    "Registry",
    "LAWS",
    "POTENTIALS",
    "VEHICLES",
    "SAFETY_FILTERS",
    "SAFETY_FORMS",
    "INTEGRATORS",
    "SEARCHES",
    "SATURATIONS",
    "METRICS",
]

T = TypeVar("T")


class Registry(Generic[T]):
    """Names to components of one kind, open to third parties.

    Parameters
    ----------
    kind : str
        What a component is, for messages (``"law"``).
    group : str
        The entry-point group searched for names not registered
        (``"swarmfield.laws"``).
    instantiate : bool
        Components are instances: a plugin that names a class is instantiated once.
    """

    def __init__(self, kind: str, group: str, instantiate: bool = False):
        self.kind = kind
        self.group = group
        self.instantiate = instantiate
        self._items: dict[str, T] = {}
        self._plugins_loaded = False

    def register(self, name: str, component: T | None = None) -> Any:
        """Register ``component`` under ``name``; without it, a decorator that does."""
        if component is None:

            def decorate(obj: T) -> T:
                self._items[name] = obj
                return obj

            return decorate
        self._items[name] = component
        return component

    def unregister(self, name: str) -> None:
        """Remove ``name`` (tests that register a component undo it with this)."""
        self._items.pop(name, None)

    def _load_plugins(self) -> None:
        if self._plugins_loaded:
            return
        self._plugins_loaded = True
        for ep in entry_points(group=self.group):
            if ep.name not in self._items:
                try:
                    obj = ep.load()
                except Exception as exc:  # an installed package's fault: named in one line, not a traceback
                    raise ScenarioError(
                        self.group, f"the plugin {ep.name} = {ep.value!r} does not load: {type(exc).__name__}: {exc}"
                    ) from exc
                self._items[ep.name] = obj() if self.instantiate and isinstance(obj, type) else obj

    def get(self, name: str, field: str | None = None) -> T:
        """The component named ``name``.

        Raises
        ------
        ScenarioError
            Naming ``field`` (default: the kind) and the names known.
        """
        if name not in self._items:
            self._load_plugins()
        try:
            return self._items[name]
        except KeyError:
            raise ScenarioError(
                field or self.kind, f"unknown {self.kind} {name!r} (known: {', '.join(self.names())})"
            ) from None

    def names(self) -> list[str]:
        """Every name registered (plugins included), sorted."""
        self._load_plugins()
        return sorted(self._items)

    def __contains__(self, name: object) -> bool:
        if name not in self._items:
            self._load_plugins()
        return name in self._items

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def items(self) -> list[tuple[str, T]]:
        """(name, component) pairs in registration order (built-ins first)."""
        self._load_plugins()
        return list(self._items.items())


LAWS: Registry[type] = Registry("law", "swarmfield.laws")
POTENTIALS: Registry[Any] = Registry("potential type", "swarmfield.potentials", instantiate=True)
VEHICLES: Registry[type] = Registry("vehicle", "swarmfield.vehicles")
SAFETY_FILTERS: Registry[type] = Registry("safety filter", "swarmfield.safety_filters")
SAFETY_FORMS: Registry[Callable] = Registry("safety filter form", "swarmfield.safety_forms")
INTEGRATORS: Registry[Any] = Registry("integrator", "swarmfield.integrators")
SEARCHES: Registry[type] = Registry("neighbour search", "swarmfield.searches")
SATURATIONS: Registry[Callable] = Registry("saturation", "swarmfield.saturations")
METRICS: Registry[type] = Registry("metric", "swarmfield.metrics")
