"""Names that changed in issue 10 keep working, with a DeprecationWarning, and mean what they meant."""

import numpy as np
import pytest
from stable_baselines3.common.logger import configure

from sb3_offline import TD4BC
from sb3_offline.common import rollout
from sb3_offline.datasets import cache, io, registry, space_json, validation
from tests._toy import random_discrete_data

TINY = dict(policy_kwargs=dict(net_arch=[8]), batch_size=16, seed=0)


def _model() -> TD4BC:
    model = TD4BC.load_dataset(random_discrete_data(n=64), **TINY)
    model.set_logger(configure(None, []))
    return model


def test_learn_offline_takes_total_timesteps_like_learn_and_total_steps_with_a_warning():
    new = _model().learn_offline(total_timesteps=5, log_interval=0)
    with pytest.warns(DeprecationWarning) as record:
        old = _model().learn_offline(total_steps=5, log_interval=0)
    messages = [str(w.message) for w in record if w.category is DeprecationWarning]
    assert messages == ["learn_offline(total_steps=...) is deprecated: the argument is total_timesteps, as in learn()"]
    assert new.num_timesteps == old.num_timesteps == 5
    for a, b in zip(new.policy.state_dict().values(), old.policy.state_dict().values(), strict=True):
        assert a.equal(b)  # the same five gradient steps
    assert _model().learn_offline(3, log_interval=0).num_timesteps == 3  # positional, as before
    with pytest.raises(TypeError) as both:
        _model().learn_offline(total_timesteps=1, total_steps=1)
    assert str(both.value) == "learn_offline() got both total_timesteps and its deprecated name total_steps"
    with pytest.raises(TypeError) as missing:
        _model().learn_offline()
    assert str(missing.value) == "learn_offline() missing 1 required argument: 'total_timesteps'"


@pytest.mark.parametrize(
    ("module", "name", "home"),
    [
        ("sb3_offline.datasets.core", "space_from_json", space_json),
        ("sb3_offline.datasets.core", "KNOWN_PREFIXES", validation),
        ("sb3_offline.datasets.core", "MAX_FREE_N_ACTIONS", validation),
        ("sb3_offline.datasets.core", "UNSEEN_ACTIONS_FACTOR", validation),
        ("sb3_offline.datasets.registry", "sha256_file", cache),
        ("sb3_offline.datasets.registry", "CACHE_ENV", cache),
        ("sb3_offline.datasets.collect", "NEXT_MASK_KEY", rollout),
    ],
)
def test_moved_names_resolve_in_their_new_module_with_a_warning(module, name, home):
    old = __import__(module, fromlist=[name])
    with pytest.warns(DeprecationWarning, match=f"{home.__name__}.{name}"):
        assert getattr(old, name) is getattr(home, name)
    with pytest.raises(AttributeError, match="no_such_name"):
        _ = registry.no_such_name


def test_io_atomic_path_still_writes_atomically_with_a_warning(tmp_path):
    target = tmp_path / "data.npz"
    with pytest.warns(DeprecationWarning, match="dataset_write"), io.atomic_path(target) as tmp:
        assert isinstance(tmp, str) and not target.exists()
        with open(tmp, "wb") as f:
            f.write(b"payload")
    assert target.read_bytes() == b"payload"


def test_hvac_heatmaps_old_path_warns_and_gives_the_bridge_function():
    import hvac_gym
    from hvac_gym.offline import plots

    with pytest.warns(DeprecationWarning, match=r"moved to hvac_gym\.offline\.plots\.plot_action_heatmaps"):
        from hvac_gym.evaluation import plot_action_heatmaps
    assert plot_action_heatmaps is plots.plot_action_heatmaps is hvac_gym.plot_action_heatmaps


def test_count_panels_reject_counts_of_the_wrong_shape():
    from sb3_offline.datasets.plots import plot_count_panels

    with pytest.raises(ValueError, match=r"panel 'winter': counts must have shape \(2, 3\).*got \(3, 2\)"):
        plot_count_panels({"winter": np.zeros((3, 2))}, ["a", "b"], np.arange(1, 4))
