"""Sphere and cylinder obstacles: surface geometry, the filter keeping clearance, metrics, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield.cli import main
from swarmfield.engine.run import simulate
from swarmfield.metrics.distances import min_obstacle_distance
from swarmfield.metrics.summary import summary
from swarmfield.scenario.load import load_scenario, parse_scenario
from swarmfield.sensing.obstacles import ObstacleGeometry

SPHERE = "{position: [0, 0, 0], shape: sphere, radius: 3.0}"
BUILDING = "{position: [0, 0, -5], shape: cylinder, radius: 3.0, height: 10}"
TOWER = "{position: [0, 0, 0], shape: cylinder, radius: 3.0}"


def _geometry(*obstacles):
    scn = parse_scenario(
        {
            "duration": 1,
            "dt": 0.1,
            "swarm": {"positions": [[50, 50, 50]], "velocities": [[0, 0, 0]]},
            "controller": {"k": 1},
            "targets": [{"velocity": [0, 0, 0]}],
            "obstacles": list(obstacles),
        }
    )
    return ObstacleGeometry.of(scn.obstacles)


def _mesh_distance(x, kind):
    """Brute force: distance from x to a dense sample of the surface."""
    u, w = np.meshgrid(np.linspace(0, 2 * np.pi, 541), np.linspace(0, 1, 301))
    if kind == "sphere":
        th = np.pi * w
        pts = 3.0 * np.stack([np.sin(th) * np.cos(u), np.sin(th) * np.sin(u), np.cos(th)], axis=-1)
    else:  # the building: side, top and bottom caps
        side = np.stack([3 * np.cos(u), 3 * np.sin(u), -5 + 10 * w], axis=-1).reshape(-1, 3)
        r = 3 * w
        top = np.stack([r * np.cos(u), r * np.sin(u), 5 + 0 * u], axis=-1).reshape(-1, 3)
        bottom = top - [0, 0, 10]
        pts = np.concatenate([side, top, bottom])
    return np.linalg.norm(pts.reshape(-1, 3) - x, axis=1).min()


@pytest.mark.parametrize(
    "kind, spec",
    [
        ("sphere", {"position": [0, 0, 0], "shape": "sphere", "radius": 3.0}),
        ("building", {"position": [0, 0, -5], "shape": "cylinder", "radius": 3.0, "height": 10}),
    ],
)
def test_the_nearest_surface_point_is_the_nearest_point_of_the_surface(kind, spec):
    geo = _geometry(spec)
    rng = np.random.default_rng(4)
    x = rng.uniform(-12, 12, size=(1, 120, 3))
    x = x[:, ~geo.inside(x)[0, :, 0]]
    d = geo.distances(x)[0, :, 0]
    s = geo.surface_points(x)[0, :, 0]
    np.testing.assert_allclose(np.linalg.norm(x[0] - s, axis=1), d, atol=1e-12)
    brute = np.array([_mesh_distance(p, kind) for p in x[0]])
    assert np.all(d <= brute + 1e-9) and np.all(brute - d < 0.04)  # the mesh is 3.5 cm fine


def test_an_unbounded_cylinder_is_a_vertical_line_with_a_radius():
    geo = _geometry({"position": [1, 2, 0], "shape": "cylinder", "radius": 2.0})
    x = np.array([[[7.0, 2.0, 100.0], [1.0, -3.0, -40.0]]])
    np.testing.assert_allclose(geo.distances(x)[0, :, 0], [4.0, 3.0])


@pytest.mark.parametrize("shape", [SPHERE, BUILDING, TOWER])
@pytest.mark.parametrize("law", ["thesis", "olfati_saber"])
def test_the_filter_keeps_the_clearance_to_spheres_and_cylinders(shape, law):
    # one agent flying straight at the obstacle and told to keep going
    base = [
        f"obstacles=[{shape}]",
        "swarm.positions=[[-20, 0.3, 0]]",
        "swarm.velocities=[[10, 0, 0]]",
        "targets=[{velocity: [10, 0, 0]}]",
        "duration=3",
        "dt=0.005",
        "swarm.obstacle_clearance=1.0",
        f"controller.law={law}",
    ]
    if law == "thesis":  # its law acts only along v - v*: at v* it flies into the obstacle
        assert summary(simulate(load_scenario("obstacles", base))).obstacle_violation
    for form in ("backup", "braking"):
        s = summary(
            simulate(load_scenario("obstacles", base + ["controller.safety=cbf", f"controller.cbf.form={form}"]))
        )
        assert not s.obstacle_violation and s.min_obstacle_distance >= 1.0 - 1e-9


def test_metrics_measure_to_the_surface_online_and_offline():
    over = [
        f"obstacles=[{SPHERE}, {BUILDING}]",
        "swarm.positions=[[-20, 0.3, 0], [0.2, -25, 1]]",
        "swarm.velocities=[[10, 0, 0], [0, 8, 0]]",
        "targets=[{velocity: [10, 0, 0]}]",
        "duration=3",
        "swarm.obstacle_clearance=1.0",
        "controller.safety=cbf",
        "dt=0.005",
    ]
    full = simulate(load_scenario("obstacles", over))
    geo = ObstacleGeometry.of(full.scenario.obstacles)
    assert min_obstacle_distance(full) == pytest.approx(geo.distances(full.positions).min(), abs=1e-12)
    part = simulate(load_scenario("obstacles", over + ["recording.every=5", "recording.agents=[0, 1]"]))
    assert summary(part).min_obstacle_distance == pytest.approx(summary(full).min_obstacle_distance, rel=1e-12)


@pytest.mark.parametrize(
    "override, field",
    [
        ("obstacles=[{position: [0, 0], shape: sphere}]", "obstacles[0].radius"),
        ("obstacles=[{position: [0, 0], radius: 2}]", "obstacles[0].radius"),
        ("obstacles=[{position: [0, 0], shape: sphere, radius: 2, height: 3}]", "obstacles[0].height"),
        ("obstacles=[{position: [0, 0], shape: cylinder, radius: -2}]", "obstacles[0].radius"),
        ("obstacles=[{position: [0, 0], shape: cylinder, radius: 2, height: 0}]", "obstacles[0].height"),
        ("obstacles=[{position: [0, 0], shape: cube, radius: 2}]", "obstacles[0].shape"),
    ],
)
def test_bad_obstacle_input_is_one_line_and_exit_2(one_line_error, override, field):
    one_line_error(["run", "obstacles", "--set", override], field)


def test_orca_takes_point_obstacles_only(capsys):
    rc = main(["run", "obstacles", "--set", f"obstacles=[{SPHERE}]", "--set", "controller.law=orca"])
    assert rc == 2 and "obstacles" in capsys.readouterr().err
