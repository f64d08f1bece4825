"""K runs as chunks of :class:`~sb3_offline.multi.learner.BatchedLearner`, sized to a CPU's cache."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch as th

from sb3_offline.common.offline_algorithm import OfflineAlgorithm
from sb3_offline.multi.batched import StackedMLP
from sb3_offline.multi.learner import BatchedLearner
from sb3_offline.multi.shared import check_shared, heads, transition_table

#: bytes of one stacked activation tensor (stacked networks x batch x widest layer, float32) that a CPU chunk
#: may fill: about half of one core's L2 cache (2 MiB per core on the project's CI machine), leaving room for
#: the layer's weights and gradient. The largest stack is the critics': n_critics networks per run. On the
#: 2-core CI machine (256-256 nets, batch 256, twin critics: 2 runs per chunk) TD3-BC at K = 10 ran about
#: 1.15x faster with 2 runs per chunk than with 4 (whose 2 MiB critic activations fill the L2 cache), TD4-BC
#: about as fast; a single 10- or 20-run graph spills to the L3 cache / memory and was slower still.
CPU_CHUNK_BYTES = 1 << 20


def default_chunk_size(models: Sequence[OfflineAlgorithm]) -> int:
    """Runs per stacked graph: all of them on accelerators (where one graph amortises the launches); on a
    CPU as many as keep the critics' stacked activation tensor (runs x n_critics, batch, widest layer) within
    :data:`CPU_CHUNK_BYTES`."""
    first = models[0]
    if first.device.type != "cpu":
        return len(models)
    actor, _, critics, _ = heads(first)
    widest = max(layer.out_features for net in (actor, *critics) for layer in StackedMLP.linear_layers(net))
    return max(1, CPU_CHUNK_BYTES // (len(critics) * int(first.batch_size) * widest * 4))


class LearnerGroup:
    """K runs as consecutive chunks, each a :class:`BatchedLearner`, stepped one after the other. Every run
    draws from its own generator, so the chunking changes nothing in the results (only the speed).

    :param models: the K models (see :class:`BatchedLearner`)
    :param generators: one per model
    :param chunk_size: most runs per chunk (chunks are made as equal as possible)
    :param kwargs: passed to every :class:`BatchedLearner`
    """

    def __init__(
        self,
        models: Sequence[OfflineAlgorithm],
        generators: Sequence[th.Generator],
        chunk_size: int,
        **kwargs: Any,
    ) -> None:
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
        k = len(models)
        n_chunks = -(-k // int(chunk_size))
        sizes = [k // n_chunks + (1 if i < k % n_chunks else 0) for i in range(n_chunks)]
        self.offsets = [sum(sizes[:i]) for i in range(n_chunks)]
        check_shared(models)
        table = transition_table(models[0])  # one copy of the data for all chunks
        self.learners = [
            BatchedLearner(models[o : o + s], generators[o : o + s], table=table, **kwargs)
            for o, s in zip(self.offsets, sizes)
        ]
        self.models = list(models)
        self.device = self.learners[0].device

    @property
    def sizes(self) -> list[int]:
        return [len(learner.models) for learner in self.learners]

    @property
    def active(self) -> list[int]:
        return [o + k for o, learner in zip(self.offsets, self.learners) for k in learner.active]

    @property
    def n_active(self) -> int:
        return sum(learner.n_active for learner in self.learners)

    @property
    def has_stats(self) -> bool:
        """Whether statistics were accumulated since the last :meth:`pop_stats`."""
        return any(learner._stat_counts["critic"] for learner in self.learners)

    def _local(self, runs: Sequence[int]) -> list[list[int]]:
        return [[r - o for r in runs if o <= r < o + len(lr.models)] for o, lr in zip(self.offsets, self.learners)]

    def train_step(self, progress_remaining: float = 1.0) -> None:
        for learner in self.learners:
            if learner.n_active:
                learner.train_step(progress_remaining)

    def pop_stats(self) -> dict[int, dict[str, float]]:
        return {o + k: v for o, lr in zip(self.offsets, self.learners) for k, v in lr.pop_stats().items()}

    def write_back(self, runs: Sequence[int] | None = None, num_timesteps: int | None = None) -> None:
        runs = self.active if runs is None else list(runs)
        for learner, local in zip(self.learners, self._local(runs)):
            if local:
                learner.write_back(local, num_timesteps=num_timesteps)

    def drop(self, runs: Sequence[int]) -> None:
        for learner, local in zip(self.learners, self._local(runs)):
            if local:
                learner.drop(local)

    def actor_outputs(self, obs: th.Tensor) -> th.Tensor:
        """As :meth:`BatchedLearner.actor_outputs`, ``obs`` (K_active, N, obs_dim) in :attr:`active` order."""
        parts = obs.split([learner.n_active for learner in self.learners])
        return th.cat([lr.actor_outputs(x) for lr, x in zip(self.learners, parts) if lr.n_active])

    def state_dict(self) -> dict[str, Any]:
        return {"sizes": self.sizes, "chunks": [learner.state_dict() for learner in self.learners]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if list(state["sizes"]) != self.sizes:
            raise ValueError(f"checkpoint chunks {state['sizes']} differ from this batch's {self.sizes} (chunk_size)")
        for learner, chunk in zip(self.learners, state["chunks"]):
            learner.load_state_dict(chunk)
