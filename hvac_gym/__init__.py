"""hvac_gym: the HVACSupermarket-v0 simulator of the thesis's section 5.2, its baselines and datasets.

``import hvac_gym`` registers ``HVACSupermarket-v0``::

    import gymnasium as gym
    import hvac_gym

    env = gym.make("HVACSupermarket-v0", zone="E", year=2017)
"""

from gymnasium.envs.registration import register, registry

from .env import ACTION_NAMES, N_ACTIONS, OBSERVATION_NAMES, HVACSupermarketEnv, action_mask
from .params import AHUParams, BuildingParams, RewardParams, SimParams

ENV_ID = "HVACSupermarket-v0"
#: version of the simulator's numbers (physics, parameters, weather, prices, reward): bumped with every change
#: that changes a return, so that rows and datasets say which simulator made them. 5 is the RC model
#: recalibrated to EnergyPlus, released with the HVAC dataset cache v5 (hvac_gym.offline.datasets.DATASET_VERSION).
#: 6: the Sales air-mass coupling of EnergyPlus (TARP convection), the IDF's radiant shares of the gains and the
#: window film, the slab without its film, infiltration on its schedule, the cases' credit under the benchmark's
#: operation (reward fidelity, docs/hvac_validation.md); dataset cache v6.
SIMULATOR_VERSION = 6

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="hvac_gym.env:HVACSupermarketEnv")
if "HVACSupermarketEplus-v0" not in registry:  # EnergyPlus backend (docs/energyplus.md), imported on make
    register(id="HVACSupermarketEplus-v0", entry_point="hvac_gym.energyplus.env:HVACSupermarketEplusEnv")


def __getattr__(name):
    # heavy optional parts (scikit-learn, SB3) are imported lazily
    if name in ("PIConstController", "FQIController"):
        from . import controllers

        return getattr(controllers, name)
    if name == "generate_dataset":
        from .offline.datasets import generate_dataset

        return generate_dataset
    if name == "plot_action_heatmaps":
        from .offline.plots import plot_action_heatmaps

        return plot_action_heatmaps
    if name in ("evaluate_year", "YearResult"):
        from . import evaluation

        return getattr(evaluation, name)
    raise AttributeError(f"module 'hvac_gym' has no attribute {name!r}")


__all__ = [
    "ACTION_NAMES",
    "ENV_ID",
    "SIMULATOR_VERSION",
    "N_ACTIONS",
    "OBSERVATION_NAMES",
    "AHUParams",
    "BuildingParams",
    "FQIController",
    "HVACSupermarketEnv",
    "PIConstController",
    "RewardParams",
    "SimParams",
    "YearResult",
    "action_mask",
    "evaluate_year",
    "generate_dataset",
    "plot_action_heatmaps",
]
