"""The LunarLander benchmark package (``sb3_offline_lunarlander``): its ids, the thesis-matched medium dataset
and the deprecated ``sb3_offline.datasets.lunarlander`` alias."""

import importlib
import importlib.util
import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import sb3_offline_lunarlander as lunar
from sb3_offline.datasets import as_dataset, registry
from sb3_offline_lunarlander import agents, collection, generate

REPO = Path(__file__).resolve().parents[1]


def test_library_registry_does_not_import_the_benchmark_package():
    # the entry point is loaded on first use of the registry: importing the library alone loads no benchmark code
    code = "import sb3_offline, sb3_offline.datasets, sys; print('sb3_offline_lunarlander' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_thesis_ids_registered_and_sharing_the_default_files_where_the_data_is_the_same():
    ids = registry.list_datasets()
    for variant in lunar.VARIANTS:
        for quality in lunar.QUALITIES:
            assert lunar.dataset_id(variant, quality, thesis=True) in ids
    same = [("discrete", "random"), ("discrete", "expert"), ("continuous", "random"), ("continuous", "expert")]
    for variant, quality in same:
        thesis = registry.dataset_path(lunar.dataset_id(variant, quality, thesis=True), quick=False)
        assert thesis == registry.dataset_path(lunar.dataset_id(variant, quality), quick=False)
    for variant in lunar.VARIANTS:  # both medium agents are near-expert at their training exploration
        own = registry.dataset_path(f"lunarlander-{variant}-medium-thesis-v0", quick=False)
        assert own.name == f"lunarlander-{variant}-medium-thesis-v0.npz"
        assert collection.THESIS_MEDIUM_EXPLORATION[variant] is None  # calibrated for the agent at hand


def test_thesis_medium_needs_the_default_family_first(tmp_path):
    with pytest.raises(FileNotFoundError, match="make_datasets\\('discrete'\\) first.*lunarlander-discrete-medium.pt"):
        generate.make_thesis_medium("discrete", tmp_path, n_transitions=10)
    with pytest.raises(ValueError, match="variant"):
        generate.make_thesis_medium("hovering", tmp_path)


@pytest.mark.slow
def test_thesis_medium_via_registry_uses_its_exploration_and_the_default_reference_scores(tmp_path, monkeypatch):
    monkeypatch.setenv("SB3_OFFLINE_CACHE", str(tmp_path))
    monkeypatch.setenv("SB3_OFFLINE_QUICK", "1")
    monkeypatch.setenv("SB3_OFFLINE_LUNAR_N", "400")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # a quick agent is far from the thesis's score: warned
        ds = as_dataset("lunarlander-discrete-medium-thesis-v0")
    random, expert = as_dataset("lunarlander-discrete-random-v0"), as_dataset("lunarlander-discrete-expert-v0")
    default = as_dataset("lunarlander-discrete-medium-v0")
    m = ds.metadata
    assert len(ds) == 400 and m["dataset_id"] == "lunarlander-discrete-medium-thesis-v0"
    calib = m["calibration"]  # a bisection over epsilon towards the thesis's score, on the same reference scores
    assert len(calib["trials"]) == generate.QUICK_CALIBRATION_STEPS and calib["target_d4rl"] == 72.2
    first, second = (t["exploration"] for t in calib["trials"][:2])  # halves of (0.1, 1.0)
    assert first == pytest.approx(0.55) and second == pytest.approx(
        0.775 if calib["trials"][0]["d4rl_score"] > 72.2 else 0.325
    )
    for before, after in zip(calib["trials"], calib["trials"][1:]):  # moves towards more or less exploration
        assert (after["exploration"] > before["exploration"]) == (before["d4rl_score"] > 72.2)
    assert m["epsilon"] == calib["exploration"] and 0.1 < m["epsilon"] < 1.0 and default.metadata["epsilon"] == 0.1
    assert m["ref_min_score"] == random.metadata["behavior_score"] == calib["ref_min_score"]
    assert m["ref_max_score"] == expert.metadata["behavior_score"]
    want = 100 * (m["behavior_score"] - m["ref_min_score"]) / (m["ref_max_score"] - m["ref_min_score"])
    assert m["d4rl_score"] == pytest.approx(want)
    assert not np.array_equal(ds.actions, default.actions)  # collected afresh, not a copy
    assert (tmp_path / "quick" / "lunarlander-discrete-medium-thesis-v0.npz.sha256").exists()
    assert (tmp_path / "quick" / "lunarlander-discrete-medium-thesis-summary.json").exists()
    spec = importlib.util.spec_from_file_location("lunar_report", REPO / "benchmarks" / "lunarlander" / "report.py")
    report = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(report)
    text = report.table(tmp_path / "quick")  # the summaries of the family and of the thesis-matched medium
    row = next(line for line in text.splitlines() if "medium-thesis" in line)
    assert f"exploration {m['epsilon']:.3f}" in row and f"| {m['d4rl_score']:.2f} | 72.20 |" in row


