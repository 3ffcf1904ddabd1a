"""swarmfield.testing: every built-in law, vehicle model and metric meets its contract, and each
check fails, naming what failed, on a component broken in that one way."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from pydantic import BaseModel

from swarmfield.config.types import StrictModel
from swarmfield.dynamics.vehicles.base import VehicleModel
from swarmfield.dynamics.vehicles.multirotor import Multirotor
from swarmfield.laws.apf import GradientAPF
from swarmfield.laws.base import Law
from swarmfield.laws.orca import ORCA
from swarmfield.metrics.base import Metric
from swarmfield.metrics.motion import ControlEffort
from swarmfield.registry import LAWS, METRICS, VEHICLES
from swarmfield.testing import check_law, check_metric, check_vehicle

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "examples" / "extensions.py"


@pytest.mark.parametrize("name", LAWS.names())
def test_every_registered_law_meets_the_contract(name):
    check_law(LAWS.get(name))  # orca_pyrvo without pyrvo: a skip (unittest.SkipTest), not a pass


@pytest.mark.parametrize("name", VEHICLES.names())
def test_every_registered_vehicle_meets_the_contract(name):
    check_vehicle(VEHICLES.get(name))


@pytest.mark.parametrize("name", METRICS.names())
def test_every_registered_metric_meets_the_contract(name):
    check_metric(METRICS.get(name))


def test_the_examples_of_the_extending_guide_meet_their_contracts():
    spec = importlib.util.spec_from_file_location("swarmfield_contract_examples", EXAMPLES)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    check_law(mod.SoftSeparation)
    check_vehicle(mod.Draggy, drag=0.8)
    check_metric(mod.PeakSpeed)


def test_a_registered_component_is_named_and_an_unregistered_one_is_removed_after_its_check():
    LAWS.register("nans", NaNs)
    try:
        with pytest.raises(AssertionError, match=r"^law 'nans' \(.*NaNs\): the law's command"):
            check_law(NaNs)
    finally:
        LAWS.unregister("nans")
    before = LAWS.names()
    check_law(Damped)  # the unbroken law passes, registered for the check only
    assert LAWS.names() == before


# --- laws broken one way each ---------------------------------------------------------------------


class Damped(Law):
    """A correct law: u = -k (v - v*)."""

    senses = "neighbourhood"

    def __init__(self, k):
        self.k = k

    @classmethod
    def from_scenario(cls, scn, params=None):
        return cls(scn.controller.k)

    def __call__(self, nb):
        return -self.k * (nb.v - nb.v_target)


def _broken_declaration(base):
    class Misdeclared(base):
        dims = (4,)

    Misdeclared.__name__ = base.__name__
    return Misdeclared


class NaNs(Damped):
    def __call__(self, nb):
        out = super().__call__(nb)
        out[0, 0, 0] = np.nan
        return out


class FlatShape(Damped):
    def __call__(self, nb):
        return super().__call__(nb)[..., 0]


class Stateful(Damped):
    calls = 0

    def __call__(self, nb):
        type(self).calls += 1
        return super().__call__(nb) * type(self).calls


class MixesSwarms(Damped):
    def __call__(self, nb):
        u = super().__call__(nb)
        return u + u.mean(axis=0, keepdims=True)


class LooseParams(BaseModel):  # not a StrictModel: an unknown key passes
    gain: float = 1.0


class Loose(Damped):
    Params = LooseParams


class NoDefaults(StrictModel):
    gain: float


class NeedsParams(Damped):
    Params = NoDefaults


class WrongCompiled(GradientAPF):
    """The numpy law changed, the inherited compiled form not: the two disagree."""

    def __call__(self, nb):
        return 2.0 * super().__call__(nb)


class Raises(Damped):
    def __call__(self, nb):
        raise ValueError("no neighbours today")


class WrongDirect(ORCA):
    """ORCA whose own evaluation from the state drifts from its call on the loop's neighbourhood."""

    def direct(self, x, v, v_target, c, b, k, radius):
        u, index = super().direct(x, v, v_target, c, b, k, radius)
        return u + 1e-6, index


class FarDirect(ORCA):
    """ORCA whose own search returns the farthest agents instead of the nearest."""

    def direct(self, x, v, v_target, c, b, k, radius):
        u, index = super().direct(x, v, v_target, c, b, k, radius)
        return u, index[..., ::-1] * 0


@pytest.mark.parametrize(
    ("cls", "message"),
    [
        (NaNs, r"the law's command \(B = 2\): the desired accelerations: 1 entries not finite"),
        (FlatShape, r"the desired accelerations: expected shape \(2, 6, 3\), got \(2, 6\)"),
        (Stateful, r"the same input twice \(a law holds no state\)"),
        (MixesSwarms, r"swarm 0 alone against swarm 0 of the batch \(swarms are independent\)"),
        (Loose, r"Params: accepted an unknown key"),
        (NeedsParams, r"Params\(\) \(the defaults a scenario without params gets\): raised ValidationError"),
        (WrongCompiled, r"the compiled form's first command against the numpy law's"),
        (Raises, r"law\(neighbourhood\): raised ValueError: no neighbours today"),
        (WrongDirect, r"direct: its command against the law's on the loop's neighbourhood"),
        (FarDirect, r"direct: its neighbours: the law's own search must find the loop's k nearest"),
        (_broken_declaration(Damped), r"dims: must be a non-empty subset of \(2, 3\)"),
        (dict, r"class: a law subclasses swarmfield.laws.base.Law"),
    ],
)
def test_check_law_fails_a_law_broken_one_way_naming_the_check(cls, message):
    with pytest.raises(AssertionError, match=message):
        check_law(cls)
    assert "_checked_" + cls.__name__.lower() not in LAWS


