"""The FQI agent's pickle-free file (hvac_gym.fqi_io): exact round trip, refusal of damaged or foreign files,
and the dataset cache's handling of a missing or unreadable agent."""

import pickle

import numpy as np
import pytest
import skops.io as sio
from hypothesis import given, settings
from hypothesis import strategies as st

from hvac_gym.controllers import FQIController
from hvac_gym.env import I_SEASON, I_STEPS_LEFT, I_TIMESTEP, N_ACTIONS, OBS_DIM, action_mask
from hvac_gym.fqi_io import FQIFileError
from hvac_gym.offline import datasets
from hvac_gym.offline.datasets import fqi_agent_path, generate_dataset, load_fqi_agent

TINY = {"n_estimators": 2, "n_iterations": 1, "warm_iterations": 1, "refit_every": 2}
DATES = {"start_date": "2016-06-01", "end_date": "2016-06-02"}


def _observation(rng: np.random.Generator, winter: bool, step: int) -> np.ndarray:
    o = rng.normal(size=OBS_DIM).astype(np.float32)
    o[I_SEASON], o[I_TIMESTEP], o[I_STEPS_LEFT] = float(winter), step, 50 - step
    return o


def _trained(seed: int = 0, episodes: int = 4, **kwargs) -> FQIController:
    """An agent that has acted, stored transitions and fitted (epsilon-greedy on random observations)."""
    agent = FQIController(seed=seed, **{**TINY, "epsilon_decay_episodes": 6, **kwargs})
    rng = np.random.default_rng(seed)
    for e in range(episodes):
        for t in range(5, 15):
            o, nxt = _observation(rng, e % 2 == 1, t), _observation(rng, e % 2 == 1, t + 1)
            a = agent.act(o)
            agent.observe(o, a, float(rng.normal()), nxt, t == 14)
        agent.end_episode()
    return agent


def _same_behaviour(a: FQIController, b: FQIController, seed: int = 1) -> None:
    """Same Q, same epsilon-greedy draws, same refit afterwards."""
    obs = np.stack([_observation(np.random.default_rng(seed + i), i % 2 == 0, 6 + i) for i in range(8)])
    np.testing.assert_array_equal(a.q_values(obs), b.q_values(obs))
    assert [a.act(o) for o in obs] == [b.act(o) for o in obs]
    for agent in (a, b):
        for o in obs:
            agent.observe(o, 0, -1.0, o, False)
        agent.fit(1)
    np.testing.assert_array_equal(a.q_values(obs), b.q_values(obs))


@pytest.mark.parametrize("kwargs", [{}, {"advantage": False, "season_epsilon": True, "max_samples": 30}])
def test_a_saved_agent_acts_explores_and_refits_as_the_original(tmp_path, kwargs):
    agent = _trained(**kwargs)
    agent.observe(np.zeros(OBS_DIM, np.float32), 1, 0.5, np.zeros(OBS_DIM, np.float32), False)  # mid-episode
    agent.save(tmp_path / "a.skops")
    again = FQIController.load(tmp_path / "a.skops")
    assert again.episodes == agent.episodes and again.season_episodes == agent.season_episodes
    assert again._episode_winter == agent._episode_winter and again.n_transitions == agent.n_transitions
    assert again.rng.bit_generator.state == agent.rng.bit_generator.state
    assert {k: getattr(again, k) for k in agent.state()["params"]} == agent.state()["params"]
    np.testing.assert_array_equal(np.stack(again._next_mask), np.stack(agent._next_mask))
    assert again._rew == agent._rew and again._act == agent._act and again._done == agent._done
    _same_behaviour(agent, again)


def test_an_agent_that_never_fitted_round_trips(tmp_path):
    agent = FQIController(seed=3)
    agent.save(tmp_path / "fresh.skops")
    again = FQIController.load(tmp_path / "fresh.skops")
    assert again.model is None and again.value_model is None and again.n_transitions == 0
    o = np.zeros(OBS_DIM, np.float32)
    o[I_TIMESTEP] = 10
    assert again.act(o) == agent.act(o)  # random among the feasible actions, same draw


def _rewrite(src, dst, edit) -> None:
    """``src``'s state, edited by ``edit(state)``, dumped to ``dst`` (what a damaged or crafted file holds)."""
    state = sio.load(src, trusted=["sklearn.tree._tree.Tree"])
    edit(state)
    sio.dump(state, dst)


def _set_node(state: dict, array: str, node: int, value: int) -> None:
    tree = state["value_model"].estimators_[0].tree_
    nodes = tree.__getstate__()
    field = {"children_left": "left_child", "children_right": "right_child", "feature": "feature"}[array]
    nodes["nodes"][field][node] = value
    tree.__setstate__(nodes)


