"""The tables of the thesis's chapter 6: which runs each one needs and the numbers the thesis printed.

Every run has a ``run_id`` that names what was trained and on what, but not which table asked for it:
Table 6.2's p-freq=2 rows are Table 6.1's alpha=5 rows and Table 6.3's TD4-BC column is Table 6.2's
p-freq=3, lr=3e-4 row (the thesis prints identical numbers for them), so such runs are run once and
shared. Thesis numbers are ``(mean, std)`` typed in from the tables named in the comments.
"""

from __future__ import annotations

import fnmatch
from collections.abc import Sequence
from dataclasses import dataclass

QUALITIES = ("random", "medium", "expert")
ZONES = ("E", "B")
LEARNING_RATES = (3e-4, 3e-5, 3e-6)  # Table 6.1 grid
ALPHAS = (2.5, 5.0, 7.5)  # Table 6.1 grid
POLICY_DELAYS = (2, 3)  # Table 6.2 grid ("p-freq")

# Hyperparameters the thesis settled on (Tables 6.1-6.2) and used for every HVAC run (§6.2).
TD4BC_BEST = {"alpha": 5.0, "learning_rate": 3e-4, "policy_delay": 3}
# TD3-BC with the reference hyperparameters of Fujimoto & Gu (§6.1.1).
TD3BC_REFERENCE = {"alpha": 2.5, "learning_rate": 3e-4, "policy_delay": 2}
HVAC_YEAR_TRAIN, HVAC_YEAR_TEST = 2016, 2017


@dataclass(frozen=True)
class LunarRun:
    """One LunarLander training configuration (trained once per seed).

    :param algo: ``"TD4BC"`` (discrete LunarLander) or ``"TD3BC"`` (LunarLanderContinuous)
    :param quality: ``random`` / ``medium`` / ``expert``
    """

    algo: str
    quality: str
    alpha: float
    learning_rate: float
    policy_delay: int

    @property
    def variant(self) -> str:
        return "discrete" if self.algo == "TD4BC" else "continuous"

    @property
    def run_id(self) -> str:
        hp = f"alpha={self.alpha:g}|lr={self.learning_rate:g}|pd={self.policy_delay}"
        return f"{self.algo}|lunarlander-{self.variant}-{self.quality}|{hp}"

    @property
    def hyperparams(self) -> dict:
        return {"alpha": self.alpha, "learning_rate": self.learning_rate, "policy_delay": self.policy_delay}


def _lr(lr: float) -> str:
    return f"lr={lr:.0e}".replace("e-0", "e-")


def lunar_layout(table: str) -> list[tuple[str, dict[str, LunarRun]]]:
    """Rows of a LunarLander table: ``(row label, {quality: run})``."""
    rows: list[tuple[str, dict[str, LunarRun]]] = []
    if table == "6.1":  # TD3-BC paper defaults otherwise, i.e. policy_delay 2
        for alpha in ALPHAS:
            for lr in LEARNING_RATES:
                rows.append((f"alpha={alpha:g} {_lr(lr)}", {q: LunarRun("TD4BC", q, alpha, lr, 2) for q in QUALITIES}))
    elif table == "6.2":  # alpha = 5
        for pd in sorted(POLICY_DELAYS, reverse=True):  # the thesis lists p-freq=3 first
            for lr in LEARNING_RATES:
                rows.append((f"p-freq={pd} {_lr(lr)}", {q: LunarRun("TD4BC", q, 5.0, lr, pd) for q in QUALITIES}))
    elif table == "6.3":
        td3 = TD3BC_REFERENCE
        td4 = TD4BC_BEST
        rows.append(("TD3-BC", {q: LunarRun("TD3BC", q, td3["alpha"], td3["learning_rate"], 2) for q in QUALITIES}))
        rows.append(("TD4-BC", {q: LunarRun("TD4BC", q, td4["alpha"], td4["learning_rate"], 3) for q in QUALITIES}))
    else:
        raise ValueError(f"{table!r} is not a LunarLander table (6.1, 6.2, 6.3)")
    return rows


def lunar_runs(table: str, learning_rates: Sequence[float] | None = None) -> list[LunarRun]:
    """Every distinct run of a LunarLander table (those with a learning rate in ``learning_rates``, when given:
    a protocol's :attr:`~benchmarks.thesis.protocols.Protocol.lunar_learning_rates`)."""
    runs = [run for _, by_quality in lunar_layout(table) for run in by_quality.values()]
    return [
        r for r in runs if learning_rates is None or any(abs(r.learning_rate - lr) < 1e-12 for lr in learning_rates)
    ]


# ---------------------------------------------------------------- thesis numbers, LunarLander (D4RL score)
def _q(expert, medium, random, total):
    return {"expert": expert, "medium": medium, "random": random, "total": total}