@pytest.mark.parametrize("variant", ["discrete", "continuous"])
def test_behaviour_agent_training_is_reproducible_from_its_seed(tmp_path, variant):
    """Two trainings of a behaviour agent with one seed give the same weights and returns: the DDQN of
    2026-12-12 was not repeated by its 2026-12-14 rerun because that run rendered (``rgb_array``: exhaust
    particles as Box2D bodies), not because training is nondeterministic."""
    import torch as th

    runs = []
    for name in ("a", "b"):
        folder = tmp_path / name
        record = agents.train_behaviour_agents(variant, folder, seed=3, max_timesteps=600, quick=True, verbose=0)
        model = agents.load_agent(agents.agent_path(folder, variant, "expert"), variant)
        runs.append((record["expert"], [p.detach().clone() for p in model.policy.parameters()]))
    (first, weights_a), (second, weights_b) = runs
    assert first["timesteps"] == second["timesteps"] == 600
    assert np.isfinite(first["mean_last_10"]) and first["mean_last_10"] == second["mean_last_10"]
    assert all(th.equal(a, b) for a, b in zip(weights_a, weights_b, strict=True))
    assert not all(th.equal(a, th.zeros_like(a)) for a in weights_a)


@pytest.mark.parametrize("quick", [False, True])
def test_ddqn_epsilon_decays_over_fixed_env_steps_whatever_the_training_cap(quick):
    """SB3 counts ``exploration_fraction`` as a share of ``learn()``'s total; the behaviour agent's cap must not
    change its exploration (a 10^6 cap had decayed over 120,000 steps, the default 1.5 x 10^6 over 180,000)."""
    from stable_baselines3.common.env_util import make_vec_env

    decay = agents.QUICK_EXPLORATION_STEPS if quick else agents.DDQN_EXPLORATION_STEPS
    env = make_vec_env(agents.ENV_ID, n_envs=1, seed=0, env_kwargs=agents.env_kwargs("discrete"))
    try:
        for cap in (decay * 2, 1_000_000, agents.DEFAULT_MAX_TIMESTEPS, 3_000_000):
            model = agents.make_agent("discrete", env, 0, quick=quick, total_timesteps=cap)
            eps = [float(model.exploration_schedule(1 - t / cap)) for t in (0, decay // 2, decay, decay + 1)]
            final = agents.TRAIN_EPSILON
            assert eps == pytest.approx([1.0, (1.0 + final) / 2, final, final]), cap
    finally:
        env.close()
    # the default cap gives RL-Zoo's fraction exactly: the agents of the cached datasets are unchanged
    assert agents.DDQN_EXPLORATION_STEPS / agents.DEFAULT_MAX_TIMESTEPS == 0.12
    with pytest.raises(ValueError, match="total_timesteps must be > 0"):
        agents.make_agent("discrete", None, 0, total_timesteps=0)


@pytest.mark.parametrize("variant", ["discrete", "continuous"])
def test_saved_agent_acts_as_the_trained_one_and_bad_files_are_named(tmp_path, variant):
    """The ``.pt`` agent (weights only, read without pickles) predicts what the trained agent predicts; a torn,
    foreign or mismatched file is an error naming the file and the problem."""
    import torch as th
    from stable_baselines3.common.env_util import make_vec_env

    env = make_vec_env(agents.ENV_ID, n_envs=1, seed=0, env_kwargs=agents.env_kwargs(variant))
    model = agents.make_agent(variant, env, seed=5, quick=True, total_timesteps=300)
    model.learn(300)
    path = tmp_path / "agent.pt"
    agents.save_agent(model, path)
    loaded = agents.load_agent(path, variant)
    obs = np.random.default_rng(0).normal(size=(64, 8)).astype(np.float32)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    assert loaded.policy_kwargs["net_arch"] == agents.QUICK_NET_ARCH and loaded.num_timesteps == model.num_timesteps
    other = "continuous" if variant == "discrete" else "discrete"
    with pytest.raises(ValueError, match=f"agent.pt: a '{variant}' agent, expected '{other}'"):
        agents.load_agent(path, other)
    state = th.load(path, weights_only=True)
    th.save({**state, "net_arch": [32, 32]}, tmp_path / "arch.pt")
    with pytest.raises(ValueError, match="arch.pt: weights do not fit .* net_arch \\[32, 32\\]"):
        agents.load_agent(tmp_path / "arch.pt", variant)
    th.save({**state, "version": 99}, tmp_path / "version.pt")
    with pytest.raises(ValueError, match="version.pt: version 99, expected 1"):
        agents.load_agent(tmp_path / "version.pt", variant)
    (tmp_path / "torn.pt").write_bytes(path.read_bytes()[:100])
    with pytest.raises(ValueError, match="torn.pt: not a readable behaviour-agent file"):
        agents.load_agent(tmp_path / "torn.pt", variant)
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        agents.load_agent(tmp_path / "missing.pt", variant)


def test_shipped_agents_are_installed_for_their_seed_only(tmp_path, monkeypatch):
    """A generation without agents takes the shipped ones (and their training record) for the shipped seed;
    another seed, or quick mode, trains its own."""
    shipped = tmp_path / "shipped"
    names = []
    for quality in ("medium", "expert"):
        (shipped / f"lunarlander-discrete-{quality}.pt").parent.mkdir(parents=True, exist_ok=True)
        (shipped / f"lunarlander-discrete-{quality}.pt").write_bytes(quality.encode())
        names.append(f"lunarlander-discrete-{quality}.pt")
    (shipped / "lunarlander-discrete-training.json").write_text('{"seed": 0, "train_timesteps": 7}')
    monkeypatch.setattr(agents, "SHIPPED_AGENTS", shipped)
    assert not agents.install_shipped_agents("discrete", tmp_path / "other-seed", seed=1)
    assert not (tmp_path / "other-seed").exists()
    assert not agents.install_shipped_agents("continuous", tmp_path / "other-variant", seed=0)
    assert agents.install_shipped_agents("discrete", tmp_path / "out" / "agents", seed=0)
    for name in names:
        assert (tmp_path / "out" / "agents" / name).read_bytes() == (shipped / name).read_bytes()
    record = generate._training_record("discrete", tmp_path / "out", 0, False, 0, False, 10, None)
    assert record["train_timesteps"] == 7 and "shipped" in record["source"]


def test_ship_agents_copies_a_full_size_seed_0_generation_only(tmp_path, monkeypatch):
    from stable_baselines3.common.env_util import make_vec_env

    monkeypatch.setattr(agents, "SHIPPED_AGENTS", tmp_path / "shipped")
    env = make_vec_env(agents.ENV_ID, n_envs=1, seed=0, env_kwargs=agents.env_kwargs("continuous"))
    folder = tmp_path / "gen"
    for quality in ("medium", "expert"):
        agents.save_agent(
            agents.make_agent("continuous", env, 0, quick=True), agents.agent_path(folder, "continuous", quality)
        )
    agents.training_record_path(folder, "continuous").write_text('{"seed": 1}')
    with pytest.raises(ValueError, match="agents of seed 1; only seed 0 is shipped"):
        agents.ship_agents("continuous", folder)
    agents.training_record_path(folder, "continuous").write_text(json.dumps({"seed": 0, "medium": {}, "expert": {}}))
    with pytest.raises(ValueError, match="not a full-size agent"):
        agents.ship_agents("continuous", folder)
    assert not (tmp_path / "shipped").exists() or not any((tmp_path / "shipped").iterdir())
    for quality in ("medium", "expert"):
        agents.save_agent(agents.make_agent("continuous", env, 0), agents.agent_path(folder, "continuous", quality))
    written = agents.ship_agents("continuous", folder)
    assert sorted(p.name for p in written) == sorted(
        ["lunarlander-continuous-medium.pt", "lunarlander-continuous-expert.pt", "lunarlander-continuous-training.json"]
    )
    assert agents.install_shipped_agents("continuous", tmp_path / "again", seed=0)


@pytest.mark.parametrize("variant", ["discrete", "continuous"])
def test_the_shipped_agents_are_full_size_seed_0_agents_that_reached_their_thresholds(variant):
    """The package ships the agents of the published datasets: each loads as a full-size agent of its variant,
    saved at the step its training record gives, after the record's mean-10 reached the threshold."""
    record = json.loads(agents.training_record_path(agents.SHIPPED_AGENTS, variant).read_text())
    assert record["seed"] == agents.SHIPPED_SEED and not record["stopped_by_time_limit"]
    for quality in ("medium", "expert"):
        entry = record[quality]
        assert entry["reached"] and entry["mean_last_10"] >= agents.THRESHOLDS[quality]
        model = agents.load_agent(agents.agent_path(agents.SHIPPED_AGENTS, variant, quality), variant)
        assert model.policy_kwargs["net_arch"] == agents.NET_ARCH and model.num_timesteps == entry["timesteps"]
    assert record["medium"]["timesteps"] < record["expert"]["timesteps"]
