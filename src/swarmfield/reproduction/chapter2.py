"""The thesis's Chapter 2 for the reproduction: its published numbers, the plan of runs, the
readings compared, and the Case I scenario builder and number formats the report uses."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmfield.scenario.load import load_scenario

__all__ = [
    "POTENTIAL_NAMES",
    "THESIS_TABLE_2_1",
    "THESIS_TEXT_2_5",
    "Plan",
    "FULL",
    "QUICK",
    "READINGS",
    "case1_scenario",
    "fmt",
    "pair_label",
]


POTENTIAL_NAMES = ("gradient", "gaussian", "sinusoidal")

#: Table 2.1 of the thesis: t_c (s) and r_min (m) for k = 5, k_r = 1, p = 1.
THESIS_TABLE_2_1 = {
    "gradient": {"t_c": 1.7896, "r_min": 7.4},
    "gaussian": {"t_c": 2.5216, "r_min": 7.6},
    "sinusoidal": {"t_c": 2.5781, "r_min": 7.7},
}
#: Convergence times stated in the text of Sec. 2.5 for the same runs (s).
THESIS_TEXT_2_5 = {"gradient": 2.19, "gaussian": 1.93, "sinusoidal": 2.22}


@dataclass(frozen=True)
class Plan:
    """How much work the reproduction does."""

    rmin_radii: str
    dts: tuple[float, ...]
    rmin_dt_check: float
    euler_dts: tuple[float, ...]
    n_values: tuple[int, ...]
    n_radii: str
    readings_radii: str


FULL = Plan(
    rmin_radii="4:14:0.1",
    dts=(0.002, 0.001, 0.0005, 0.00025),
    rmin_dt_check=0.0005,
    euler_dts=(0.01, 0.001),
    n_values=tuple(range(2, 21)),
    n_radii="0.5:16:0.25",
    readings_radii="6:10:0.1",
)
QUICK = Plan(
    rmin_radii="6:10:0.5",
    dts=(0.002, 0.001),
    rmin_dt_check=0.0005,
    euler_dts=(0.01,),
    n_values=(2, 3, 5),
    n_radii="1:12:1",
    readings_radii="8:8.5:0.5",
)


def case1_scenario(potential: str, extra: dict | None = None):
    """Case I with the given potential family, and any other changes (path -> value)."""
    return load_scenario("case1", values={"controller.repulsive.type": potential, **(extra or {})})


def fmt(x, digits: int = 4, unit: str = "") -> str:
    """A number for the report (``none``, ``yes``/``no`` for booleans)."""
    if x is None:
        return "none"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    return f"{x:.{digits}f}{unit}"


READINGS = (
    ("chain rule as printed (Eq. 2.26, 4 sqrt(D))", {"controller.chain_rule": "printed"}),
    ("component-wise saturation (text after Eq. 2.39)", {"controller.saturation": "component"}),
)


def pair_label(p) -> str:
    """A pair of agents, 1-based as the thesis numbers them."""
    return "none" if p is None else f"{p[0] + 1}-{p[1] + 1}"
