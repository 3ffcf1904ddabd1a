"""A result as a pandas DataFrame and an xarray Dataset, labelled."""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield.engine.run import simulate
from swarmfield.scenario.load import load_scenario


@pytest.fixture(scope="module")
def result():
    return simulate(load_scenario("case1", ["duration=0.05"]))


def test_to_pandas_is_the_long_table(result):
    df = result.to_pandas()
    S, N = result.positions.shape[:2]
    assert len(df) == S * N
    row = df[(df.agent == 3)].iloc[7]
    np.testing.assert_array_equal(row[["x", "y", "z"]].to_numpy(float), result.positions[7, 3])
    assert "name: case1" in df.attrs["scenario"] and df.attrs["seed"] == result.seed


def test_to_xarray_has_labelled_dims_and_attrs(result):
    ds = result.to_xarray()
    assert ds["positions"].dims == ("sample", "agent", "axis")
    assert ds["saturated"].dims == ("sample", "agent")
    assert ds["target_index"].dims == ("sample",)
    assert list(ds["axis"].values) == ["x", "y", "z"]
    np.testing.assert_array_equal(ds["t"].values, result.t)
    np.testing.assert_array_equal(ds["positions"].sel(agent=2, axis="y").values, result.positions[:, 2, 1])
    assert ds.attrs["seed"] == result.seed and ds.attrs["dt"] == result.dt
    assert "versions" in ds.attrs and "scenario" in ds.attrs


def test_a_subset_keeps_its_agent_ids():
    res = simulate(load_scenario("case1", ["duration=0.05", "recording.agents=[1, 4]"]))
    ds = res.to_xarray()
    np.testing.assert_array_equal(ds["agent"].values, [1, 4])
    np.testing.assert_array_equal(ds["security_distance"].values, res.security_distance[[1, 4]])
