"""The protocols of the thesis runner: ``thesis`` (chapter 6 as published), ``converged`` (LunarLander at 1/10 of
the thesis's steps, where its scores have levelled), ``quick`` (a smoke-sized run of minutes per table) and
``smoke`` (CI).

A protocol fixes everything that changes the cost of a run (gradient steps, evaluation frequency and size,
checkpoint frequency, network size, the size of the data) and nothing that changes the experiment's
design: every protocol runs the same tables, grids and seeds (``smoke`` keeps two seeds), except that
``converged`` runs only the learning rate 3e-4 of Tables 6.1-6.2 (the slower rates need the thesis's 10^6 steps).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class FinetuneConfig:
    """One online fine-tuning variant of Tables 6.5 / 6.7.

    :param method: ``"FTC"`` (conservative, BC kept: ``conservative=True``) or ``"FT"`` (naive, no BC)
    :param eps_start: epsilon at the start of the year, decayed linearly to 0.02 (thesis §6.2.1)
    """

    method: str
    eps_start: float

    @property
    def conservative(self) -> bool:
        return self.method == "FTC"

    @property
    def label(self) -> str:
        return f"TD4-BC-{self.method} eps-start={self.eps_start:g}"


#: the four fine-tuning rows of Tables 6.5 / 6.7 (FTC and FT, each with eps-start 0.2 and 0.02)
ALL_FINETUNES = (
    FinetuneConfig("FTC", 0.2),
    FinetuneConfig("FTC", 0.02),
    FinetuneConfig("FT", 0.2),
    FinetuneConfig("FT", 0.02),
)
#: the two the issue names (naive with the larger, conservative with the smaller exploration)
MAIN_FINETUNES = (FinetuneConfig("FT", 0.2), FinetuneConfig("FTC", 0.02))


@dataclass(frozen=True)
class Protocol:
    """Sizes of one protocol.

    :param name: ``thesis``, ``converged``, ``quick`` or ``smoke``
    :param seeds: training seeds of every cell (thesis: 5)
    :param lunar_steps: gradient steps of one LunarLander run (thesis §6.1.1: 10^6)
    :param eval_freq: gradient steps between two evaluations (thesis: 5,000)
    :param n_eval_episodes: episodes per evaluation (thesis: 10)
    :param final_evals: the score of a run is the mean D4RL score of its last ``final_evals`` evaluations
        (thesis Tables 6.1-6.3: 10)
    :param checkpoint_freq: gradient steps between two checkpoints of a running model (resume points)
    :param lunar_quick_data: use the registry's small ``quick`` LunarLander datasets (2,000 transitions)
    :param hvac_steps: offline gradient steps at which TD4-BC is evaluated on 2017 (Tables 6.4 / 6.6);
        one run per seed is trained to the largest and evaluated at each
    :param finetune_base: the offline snapshot that Tables 6.5 / 6.7 fine-tune (thesis: the best of
        Table 6.4, 50k steps)
    :param finetunes: fine-tuning variants run for Tables 6.5 / 6.7
    :param td4_online: run the "TD4 online" row of Table 6.7
    :param fqi_baseline_seeds: seeds of the FQI baseline (it keeps learning through 2017, ~10 min a run)
    :param hvac_dataset_kwargs: env keyword arguments of the 2016 datasets (``end_date`` shrinks them)
    :param hvac_eval_kwargs: env keyword arguments of the 2017 test runs (``start_date`` etc.)
    :param hvac_eval_episodes: cap on test episodes (``None``: every opening day of 2017)
    :param net_arch: hidden layers of actor and critics (thesis: 256-256)
    :param batch_size: mini-batch size (thesis: 256)
    :param log_freq: gradient steps between two records of the training statistics (E_pi Q, critic loss)
    :param eval_max_episode_steps: cap on the length of a LunarLander evaluation episode (``None``: the
        env's own 1,000-step limit)
    :param lunar_learning_rates: the learning rates of Tables 6.1-6.2 this protocol runs (``None``: all three)
    """

    name: str
    seeds: tuple[int, ...]
    lunar_steps: int
    eval_freq: int
    n_eval_episodes: int
    final_evals: int
    checkpoint_freq: int
    lunar_quick_data: bool
    hvac_steps: tuple[int, ...]
    finetune_base: int
    finetunes: tuple[FinetuneConfig, ...]
    td4_online: bool
    fqi_baseline_seeds: tuple[int, ...]
    hvac_dataset_kwargs: dict[str, Any] = field(default_factory=dict)
    hvac_eval_kwargs: dict[str, Any] = field(default_factory=dict)
    hvac_eval_episodes: int | None = None
    net_arch: tuple[int, ...] = (256, 256)
    batch_size: int = 256
    log_freq: int = 1000
    eval_max_episode_steps: int | None = None
    lunar_learning_rates: tuple[float, ...] | None = None

    @property
    def policy_kwargs(self) -> dict[str, Any]:
        return {"net_arch": list(self.net_arch)}

    def describe(self) -> str:
        """One line for logs and reports."""
        hvac = "/".join(f"{s / 1000:g}k" if s >= 1000 else str(s) for s in self.hvac_steps)
        return (
            f"protocol {self.name}: seeds {list(self.seeds)}; LunarLander {self.lunar_steps} gradient steps, "
            f"evaluation every {self.eval_freq} steps ({self.n_eval_episodes} episodes), score = mean of the "
            f"last {self.final_evals}; HVAC TD4-BC at {hvac} steps, fine-tuning from {self.finetune_base}; "
            f"nets {'-'.join(map(str, self.net_arch))}, batch {self.batch_size}"
        )


THESIS = Protocol(
    name="thesis",
    seeds=(0, 1, 2, 3, 4),
    lunar_steps=1_000_000,  # §6.1.1 "trained for 1 million steps"
    eval_freq=5_000,  # §6.1.1 "evaluated every 5000 steps"
    n_eval_episodes=10,  # §6.1.1 "ten episodes"
    final_evals=10,  # Tables 6.1-6.3 "final 10 evaluations"
    # a 5-seed train_many batch runs ~24 steps/s per core (run log of 2026-12-15): 20k steps ~ 14 min, the most a
    # kill loses (a 17 MB checkpoint each time; only the newest is kept)
    checkpoint_freq=20_000,
    lunar_quick_data=False,
    hvac_steps=(10_000, 25_000, 50_000, 75_000, 150_000),  # Tables 6.4 / 6.6
    finetune_base=50_000,  # §6.2.1: the best agent of Table 6.4 is fine-tuned
    finetunes=ALL_FINETUNES,
    td4_online=True,
    fqi_baseline_seeds=(0, 1, 2, 3, 4),
)

# 1/10 of the thesis's LunarLander steps, evaluated as the thesis does (every 5,000 steps, 10 episodes, the score the
# mean of the last 10 evaluations, i.e. steps 55k-100k); HVAC exactly as the thesis protocol. Only lr 3e-4: at 3e-5
# and 3e-6 the networks move 10x / 100x slower, so 100k steps would not show their converged score.
CONVERGED = dataclasses.replace(
    THESIS,
    name="converged",
    lunar_steps=100_000,
    checkpoint_freq=10_000,  # a 5-seed batch passes 10k steps in ~2 min per core: the most a kill loses
    lunar_learning_rates=(3e-4,),
)

# Sized for ~3 h of the idle 2-core CPU with three runner processes (benchmarks/thesis/README.md has the sum):
# measured per core 170 gradient steps/s (LunarLander, 256-256, batch 256; 120 per run in the runner's 5-seed
# batches with one process per core, benchmarks/thesis/plan.py), 131 steps/s (HVAC, with masks),
# ~4,000 LunarLander env steps/s in evaluation, 4.6 s per greedy HVAC year, ~150 s per fine-tuning year.
QUICK = Protocol(
    name="quick",
    seeds=(0, 1, 2, 3, 4),
    lunar_steps=5_000,  # 1/200 of the thesis's
    eval_freq=500,  # 10 evaluations ...
    n_eval_episodes=5,
    final_evals=5,  # ... the second half of training scored (the thesis: its last 5 %)
    checkpoint_freq=1_000,
    lunar_quick_data=False,
    hvac_steps=(1_000, 2_500, 5_000, 7_500, 15_000),  # the thesis's milestones / 10
    finetune_base=5_000,
    finetunes=MAIN_FINETUNES,
    td4_online=True,
    fqi_baseline_seeds=(0,),
)

SMOKE = Protocol(
    name="smoke",
    seeds=(0, 1),
    lunar_steps=200,
    eval_freq=50,
    n_eval_episodes=1,
    final_evals=10,
    checkpoint_freq=100,
    lunar_quick_data=True,  # the registry's quick datasets: 2,000 transitions, seconds to generate
    hvac_steps=(20, 40, 60, 80, 120),
    finetune_base=60,
    finetunes=MAIN_FINETUNES,
    td4_online=True,
    fqi_baseline_seeds=(0,),
    hvac_dataset_kwargs={"end_date": "2016-01-15"},
    hvac_eval_kwargs={"start_date": "2017-06-29"},  # straddles 1 July, so the 6-month mean exists
    hvac_eval_episodes=3,
    net_arch=(32, 32),
    batch_size=64,
    log_freq=50,
    eval_max_episode_steps=100,  # an untrained lander hovers for the full 1,000 steps: CI has no time for that
)

PROTOCOLS = {p.name: p for p in (THESIS, CONVERGED, QUICK, SMOKE)}


def get_protocol(name: str) -> Protocol:
    """The protocol called ``name`` (a clear error otherwise)."""
    try:
        return PROTOCOLS[name]
    except KeyError:
        raise ValueError(f"unknown protocol {name!r}: expected one of {sorted(PROTOCOLS)}") from None
