"""Names that changed: one step-count name, and the removed shims are gone."""

import numpy as np
import pytest
from stable_baselines3.common.logger import configure

from sb3_offline import TD4BC
from tests._toy import random_discrete_data

TINY = dict(policy_kwargs=dict(net_arch=[8]), batch_size=16, seed=0)


def _model() -> TD4BC:
    model = TD4BC.load_dataset(random_discrete_data(n=64), **TINY)
    model.set_logger(configure(None, []))
    return model


def test_learn_offline_takes_total_timesteps_like_learn():
    """One step-count name, SB3's: positional or ``total_timesteps=``; the pre-0.1 ``total_steps=`` is gone."""
    by_name = _model().learn_offline(total_timesteps=5, log_interval=0)
    positional = _model().learn_offline(5, log_interval=0)
    assert by_name.num_timesteps == positional.num_timesteps == 5
    for a, b in zip(by_name.policy.state_dict().values(), positional.policy.state_dict().values(), strict=True):
        assert a.equal(b)  # the same five gradient steps
    with pytest.raises(TypeError, match="total_steps"):
        _model().learn_offline(total_steps=5)


def test_removed_shims_are_gone():
    """The library's and the simulator's moved-name shims were removed (issue 27): the old paths fail loudly."""
    import importlib

    import hvac_gym.evaluation

    for old in ("sb3_offline.datasets.lunarlander", "hvac_gym.datasets", "sb3_offline.common.deprecation"):
        with pytest.raises(ModuleNotFoundError):
            importlib.import_module(old)
    with pytest.raises(AttributeError):
        _ = hvac_gym.evaluation.plot_action_heatmaps


def test_count_panels_reject_counts_of_the_wrong_shape():
    from sb3_offline.datasets.plots import plot_count_panels

    with pytest.raises(ValueError, match=r"panel 'winter': counts must have shape \(2, 3\).*got \(3, 2\)"):
        plot_count_panels({"winter": np.zeros((3, 2))}, ["a", "b"], np.arange(1, 4))
