"""Axis labels with units for a scenario key (``swarm.formation.ring.radius``) or a metric
(``min_distance``): what a figure over a study's axes writes on its axes.

SI units throughout (docs/method.md). A key is named by its own words and unit, then the key
itself, so that a reader can both read the axis and find the option: ``start radius (m)`` over
``swarm.formation.ring.radius``.
"""

from __future__ import annotations

from swarmfield.registry import METRICS

__all__ = ["metric_quantity", "quantity", "quantity_label", "unit_of", "is_geometric"]

#: Scenario keys, by their last one or two words: name, unit.
KEY_QUANTITIES = {
    "ring.radius": ("start radius", "m"),
    "ring.speed": ("start speed", "m/s"),
    "ring.count": ("agents", "count"),
    "random.count": ("agents", "count"),
    "random.size": ("start box", "m"),
    "lattice.spacing": ("lattice spacing", "m"),
    "repulsive.gain": ("repulsive gain k_r", "dimensionless"),
    "repulsive.p": ("repulsive exponent p", "dimensionless"),
    "obstacle.gain": ("obstacle gain k_o", "dimensionless"),
    "obstacle.p": ("obstacle exponent s", "dimensionless"),
    "controller.k": ("attractive gain k", "1/s"),
    "cbf.rate": ("barrier rate", "1/s"),
    "cbf.margin": ("barrier margin", "m"),
    "cbf.share": ("share of the constraint", "fraction"),
    "cbf.max_speed": ("speed bound of the filter", "m/s"),
    "sample_period": ("controller sample period", "s"),
    "security_distance": ("security distance c", "m"),
    "obstacle_clearance": ("obstacle clearance b", "m"),
    "max_acceleration": ("acceleration bound u_max/m", "m/s^2"),
    "mass": ("mass", "kg"),
    "sensing_range": ("sensing range", "m"),
    "position_noise": ("position noise", "m"),
    "position_bias": ("position bias", "m"),
    "velocity_noise": ("velocity noise", "m/s"),
    "velocity_bias": ("velocity bias", "m/s"),
    "latency": ("sensing latency", "samples"),
    "loss": ("message loss", "probability"),
    "duration": ("run length", "s"),
    "dt": ("time step", "s"),
    "convergence_tolerance": ("convergence tolerance eps", "m^2/s^2"),
    "seed": ("seed", "dimensionless"),
    "neighbours": ("neighbours sensed", "count"),
}

#: A key's last word alone, where the two-word table has nothing: its unit.
WORD_UNITS = {
    "radius": "m",
    "spacing": "m",
    "distance": "m",
    "height": "m",
    "margin": "m",
    "tolerance": "m",
    "speed": "m/s",
    "max_speed": "m/s",
    "velocity": "m/s",
    "acceleration": "m/s^2",
    "time_constant": "s",
    "timeout": "s",
    "after": "s",
    "hold": "s",
    "at": "s",
    "count": "count",
    "gain": "dimensionless",
    "p": "dimensionless",
    "k": "1/s",
}


def metric_quantity(key: str) -> tuple[str, str] | None:
    """(name, unit) of a metric's key as the registered metric declares it (``Metric.quantities``),
    a plugin's included; None where no metric declares the key."""
    for _, metric in METRICS.items():
        if key in metric.quantities:
            return metric.quantities[key]
    return None


def quantity(key: str) -> tuple[str, str | None]:
    """(name, unit) of a metric or scenario key; the unit None where neither a metric's declaration
    nor this module's table knows it."""
    declared = metric_quantity(key)
    if declared is not None:
        return declared
    words = str(key).split(".")
    for n in (2, 1):
        tail = ".".join(words[-n:])
        if len(words) >= n and tail in KEY_QUANTITIES:
            return KEY_QUANTITIES[tail]
    last = words[-1]
    return last.replace("_", " "), WORD_UNITS.get(last)


def unit_of(key: str) -> str | None:
    """The SI unit of a metric or scenario key (``m``, ``s``, ``1/s``, ``count``), or None."""
    return quantity(key)[1]


def quantity_label(key: str, scale: str = "", mean: bool = False, newline: str = "\n") -> str:
    """An axis label: ``start radius (m)``, then the key itself on a second line (``newline``);
    ``scale``: ``"log"`` adds ``log scale``; ``mean``: the
    value is the mean over the rows at each point."""
    name, unit = quantity(key)
    notes = [unit or "unit not known"] + (["log scale"] if scale == "log" else [])
    return f"{'mean ' if mean else ''}{name} ({', '.join(notes)}){newline}{key}"


def is_geometric(values) -> bool:
    """Whether sorted positive ``values`` (3 or more) are evenly spaced in the logarithm, not in the
    value (a log axis): the ratio of neighbours constant to 1e-6 while their differences are not."""
    import numpy as np

    v = np.asarray(sorted(float(a) for a in values), dtype=np.float64)
    if len(v) < 3 or not np.all(np.isfinite(v)) or v[0] <= 0:
        return False
    ratios, steps = v[1:] / v[:-1], np.diff(v)
    return bool(np.ptp(ratios) <= 1e-6 * ratios.mean() and np.ptp(steps) > 1e-6 * abs(steps.mean()))
