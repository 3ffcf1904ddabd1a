"""What a component declares (docs/extending.md) is what the engine, the metrics and the studies
act on: a new component that declares what a built-in does is handled as that built-in is."""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield import simulate
from swarmfield.dynamics.vehicles.multirotor import Multirotor
from swarmfield.dynamics.vehicles.point_mass import PointMass
from swarmfield.engine.build import fused_applies, make_loop
from swarmfield.errors import ScenarioError
from swarmfield.laws.apf import GradientAPF
from swarmfield.laws.thesis import ThesisLaw
from swarmfield.mavlink.bridge_state import ENVELOPE_MARGIN, SPEED_SLACK, envelope
from swarmfield.mavlink.simvehicle import SimFleet, check_vehicle_model
from swarmfield.metrics.base import Metric, lyapunov_applies
from swarmfield.ports import free_ports
from swarmfield.registry import LAWS, METRICS, VEHICLES
from swarmfield.safety.assumptions import start_assumptions
from swarmfield.scenario.load import load_scenario
from swarmfield.studies.compare import law_values
from swarmfield.studies.degrade import metric_label
from swarmfield.view.units import quantity_label


@pytest.fixture
def registered():
    """Register components for one test, removed after it."""
    names = []

    def register(registry, name, component):
        registry.register(name, component)
        names.append((registry, name))

    yield register
    for registry, name in names:
        registry.unregister(name)


class MyThesis(ThesisLaw):
    """The thesis's law under another name, declaring nothing of its own: the numpy path, no V_i check."""

    has_lyapunov = False


class MyFusedThesis(ThesisLaw):
    fused = True


class MyPointMass(PointMass):
    pass


class MyAutopilot(Multirotor):
    pass


class PlainMultirotor(Multirotor):
    tracks_setpoint = False


class FedMultirotor(Multirotor):
    """A first-order autopilot whose controller takes the command fed forward, with its own limits,
    a tracking condition and a parameter it records: each declared, none named."""

    takes_feedforward = True

    @classmethod
    def limits(cls, params):
        return 7.0, 3.0

    @classmethod
    def check_tracking(cls, params, where):
        if params.tau > 1.0:
            raise ScenarioError(f"{where}.tau", "too slow to track a setpoint")

    @classmethod
    def recorded(cls, params):
        return {**params, "tau": params.get("tau", 0.5)}


def test_the_fused_path_and_the_lyapunov_check_follow_the_laws_declarations(registered):
    registered(LAWS, "my_thesis", MyThesis)
    registered(LAWS, "my_fused", MyFusedThesis)
    thesis, mine, fused = (load_scenario("case1", [f"controller.law={n}"]) for n in ("thesis", "my_thesis", "my_fused"))
    assert fused_applies(thesis) and fused_applies(fused)
    assert not fused_applies(mine)  # ``fused`` counts on the class that declares it
    assert lyapunov_applies(thesis) and lyapunov_applies(fused) and not lyapunov_applies(mine)
    with pytest.raises(ScenarioError, match="controller.engine: fused needs a law with a fused form"):
        make_loop(load_scenario("case1", ["controller.law=my_thesis", "controller.engine=fused"]), **_params())


def _params():
    import numpy as np

    ones = np.ones((1, 5))
    return dict(security_distance=ones, obstacle_clearance=ones, max_acceleration=ones, obstacles=np.zeros((0, 3)))


def test_an_identity_vehicle_is_the_thesis_plant_and_inside_the_filters_assumptions(registered):
    import numpy as np

    registered(VEHICLES, "my_point_mass", MyPointMass)
    scn = load_scenario("case1", ["swarm.vehicle=my_point_mass", "controller.safety=cbf"])
    assert scn.point_masses_in_still_air and lyapunov_applies(load_scenario("case1", ["swarm.vehicle=my_point_mass"]))
    x = np.array([[8.0 * np.cos(a), 8.0 * np.sin(a), 0.0] for a in np.linspace(0, 2 * np.pi, 5, endpoint=False)])
    _, why = start_assumptions(scn, x, np.zeros_like(x))
    assert not any("vehicle model" in w for w in why)
    _, why = start_assumptions(load_scenario("case1", ["swarm.vehicle=multirotor", "controller.safety=cbf"]), x, 0 * x)
    assert any("a vehicle model other than a point mass" in w for w in why)


def test_a_mavlink_vehicle_is_any_model_that_tracks_a_setpoint(registered):
    registered(VEHICLES, "my_autopilot", MyAutopilot)
    registered(VEHICLES, "plain", PlainMultirotor)
    check_vehicle_model(load_scenario("case1", ["swarm.vehicle=multirotor"]))
    check_vehicle_model(load_scenario("case1", ["swarm.vehicle=my_autopilot"]))
    for name in ("point_mass", "plain"):
        with pytest.raises(
            ScenarioError, match=r"swarm.vehicle: a MAVLink vehicle tracks velocity setpoints: use .*'multirotor'"
        ):
            check_vehicle_model(load_scenario("case1", [f"swarm.vehicle={name}"]))


