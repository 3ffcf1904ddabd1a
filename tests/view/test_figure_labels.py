"""Every standard figure, for 5, 24 and 10^4 agents: labelled axes with units, a title inside the
figure, and a form that scales (curves up to 12 agents, a band above)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from figure_checks import check, check_colours_in_legend, check_legend_hides_nothing, check_ticks  # noqa: E402
from swarmfield.engine.run import simulate  # noqa: E402
from swarmfield.scenario.load import load_scenario  # noqa: E402
from swarmfield.studies.rmin import RminResult  # noqa: E402
from swarmfield.view import plots  # noqa: E402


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


def test_every_pair_panels_each_carry_their_time_ticks():
    """Fig. 2.4 of five agents in a 2 x 3 grid: the panel above the empty cell keeps its time axis."""
    res = simulate(load_scenario("case1", ["duration=0.3"]))
    fig = plots.relative_distances(res, "Fig. 2.4", every_pair=True)
    check(fig)
    top_right = fig.axes[2]
    assert [t for t in top_right.get_xticklabels() if t.get_visible() and t.get_text()]
    assert top_right.get_xlabel() == "t (s)"
    plt.close(fig)


def test_the_checks_catch_a_panel_without_ticks_a_colour_without_legend_and_a_hidden_marker():
    fig, axes = plt.subplots(2, 2, sharex=True)
    axes[1][1].axis("off")  # the top right panel loses its tick labels to sharex
    for ax in axes.flat[:3]:
        ax.plot([0, 1], [0, 1], label="a")
        ax.plot([0, 1], [1, 0], color="C5")  # drawn, in no legend
        ax.legend()
    fig.canvas.draw()
    with pytest.raises(AssertionError, match="tick labels"):
        check_ticks(fig)
    with pytest.raises(AssertionError, match="no legend entry"):
        check_colours_in_legend(fig)
    plt.close(fig)
    fig, ax = plt.subplots()
    ax.plot([0.5], [0.5], "ks", label="obstacle")
    ax.legend(loc="center")
    with pytest.raises(AssertionError, match="hides"):
        check_legend_hides_nothing(fig)
    plt.close(fig)


def test_the_obstacle_start_is_not_a_strip_and_the_legend_hides_no_obstacle():
    """Fig. 2.11: two agents on a line 14 m long and obstacles 1 m off it."""
    res = simulate(load_scenario("obstacles", ["duration=0.1"]))
    fig = plots.initial_configuration(res, "Obstacles: initial configuration (Fig. 2.11)")
    check(fig)
    ax = fig.axes[0]
    box = ax.get_position()
    assert box.height / box.width >= 0.45, f"the axes are a strip ({box.width:.2f} x {box.height:.2f})"
    assert box.width * box.height >= 0.45, f"{1 - box.width * box.height:.0%} of the figure is blank"
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    for pos in res.obstacles:  # each obstacle inside the axes, with room to see it
        assert x0 < pos[0] < x1 and y0 + 0.5 < pos[1] < y1 - 0.5
    plt.close(fig)


def test_the_n_study_png_uses_each_familys_colour_and_says_its_units():
    from swarmfield.reproduction.n_study import n_study_figure
    from swarmfield.view.plots import FAMILY_COLOURS

    study = {
        pot: [{"n": n, "t_c": 1.5 + 0.1 * n, "r_min": 7.0 + n} for n in (2, 3, 5)]
        for pot in ("gradient", "gaussian", "sinusoidal")
    }
    study["sinusoidal"] = [dict(r) for r in study["gaussian"]]  # the same values: both stay visible
    fig = n_study_figure(study)
    check(fig)
    for ax in fig.axes:
        drawn = {line.get_label(): line for line in ax.get_lines()}
        for pot, colour in FAMILY_COLOURS.items():
            if pot in drawn:
                assert matplotlib.colors.to_hex(drawn[pot].get_color()) == colour
        assert drawn["gaussian"].get_linestyle() != drawn["sinusoidal"].get_linestyle()
        assert all(float(t).is_integer() for t in ax.get_xticks() if 2 <= t <= 5)
    plt.close(fig)


@pytest.mark.parametrize("name, duration", [("case2", 3.0), ("formation_change", 1.0)])
def test_a_runs_figures_with_commands_pass_every_check(name, duration):
    """Case II (two targets) and a formation change: the command timeline too, with its snapshots'
    axes in metres, one time axis, and what its markers and onset lines are in a legend."""
    res = simulate(load_scenario(name, [f"duration={duration}"]))
    figs = plots.standard_figures(res, name)
    assert "commands" in figs
    for fig in figs.values():
        check(fig)
        plt.close(fig)


def test_a_long_run_title_is_never_cut_off():
    res = simulate(load_scenario("case1", ["duration=0.3"]))
    label = "case1 with duration=0.1, controller.repulsive.type=gaussian ..."  # 60 characters, as run --out gives
    for fig in plots.standard_figures(res, label).values():
        check(fig)
        plt.close(fig)