THESIS_LUNAR = {
    # Table 6.1: TD4-BC, final-10 D4RL score, mean +- std over 5 seeds
    "6.1": {
        "alpha=2.5 lr=3e-4": _q((99.08, 4.38), (73.55, 3.07), (21.88, 7.28), (194.51, 14.73)),
        "alpha=2.5 lr=3e-5": _q((99.31, 2.47), (76.42, 3.46), (10.09, 9.6), (185.82, 15.53)),
        "alpha=2.5 lr=3e-6": _q((101.21, 3.36), (80.32, 4.96), (23.92, 1.66), (205.45, 9.98)),
        "alpha=5 lr=3e-4": _q((101.51, 2.71), (75.36, 3.91), (29.38, 2.79), (206.25, 9.41)),
        "alpha=5 lr=3e-5": _q((101.46, 1.97), (72.64, 5.41), (23.85, 8.95), (197.95, 16.33)),
        "alpha=5 lr=3e-6": _q((102.55, 2.52), (80.82, 5.97), (7.36, 6.95), (190.73, 15.44)),
        "alpha=7.5 lr=3e-4": _q((103.82, 4.58), (66.59, 2.27), (35.58, 3.69), (205.79, 10.54)),
        "alpha=7.5 lr=3e-5": _q((99.01, 9.97), (63.26, 3.53), (36.66, 2.66), (198.93, 16.16)),
        "alpha=7.5 lr=3e-6": _q((102.02, 2.22), (81.52, 4.58), (-1.41, 5.59), (182.13, 12.39)),
    },
    # Table 6.2: TD4-BC alpha = 5 (its p-freq=2 rows repeat Table 6.1's alpha = 5 rows)
    "6.2": {
        "p-freq=3 lr=3e-4": _q((102.26, 2.96), (76.82, 3.00), (34.72, 1.33), (213.80, 7.29)),
        "p-freq=3 lr=3e-5": _q((103.20, 2.35), (75.57, 5.30), (36.73, 7.68), (215.50, 15.33)),
        "p-freq=3 lr=3e-6": _q((101.80, 2.11), (86.03, 6.07), (15.29, 7.36), (203.12, 15.54)),
        "p-freq=2 lr=3e-4": _q((101.51, 2.71), (75.36, 3.91), (29.38, 2.79), (206.25, 9.41)),
        "p-freq=2 lr=3e-5": _q((101.46, 1.97), (72.64, 5.41), (23.85, 8.95), (197.95, 16.33)),
        "p-freq=2 lr=3e-6": _q((102.55, 2.59), (80.82, 5.97), (7.36, 6.95), (190.73, 15.44)),
    },
    # Table 6.3: TD3-BC (LunarLanderContinuous, alpha 2.5) vs TD4-BC (alpha 5, lr 3e-4, p-freq 3)
    "6.3": {
        "TD3-BC": _q((102.36, 0.25), (87.13, 2.63), (26.48, 2.62), (215.97, 5.5)),
        "TD4-BC": _q((102.26, 2.96), (76.82, 3.00), (34.72, 1.33), (213.80, 7.29)),
    },
}

# Behaviour D4RL scores of the thesis's medium datasets (Table 5.4 continuous, 5.5 discrete; random 0, expert 100)
THESIS_BEHAVIOUR_MEDIUM = {"continuous": 70.83, "discrete": 72.20}


# ---------------------------------------------------------------- HVAC
HVAC_TABLES = {
    # table: (dataset controller, what the rows are)
    "6.4": ("fqi", "offline"),
    "6.5": ("fqi", "finetune"),
    "6.6": ("pi-const", "offline"),
    "6.7": ("pi-const", "finetune"),
}
BASELINE_LABEL = {"fqi": "FQI-baseline", "pi-const": "PI-CONST-baseline"}
HVAC_COLUMNS = ("E 12m", "E 6m", "B 12m", "B 6m")


def hvac_dataset_name(zone: str, data: str) -> str:
    return f"hvac-{zone}-{data}-{HVAC_YEAR_TRAIN}"


def selected(run_id: str, only: Sequence[str] | None) -> bool:
    """Whether ``run_id`` matches one of the shell patterns ``only`` (``None`` or empty: every run), e.g.
    ``"TD4BC*"`` or ``"*|lunarlander-discrete-medium|*"``; the runner's ``--only``."""
    return not only or any(fnmatch.fnmatchcase(run_id, pattern) for pattern in only)


def baseline_run_id(data: str, zone: str) -> str:
    """The behaviour policy acting through 2017 (FQI keeps learning, as in the thesis)."""
    return f"baseline|{data}|zone={zone}"


def offline_run_id(data: str, zone: str, steps: int) -> str:
    return f"TD4BC|{hvac_dataset_name(zone, data)}|steps={steps}"


def finetune_run_id(data: str, zone: str, base: int, method: str, eps_start: float) -> str:
    return f"TD4BC-{method}|{hvac_dataset_name(zone, data)}|base={base}|eps={eps_start:g}"


def online_run_id(zone: str) -> str:
    """ "TD4 online" (Table 6.7): the unregularised discrete TD3 trained through 2017 from scratch."""
    return f"TD4-online|zone={zone}|eps=1"


