from sb3_offline.td4bc.policies import MlpPolicy
from sb3_offline.td4bc.td4bc import TD4BC

__all__ = ["TD4BC", "MlpPolicy"]