@pytest.mark.parametrize(
    ("array", "value", "message"),
    [
        ("children_left", 10**6, r"value_model.estimators_\[0\] node 0 has child 1000000"),
        ("children_right", 0, r"node 0 has child 0, outside \(0, "),
        ("feature", OBS_DIM + 3, rf"node 0 splits on feature {OBS_DIM + 3} of {OBS_DIM}"),
    ],
)
def test_a_tree_with_out_of_range_nodes_is_refused_before_it_predicts(tmp_path, array, value, message):
    _trained().save(tmp_path / "good.skops")
    _rewrite(tmp_path / "good.skops", tmp_path / "bad.skops", lambda s: _set_node(s, array, 0, value))
    with pytest.raises(FQIFileError, match=message) as info:
        FQIController.load(tmp_path / "bad.skops")
    assert "bad.skops" in str(info.value)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda s: s.update(format="something else"), "format is 'something else'"),
        (lambda s: s.update(version=99), "version is 99, this code reads 1"),
        (lambda s: s.pop("rng"), "has no rng"),
        (lambda s: s["params"].pop("gamma"), "params has keys"),
        (lambda s: s.update(model=[None] * 3), f"list of {N_ACTIONS} ensembles"),
        (lambda s: s["transitions"].update(act=np.full(len(s["transitions"]["act"]), 99)), "actions outside"),
        (lambda s: s["transitions"].update(rew=s["transitions"]["rew"][:-1]), r"transitions\['rew'\] has shape"),
        (lambda s: s["transitions"].update(obs=s["transitions"]["obs"].astype(np.float64)), "has dtype float64"),
        (lambda s: s["counters"].pop("episodes"), "counters are malformed"),
    ],
)
def test_a_file_with_a_wrong_field_names_the_field(tmp_path, edit, message):
    _trained().save(tmp_path / "good.skops")
    _rewrite(tmp_path / "good.skops", tmp_path / "bad.skops", edit)
    with pytest.raises(FQIFileError, match=message):
        FQIController.load(tmp_path / "bad.skops")


class Foreign:
    """A type no FQI file holds (skops would rebuild it by calling its class)."""

    def __init__(self) -> None:
        self.x = 1


def test_foreign_types_and_torn_files_are_refused(tmp_path):
    sio.dump({"format": "sb3-offline FQIController", "x": Foreign()}, tmp_path / "foreign.skops")
    with pytest.raises(FQIFileError, match="holds types an FQI agent does not have"):
        FQIController.load(tmp_path / "foreign.skops")
    _trained().save(tmp_path / "good.skops")
    data = (tmp_path / "good.skops").read_bytes()
    (tmp_path / "torn.skops").write_bytes(data[: len(data) // 2])
    with pytest.raises(FQIFileError, match="torn.skops: is not a readable skops archive"):
        FQIController.load(tmp_path / "torn.skops")
    (tmp_path / "pickle.skops").write_bytes(pickle.dumps(_trained()))
    with pytest.raises(FQIFileError, match="is not a readable skops archive"):
        FQIController.load(tmp_path / "pickle.skops")


@settings(max_examples=25, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(0, N_ACTIONS - 1), st.floats(-1e3, 1e3, allow_nan=False), st.booleans()),
        max_size=12,
    )
)
def test_any_replay_memory_round_trips_exactly(tmp_path_factory, steps):
    agent = FQIController(seed=1)
    rng = np.random.default_rng(len(steps))
    for action, reward, done in steps:
        o = rng.normal(size=OBS_DIM).astype(np.float32)
        agent.observe(o, action, reward, -o, done, next_mask=action_mask(o))
    path = tmp_path_factory.mktemp("memory") / "agent.skops"
    agent.save(path)
    again = FQIController.load(path)
    assert again._act == agent._act and again._rew == agent._rew and again._done == agent._done
    for mine, theirs in ((again._obs, agent._obs), (again._next, agent._next), (again._next_mask, agent._next_mask)):
        assert len(mine) == len(theirs) and all(np.array_equal(x, y) for x, y in zip(mine, theirs))


def test_the_cache_never_reads_a_legacy_pickle_and_retrains_the_same_agent(tmp_path):
    ds = generate_dataset("E", "fqi", 2016, 0, str(tmp_path), fqi_kwargs=TINY, **DATES)
    path = fqi_agent_path("E", 2016, 0, str(tmp_path), "rc", TINY, **DATES)
    assert path.suffix == ".skops" and path.exists()
    first = load_fqi_agent("E", 2016, 0, str(tmp_path), "rc", TINY, **DATES)
    # a cache from before the skops file: the agent as a pickle that would run code when loaded
    path.unlink()
    legacy = path.with_suffix(".pkl")
    legacy.write_bytes(b"not to be unpickled")
    with pytest.warns(UserWarning, match=r"agent\.pkl is a pickle and is not read: training FQI again"):
        again = load_fqi_agent("E", 2016, 0, str(tmp_path), "rc", TINY, **DATES)
    assert legacy.read_bytes() == b"not to be unpickled" and path.exists()
    _same_behaviour(first, again)
    np.testing.assert_array_equal(
        generate_dataset("E", "fqi", 2016, 0, str(tmp_path), fqi_kwargs=TINY, **DATES).rewards, ds.rewards
    )


def test_an_unreadable_cached_agent_is_trained_again_with_a_warning(tmp_path, monkeypatch):
    generate_dataset("E", "fqi", 2016, 0, str(tmp_path), fqi_kwargs=TINY, **DATES)
    path = fqi_agent_path("E", 2016, 0, str(tmp_path), "rc", TINY, **DATES)
    path.write_bytes(b"torn")
    calls = []
    train = datasets.train_fqi
    monkeypatch.setattr(datasets, "train_fqi", lambda *a, **k: calls.append(a) or train(*a, **k))
    with pytest.warns(UserWarning, match="is not a readable skops archive.*training FQI again"):
        agent = load_fqi_agent("E", 2016, 0, str(tmp_path), "rc", TINY, **DATES)
    assert len(calls) == 1 and agent.model is not None
    assert load_fqi_agent("E", 2016, 0, str(tmp_path), "rc", TINY, **DATES).n_transitions == agent.n_transitions
    assert len(calls) == 1  # the rewritten file is read, not retrained