def _z(e12, e6, b12, b6):
    return {"E 12m": e12, "E 6m": e6, "B 12m": b12, "B 6m": b6}


# Row labels: the baseline label, "tr-steps=<k>" (thesis step counts), "TD4-BC", "<FT label>", "TD4 Online".
THESIS_HVAC = {
    # Table 6.4: TD4-BC on FQI data, mean return over 2017 (12m) and its last six months (6m)
    "6.4": {
        "FQI-baseline": _z((-317.26, 2.91), (-201.41, 1.63), (-104.95, 0.37), (-117.98, 0.43)),
        "tr-steps=10k": _z((-319.08, 0.99), (-197.77, 1.40), (-110.91, 1.36), (-117.71, 1.88)),
        "tr-steps=25k": _z((-318.14, 0.76), (-196.11, 0.91), (-108.01, 0.42), (-115.94, 0.69)),
        "tr-steps=50k": _z((-317.98, 0.92), (-196.08, 1.10), (-107.99, 0.76), (-116.28, 1.03)),
        "tr-steps=75k": _z((-318.86, 1.89), (-197.24, 2.88), (-106.71, 0.55), (-114.58, 0.78)),
        "tr-steps=150k": _z((-320.52, 4.31), (-196.40, 2.21), (-108.09, 1.08), (-116.04, 1.18)),
    },
    # Table 6.5: fine-tuning TD4-BC (50k steps) on FQI data
    "6.5": {
        "FQI-baseline": _z((-317.26, 2.91), (-201.41, 1.63), (-104.95, 0.37), (-117.98, 0.43)),
        "TD4-BC": _z((-317.98, 0.92), (-196.08, 1.10), (-107.99, 0.76), (-116.28, 1.03)),
        "TD4-BC-FTC eps-start=0.2": _z((-320.90, 2.13), (-201.89, 3.84), (-107.48, 0.36), (-115.35, 0.65)),
        "TD4-BC-FTC eps-start=0.02": _z((-324.14, 1.35), (-208.22, 1.88), (-107.61, 0.40), (-115.82, 0.54)),
        "TD4-BC-FT eps-start=0.2": _z((-319.36, 1.79), (-197.60, 2.64), (-108.72, 0.90), (-116.86, 1.21)),
        "TD4-BC-FT eps-start=0.02": _z((-319.60, 0.95), (-198.94, 1.69), (-108.98, 1.49), (-117.85, 1.94)),
    },
    # Table 6.6: TD4-BC on PI-CONST data
    "6.6": {
        "PI-CONST-baseline": _z((-328.63, 0.42), (-200.05, 0.089), (-118.44, 0.18), (-133.37, 0.40)),
        "tr-steps=10k": _z((-409.01, 99.82), (-336.80, 177.66), (-162.71, 40.28), (-207.15, 76.10)),
        "tr-steps=25k": _z((-363.48, 18.21), (-254.18, 26.32), (-163.83, 40.68), (-209.64, 74.28)),
        "tr-steps=50k": _z((-379.88, 22.16), (-275.25, 43.04), (-171.58, 41.17), (-226.23, 76.23)),
        "tr-steps=75k": _z((-363.87, 23.93), (-250.97, 31.08), (-159.64, 37.01), (-203.25, 68.00)),
        "tr-steps=150k": _z((-365.63, 16.25), (-247.21, 24.04), (-161.18, 32.36), (-205.61, 59.72)),
    },
    # Table 6.7: fine-tuning on PI-CONST data, and TD4 trained online through 2017 (no TD4-BC row printed)
    "6.7": {
        "PI-CONST-baseline": _z((-328.63, 0.42), (-200.05, 0.089), (-118.44, 0.18), (-133.37, 0.40)),
        "TD4 Online eps-start=1": _z((-344.63, 16.97), (-219.74, 26.98), (-134.49, 12.40), (-160.57, 22.09)),
        "TD4-BC-FTC eps-start=0.2": _z((-339.62, 6.40), (-198.76, 2.94), (-115.83, 0.74), (-123.90, 1.27)),
        "TD4-BC-FTC eps-start=0.02": _z((-336.75, 4.63), (-196.16, 4.16), (-115.79, 0.59), (-123.92, 1.24)),
        "TD4-BC-FT eps-start=0.2": _z((-369.38, 26.24), (-227.53, 10.64), (-150.18, 36.59), (-185.83, 68.15)),
        "TD4-BC-FT eps-start=0.02": _z((-387.18, 13.37), (-217.48, 13.73), (-124.72, 6.10), (-135.91, 9.61)),
    },
}

#: the thesis's offline step counts, to map a protocol's milestones onto the thesis's rows by position
THESIS_HVAC_STEPS = (10_000, 25_000, 50_000, 75_000, 150_000)

ALL_TABLES = ("6.1", "6.2", "6.3", "6.4", "6.5", "6.6", "6.7")


def steps_label(steps: int) -> str:
    """``50000`` -> ``"50k"``; small counts stay as they are."""
    return f"{steps / 1000:g}k" if steps >= 1000 else str(steps)
