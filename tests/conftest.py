import os

import torch
from hypothesis import settings

# Property tests draw the same examples on every run (reproducible CI); search afresh with
# `HYPOTHESIS_PROFILE=explore bash scripts/test.sh`.
settings.register_profile("deterministic", derandomize=True, deadline=None)
settings.register_profile("explore", derandomize=False, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))

# Two pytest-xdist workers share CI's two cores: one intra-op thread each avoids oversubscription.
torch.set_num_threads(1)
os.environ.setdefault("MPLBACKEND", "Agg")
