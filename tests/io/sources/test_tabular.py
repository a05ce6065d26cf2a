"""io.sources.tabular: the spec's grid (given or from the data), action discretisation and
T(s'|s,a) counted from the data."""
import numpy as np
import pytest

from mce_irl_ros.io.sources import read_source, spec_from_dict
from mce_irl_ros.io.sources.tabular import (
    discrete_actions,
    discretiser,
    grid_bounds,
    mdp_from_data,
)
from tests.io.sources._bags import spec, write_robot_bag


@pytest.fixture(scope="module")
def cols(tmp_path_factory):
    bag = write_robot_bag(tmp_path_factory.mktemp("tab") / "b")
    return read_source(spec(), bag).columns


def test_grid_from_the_data_and_given(cols):
    tab = spec_from_dict(spec(tabular={"bins": [4, 4]})).tabular
    low, high, given = grid_bounds(tab, cols)
    assert not given and low[0] < 0 + 1e-6 and high[1] > 2.0 - 1e-6 and high[1] < 2.0 + 1e-6
    d = discretiser(tab, cols)
    assert d.bins == (4, 4) and d.index(cols.next_state[-1:, :2])[0] == 15
    tab = spec_from_dict(spec(tabular={"bins": [2, 2], "low": [0, 0], "high": [1, 1]})).tabular
    assert grid_bounds(tab, cols)[2] is True
    r = read_source(spec(tabular={"bins": [2, 2], "low": [0, 0], "high": [1, 1]}),
                    cols.bags[0]).report
    assert r.grid["outside"] > 0 and r.grid["bounds"] == "given"


def test_actions_and_mdp_from_data(cols):
    tab = spec_from_dict(spec(tabular={"bins": [4, 4], "actions": "king_moves"})).tabular
    a, n = discrete_actions(tab, np.clip(cols.action, -1, 1))
    assert n == 9 and (a >= 0).all()
    assert a[0] == 0 and a[cols.episode_id == 1][0] == 1       # (0, 0) stay, (1, 0) east
    mdp, counts = mdp_from_data(cols, discretiser(tab, cols), a, n, horizon=10)
    assert mdp.n_states == 16 and mdp.n_actions == 9 and counts.sum() == len(cols)
    mdp.validate()
    assert np.isclose(mdp.initial.sum(), 1.0) and mdp.initial[0] == 1.0    # every episode starts at 0
    idx = discrete_actions(spec_from_dict(spec(tabular={"bins": [4, 4], "actions": "index"}))
                           .tabular, np.array([[2.0], [np.nan], [1.5]]))
    assert idx[0].tolist() == [2, -1, -1] and idx[1] == 3