def test_check_law_skips_a_law_that_cannot_run_here():
    class Missing(Damped):
        @classmethod
        def unavailable(cls):
            return "needs a package that is not installed"

    with pytest.raises(pytest.skip.Exception, match="needs a package"):
        check_law(Missing)


# --- vehicle models broken one way each -----------------------------------------------------------


class Lag(VehicleModel):
    """A correct model: v' = a - 0.5 v."""

    @classmethod
    def rates(cls, a, v, s, wind, cols):
        return a - 0.5 * v, np.zeros_like(a), np.zeros(a.shape[:2], dtype=bool)


class NaNRates(Lag):
    @classmethod
    def rates(cls, a, v, s, wind, cols):
        vd, sd, lim = super().rates(a, v, s, wind, cols)
        vd[-1, -1, -1] = np.nan
        return vd, sd, lim


class Mutates(Lag):
    @classmethod
    def rates(cls, a, v, s, wind, cols):
        a *= 2.0
        return super().rates(a, v, s, wind, cols)


class NotIdempotent(Lag):
    @classmethod
    def project(cls, v, wind, cols):
        return 0.5 * v


class FalseIdentity(Lag):
    identity = True


class IntLimited(Lag):
    @classmethod
    def rates(cls, a, v, s, wind, cols):
        vd, sd, _ = super().rates(a, v, s, wind, cols)
        return vd, sd, np.zeros(a.shape[:2])


class WrongKernel(Multirotor):
    """Declares the multirotor's compiled code, but its numpy rates are another model's."""

    kernel_code = 1

    @classmethod
    def rates(cls, a, v, s, wind, cols):
        vd, sd, lim = super().rates(a, v, s, wind, cols)
        return 0.5 * vd, sd, lim


class BadColumn(Lag):
    @classmethod
    def columns(cls, params):
        return {"drag": float("inf")}


@pytest.mark.parametrize(
    ("cls", "message"),
    [
        (NaNRates, r"rates: v_dot: 1 entries not finite"),
        (Mutates, r"rates leaves its input a unchanged"),
        (NotIdempotent, r"project of a projected velocity \(it is in the envelope already\)"),
        (FalseIdentity, r"identity: v_dot is the command"),
        (IntLimited, r"rates: limited: expected a bool array"),
        (WrongKernel, r"compiled rates' v_dot against the numpy form's"),
        (BadColumn, r"columns\(params\): drag must be a finite number"),
        (int, r"class: a vehicle model subclasses VehicleModel"),
    ],
)
def test_check_vehicle_fails_a_model_broken_one_way_naming_the_check(cls, message):
    check_vehicle(Lag)  # the unbroken model passes: the failure below is the one change's
    with pytest.raises(AssertionError, match=message):
        check_vehicle(cls)
    assert "_checked_" + cls.__name__.lower() not in VEHICLES


# --- metrics broken one way each ------------------------------------------------------------------


class LastSpeed(Metric):
    """A correct metric: the mean speed at the last sample."""

    keys = ("last_speed",)

    def __init__(self, ctx):
        super().__init__(ctx)
        self.value = np.zeros(ctx.B)

    def update(self, samples):
        self.value = np.linalg.norm(samples.v[-1], axis=-1).mean(axis=-1)

    def result(self, b, ids=None):
        return {"last_speed": float(self.value[b])}


class CountsBlocks(LastSpeed):
    """Counts calls, not samples: fed one sample at a time it says something else."""

    def __init__(self, ctx):
        super().__init__(ctx)
        self.blocks = 0

    def update(self, samples):
        self.blocks += 1
        self.value = np.full(self.ctx.B, float(self.blocks))


class MissingKey(LastSpeed):
    keys = ("last_speed", "first_speed")


class TableOfAnother(LastSpeed):
    table = {"speed": "speed (m/s)"}


class MixedSwarms(LastSpeed):
    def update(self, samples):
        self.value = np.full(samples.x.shape[1], np.linalg.norm(samples.v[-1], axis=-1).mean())


class FlagNotBool(LastSpeed):
    flags = frozenset({"last_speed"})


class Clashes(LastSpeed):
    keys = ("min_distance",)

    def result(self, b, ids=None):
        return {"min_distance": float(self.value[b])}


class Random(LastSpeed):
    def update(self, samples):
        self.value = np.random.default_rng().random(samples.x.shape[1])


@pytest.mark.parametrize(
    ("cls", "message"),
    [
        (CountsBlocks, r"fed one sample at a time against fed the whole record: last_speed is"),
        (MissingKey, r"over the whole record: result gives no value for \['first_speed'\]"),
        (TableOfAnother, r"table: names \['speed'\], which are not among keys"),
        (MixedSwarms, r"swarm 0 of a batch against it alone \(swarms are independent\)"),
        (FlagNotBool, r"last_speed: is declared a flag"),
        (Clashes, r"keys: \['min_distance'\] are the keys of the registered metric 'min_distance' too"),
        (Random, r"the same run twice \(determinism\): last_speed is"),
        (str, r"class: a metric subclasses swarmfield.metrics.base.Metric"),
    ],
)
def test_check_metric_fails_a_metric_broken_one_way_naming_the_check(cls, message):
    with pytest.raises(AssertionError, match=message):
        check_metric(cls)
    assert "_checked_" + cls.__name__.lower() not in METRICS


def test_the_unbroken_metric_passes_and_a_copy_of_a_registered_one_clashes():
    check_metric(LastSpeed)

    class Effort(ControlEffort):  # registered beside the original, its keys would overwrite the original's
        pass

    with pytest.raises(AssertionError, match="are the keys of the registered metric 'control_effort' too"):
        check_metric(Effort)
