"""Moved to :mod:`hvac_gym.offline.datasets` (the bridge to ``sb3_offline``); this name stays importable.

``import hvac_gym.datasets`` gives the very module :mod:`hvac_gym.offline.datasets` (one module object, so
attributes set on either name are seen by both).
"""

import sys

from hvac_gym.offline import datasets as _datasets

sys.modules[__name__] = _datasets