def test_feed_forward_limits_tracking_and_the_record_follow_the_vehicles_declarations(registered):
    registered(VEHICLES, "fed", FedMultirotor)
    scn = load_scenario("case1", ["swarm.vehicle=fed"])
    assert envelope(scn) == (ENVELOPE_MARGIN * 7.0 + SPEED_SLACK, ENVELOPE_MARGIN * 3.0)
    check_vehicle_model(scn)
    with pytest.raises(ScenarioError, match=r"swarm.vehicle.tau: too slow"):
        check_vehicle_model(load_scenario("case1", ["swarm.vehicle={type: fed, tau: 2}"]))
    assert simulate(scn.model_copy(update={"duration": 0.05})).scenario.swarm.vehicle.params == {"tau": 0.5}
    plain = load_scenario("case1", ["swarm.vehicle=multirotor", "duration=0.05"])
    assert simulate(plain).scenario.swarm.vehicle.params == {}
    fleet = SimFleet(scn, free_ports(1, kind="udp"))
    try:
        assert all(veh.flies_acceleration for veh in fleet.vehicles)
    finally:
        fleet.close()


def test_a_formation_target_belongs_to_a_law_that_declares_one(registered):
    from swarmfield.laws.formation import FormationLaw

    class MyFormation(FormationLaw):
        pass

    registered(LAWS, "my_formation", MyFormation)
    shape = "targets.0.formation={spacing: 4.0}"
    load_scenario("case1", ["controller.law=my_formation", shape])
    with pytest.raises(
        ScenarioError, match=r"targets\[0\].formation: is held by controller.law 'formation', 'my_formation' only"
    ):
        load_scenario("case1", ["controller.law=reynolds", shape])


def test_law_names_of_the_studies_follow_the_registry_and_the_potentials_declared(registered):
    class Mine(GradientAPF):
        default_potential = "gaussian"

    registered(LAWS, "mine", Mine)
    assert law_values("mine", False) == {"controller.law": "mine", "controller.repulsive.type": "gaussian"}
    assert law_values("mine:sinusoidal", True)["controller.obstacle.type"] == "sinusoidal"
    assert law_values("reynolds", True) == {"controller.law": "reynolds"}
    with pytest.raises(ScenarioError, match="'reynolds:gaussian': reynolds takes no potential family"):
        law_values("reynolds:gaussian", True)
    with pytest.raises(ScenarioError, match=r"unknown law 'flock' \(known: .*mine\[:<family>\].*reynolds"):
        law_values("flock", True)
    with pytest.raises(ScenarioError, match="'thesis': thesis needs a family"):
        law_values("thesis", True)
    # degrade: a bare thesis keeps the scenario's own potentials, and its law where that is the thesis's
    assert law_values("thesis", True, own_law="thesis") == {}
    assert law_values("thesis", True, own_law="reynolds") == {"controller.law": "thesis"}
    assert law_values("gradient_apf", True, own_law="gradient_apf") == {}  # the scenario's own family kept
    assert law_values("gradient_apf", True, own_law="thesis")["controller.repulsive.type"] == "gradient"


class MyScore(Metric):
    """A plugin's metric declaring the quantity of its key."""

    keys = ("my_score",)
    quantities = {"my_score": ("my score", "m/s")}


def test_every_metric_key_declares_its_quantity_and_a_plugins_reaches_the_axis(registered):
    for name, metric in METRICS.items():
        for key in metric.keys:
            if key not in metric.structured:
                assert metric.quantities.get(key, ("", ""))[1], f"{name}: {key} declares no unit"
    assert "unit not known" in quantity_label("my_score")
    registered(METRICS, "my_score", MyScore)
    assert quantity_label("my_score") == "my score (m/s)\nmy_score"
    assert metric_label("my_score") == "my score (m/s)"


def test_the_bridge_feeds_the_acceleration_forward_only_to_the_vehicles_that_take_it():
    from types import SimpleNamespace

    from swarmfield.mavlink.bridge_links import Links
    from swarmfield.mavlink.protocol import VELOCITY_ACCELERATION, VELOCITY_ONLY

    sent = []
    links = object.__new__(Links)
    links._send = lambda agent, link, kind, **fields: sent.append((agent.index, fields))
    agents = [SimpleNamespace(index=i, link=i, sysid=1, compid=1) for i in range(3)]
    rate = np.array([[1.0, 2.0, 3.0]] * 3)
    links._stream(np.zeros((3, 3)), 0, agents, rate, np.array([True, False, True]))
    masks = {i: f["type_mask"] for i, f in sent}
    assert masks == {0: VELOCITY_ACCELERATION, 1: VELOCITY_ONLY, 2: VELOCITY_ACCELERATION}
    assert all(f["afx"] == 0.0 and f["afz"] == 0.0 for i, f in sent if i == 1)
    assert all(f["afz"] != 0.0 for i, f in sent if i != 1)


def test_the_agents_taking_feedforward_follow_their_groups_vehicles(registered):
    from swarmfield.dynamics.vehicles.base import takes_feedforward

    registered(VEHICLES, "fed", FedMultirotor)
    one = load_scenario("head_on", ["swarm.vehicle=fed"])  # one vehicle for both groups: once a numpy error
    assert one.group_sizes == [100, 100] and takes_feedforward(one).tolist() == [True] * 200
    mixed = load_scenario("head_on", ["swarm.vehicle=[fed, multirotor]"])
    assert takes_feedforward(mixed).tolist() == [True] * 100 + [False] * 100
