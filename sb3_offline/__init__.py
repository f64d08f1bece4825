"""sb3-offline: offline reinforcement learning for Stable-Baselines3.

``TD3BC`` (continuous actions) and ``TD4BC`` (discrete actions) are SB3 off-policy algorithms that
train on a frozen dataset (``load_dataset`` + ``learn_offline``), fine-tune online (``finetune``) and
save, load and predict like any SB3 model.
"""

from sb3_offline.datasets import DatasetError, OfflineDataset, as_dataset
from sb3_offline.multi import train_many
from sb3_offline.td3bc import TD3BC
from sb3_offline.td4bc import TD4BC

__version__ = "0.1.0"

__all__ = ["TD3BC", "TD4BC", "train_many", "OfflineDataset", "DatasetError", "as_dataset", "__version__"]
