"""FQE's ranking against its number of fitting steps: 8 of the OPE benchmark's medium policies (alpha 0.5 and 10,
seed 0, all four milestones), their critics refitted with 10,000 and 40,000 steps on the same held-out episodes.

    python -m benchmarks.ope.fqe_steps    # needs the benchmark's rows and its training checkpoints (~/.cache)

Writes ``benchmarks/results/ope/lunarlander/fqe_steps.json``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch as th
from scipy import stats

from benchmarks.ope.lunarlander import RESULTS
from sb3_offline import TD4BC, ope, train_many
from sb3_offline.datasets import as_dataset

DATASET = "lunarlander-discrete-medium-thesis-v0"
WORK = Path.home() / ".cache" / "sb3_offline" / "ope" / DATASET
PICKS = [(alpha, 0, steps) for alpha in (0.5, 10.0) for steps in (2000, 5000, 10000, 20000)]
FQE_STEPS = (10_000, 40_000)


def main() -> None:
    th.set_num_threads(1)
    rows = [json.loads(line) for line in (RESULTS / "policies.jsonl").read_text().splitlines() if line.strip()]
    by_label = {(r["alpha"], r["seed"], r["steps"]): r for r in rows if r["dataset"] == DATASET}
    train, held, _ = ope.episode_split(as_dataset(DATASET), 0.2, seed=0)
    models = []
    for alpha, seed, steps in PICKS:  # the benchmark's batch of seeds 0-1-2, resumed at its milestone (0 new steps)
        ckpt = WORK / f"alpha-{alpha:g}" / f"batch_{steps}_steps.pt"
        result = train_many(TD4BC, train, [0, 1, 2], steps, alpha=alpha, resume_from=ckpt, log_interval=0)
        models.append(result.models[seed])
    truth = np.array([by_label[p]["truth"]["return"] for p in PICKS])
    out: dict = {"picks": PICKS, "truth": truth.tolist()}
    for n_steps in FQE_STEPS:
        t0 = time.time()
        fits = ope.evaluate_many(models, held, n_steps=n_steps, n_ensemble=1, val_fraction=None, seed=0)
        values = np.array([r.value for r in fits])
        rho = float(stats.spearmanr(values, truth).statistic)
        out[str(n_steps)] = {"values": values.tolist(), "spearman": rho, "seconds": time.time() - t0}
        print(n_steps, out[str(n_steps)], flush=True)
    (RESULTS / "fqe_steps.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
