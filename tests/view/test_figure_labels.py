"""Every standard figure, for 5, 24 and 10^4 agents: labelled axes with units, a title inside the
figure, and a form that scales (curves up to 12 agents, a band above)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from swarmfield.engine.run import simulate  # noqa: E402
from swarmfield.scenario.load import load_scenario  # noqa: E402
from swarmfield.studies.rmin import RminResult  # noqa: E402
from swarmfield.view import plots  # noqa: E402

UNIT = ("(m)", "(s)", "(m/s)", "(m/s^2)", "(m^2/s^2)", "(m^4)", "(dimensionless)")


def result_of(n: int):
    if n == 5:
        return simulate(load_scenario("case1", ["duration=0.5"]))
    size = 30 if n == 24 else 400
    return simulate(
        load_scenario(
            "dense_random",
            [f"swarm.formation.random.count={n}", f"swarm.formation.random.size=[{size},{size},20]", "duration=0.02"],
        )
    )


def check(fig) -> None:
    fig.canvas.draw()
    box = fig.bbox
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        if not ax.get_visible() or not ax.axison:
            continue
        xl, yl = ax.get_xlabel(), ax.get_ylabel()
        shared = any(o is not ax and o.get_xlabel() for o in ax.get_shared_x_axes().get_siblings(ax))
        assert xl or shared, f"{ax.get_title()!r}: no x label"
        assert yl, f"{ax.get_title()!r}: no y label"
        for label in (xl, yl):
            if label:
                assert any(u in label for u in UNIT), f"{label!r} has no unit"
    for text in [fig._suptitle, *[ax.title for ax in fig.axes]]:
        if text is not None and text.get_text():
            ext = text.get_window_extent(renderer)
            assert ext.x0 >= box.x0 - 1 and ext.x1 <= box.x1 + 1 and ext.y1 <= box.y1 + 1, (
                f"{text.get_text()!r} is cut off"
            )


@pytest.mark.parametrize("n", [5, 24, 10_000])
def test_standard_figures_are_labelled_and_scale(n):
    res = result_of(n)
    figs = plots.standard_figures(res, res.scenario.name)
    assert {"initial", "trajectories", "distances", "velocities", "control", "potential"} <= set(figs)
    for name, fig in figs.items():
        check(fig)
        if name == "trajectories" and n == 10_000:  # 20 ms of agents 4 m apart: each path from its start
            assert fig.axes[0].get_xlabel().startswith("displacement from its start")
        if name in ("distances", "velocities", "potential"):
            lines = sum(len(ax.get_lines()) for ax in fig.axes)
            assert lines <= 3 * (min(n, 12) + 2), f"{name}: {lines} lines for {n} agents"
        plt.close(fig)


def test_rmin_curve_marks_the_thesis_and_zooms_on_it():
    radii = np.round(np.arange(4, 14.01, 0.1), 1)
    res = RminResult(radii, radii / 8, radii < 7.5, 7.5)
    fig = plots.rmin_curve({"gradient": res}, thesis={"gradient": {"r_min": 7.4}})
    check(fig)
    assert len(fig.axes) == 2
    zoomed = fig.axes[1]
    xs = np.concatenate([line.get_xdata() for line in zoomed.get_lines() if len(line.get_xdata()) > 2])
    assert xs.min() >= 6.5 and xs.max() <= 9.5
    dashed = [line for line in zoomed.get_lines() if line.get_linestyle() == "--" and line.get_xdata()[0] == 7.4]
    assert dashed, "Table 2.1's r_min is not marked"
    plt.close(fig)


def test_potential_shapes_and_short_runs_say_what_they_show():
    check(plots.potential_shapes())
    res = simulate(load_scenario("case1", ["duration=0.05"]))
    fig = plots.trajectories(res)
    assert "dots every 2.94 ms" in fig._suptitle.get_text()  # not "every 0.00 s"
    check(fig)
    plt.close("all")


def test_a_scenarios_name_is_drawn_as_its_text_never_as_mathtext(tmp_path):
    """A name with ``$`` (a formula matplotlib cannot parse) and line breaks: every standard figure
    is saved, and its title shows the name's characters."""
    name = "x $\\foo{$ 5$$ and\r\nmore"
    res = simulate(load_scenario("case1", ["duration=0.2"]))
    for stem, fig in plots.standard_figures(res, name).items():
        plots.save(fig, tmp_path / f"{stem}.png")  # drawn: a mathtext parse error would raise here
        titles = [t.get_text() for ax in fig.axes for t in (ax.title,)] + [fig._suptitle and fig._suptitle.get_text()]
        assert any(t and t.startswith("x \\$\\foo{\\$ 5\\$\\$ and  more") for t in titles), (stem, titles)
    assert len(list(tmp_path.glob("*.png"))) >= 5
