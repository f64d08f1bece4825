"""Baseline controllers of thesis section 5.2.3: the rule-based PI-CONST and online FQI.

Both are callables ``obs -> action`` (and offer ``predict(obs, deterministic=True)`` like an SB3
model), so they plug into :func:`hvac_gym.evaluation.evaluate_year` and the dataset generator.
"""

from __future__ import annotations

import logging
import time

import numpy as np
from sklearn.ensemble import ExtraTreesRegressor

from .env import I_SEASON, N_ACTIONS, OBS_DIM, action_mask
from .fqi_io import FQI_FORMAT, FQI_FORMAT_VERSION, PARAMS, read_fqi, save_fqi
from .schema import PI_CONST_SUMMER_ACTION, PI_CONST_WINTER_ACTION, pi_const_policy

#: Logger of the FQI fits (stdlib ``logging``, a child of ``hvac_gym``; set it to WARNING to silence the refits).
#: The controllers do not import ``sb3_offline`` (and so not torch): plain log lines with rate and ETA instead.
FQI_LOGGER_NAME = "hvac_gym.fqi"
FQI_LOGGER = logging.getLogger(FQI_LOGGER_NAME)


class PIConstController:
    """Rule-based control: constant seasonal setpoints tracked by the AHU's PI loop, unit turned off
    in the allowed 30-minute windows (start of day and before closing). Uses exactly three actions.
    """

    #: the name progress lines and results give it (:func:`hvac_gym.evaluation.policy_label`)
    label = "PI-CONST"

    def __init__(self, winter_action: int = PI_CONST_WINTER_ACTION, summer_action: int = PI_CONST_SUMMER_ACTION):
        if winter_action not in range(0, 7):
            raise ValueError(f"winter_action must be a winter setpoint action 0..6, got {winter_action}")
        if summer_action not in range(8, 13):
            raise ValueError(f"summer_action must be a summer setpoint action 8..12, got {summer_action}")
        self.winter_action = winter_action
        self.summer_action = summer_action

    def __call__(self, obs) -> int:
        return pi_const_policy(obs, self.winter_action, self.summer_action)

    def predict(self, obs, state=None, episode_start=None, deterministic=True, action_masks=None):
        o = np.asarray(obs)
        if o.ndim == 2:
            return np.array([self(x) for x in o], dtype=np.int64), state
        return np.int64(self(o)), state


def _rows(values: list, dtype, width: int | None = None) -> np.ndarray:
    """An agent's per-step list as one array ((0, width) or (0,) when empty)."""
    if not values:
        return np.zeros((0, width) if width else (0,), dtype=dtype)
    return np.asarray(np.stack(values) if width else values, dtype=dtype)


class FQIController:
    """Fitted Q-iteration (Ernst, Geurts & Wehenkel 2005) with extremely randomised trees.

    Online use as in the thesis (section 5.2.3, after ref. [23]): the agent acts epsilon-greedily on
    the current Q estimate restricted to the feasible actions, stores every transition, and every
    ``refit_every`` episodes rebuilds Q by ``n_iterations`` FQI sweeps over all the data
    (``Q_k+1(s, a) <- r + gamma * max_a' feasible Q_k(s', a')``, zero bootstrap at the end of the
    day), regressing with scikit-learn's :class:`~sklearn.ensemble.ExtraTreesRegressor`.

    With ``advantage=True`` (the default) each sweep regresses the targets ``y`` in two stages: one
    ensemble ``V(s)`` on all transitions (the large part of the value that no action changes:
    weather, occupancy, the comfort penalty of the season), then one ensemble per action on the
    residuals ``y - V(s)`` of the transitions that took it, so ``Q(s, a) = V(s) + A_a(s)``. The
    greedy choice then depends only on the residual ensembles, which see a target of small range;
    without it (``advantage=False``) each per-action ensemble relearns the whole value and their
    independent errors, larger than the gaps between actions, decide the argmax (docs/fqi.md).
    One ensemble on ``[s, one-hot(a)]`` does not work either: its trees hardly ever split on the
    action indicators here and Q comes out flat in ``a``. Actions tried fewer than
    ``2 * min_samples_leaf`` times get a zero residual (``Q = V``) or, without the decomposition,
    the mean target. Before the first fit the agent behaves randomly (uniform over feasible actions).

    :param gamma: discount factor per 15-minute step
    :param n_estimators: trees per ensemble
    :param min_samples_leaf: minimum transitions per leaf
    :param n_iterations: FQI sweeps of the first fit
    :param refit_every: refit every this many episodes (days)
    :param warm_iterations: sweeps of each later fit (warm-started from the current Q)
    :param epsilon: exploration rate after the decay
    :param epsilon_start: exploration rate at the first episode
    :param epsilon_decay_episodes: episodes of the linear decay from ``epsilon_start`` to ``epsilon``
    :param max_samples: fit on at most this many transitions (random subset), None for all
    :param advantage: regress Q as a shared ``V(s)`` plus per-action residuals (see above)
    :param season_epsilon: count the epsilon decay in episodes of the current season (the observation's
        season flag: winter and summer set points are different actions) instead of all episodes, so the
        actions of a season first met after the decay are explored as those of the first season were
        (opt-in; docs/fqi.md)
    :param seed: seeds exploration and the trees
    :param n_jobs: scikit-learn jobs per ensemble
    """

    #: the name progress lines and results give it (:func:`hvac_gym.evaluation.policy_label`)
    label = "FQI"

    def __init__(
        self,
        gamma: float = 0.95,
        n_estimators: int = 30,
        min_samples_leaf: int = 5,
        n_iterations: int = 10,
        refit_every: int = 7,
        warm_iterations: int = 3,
        epsilon: float = 0.1,
        epsilon_start: float = 1.0,
        epsilon_decay_episodes: int = 60,
        max_samples: int | None = 40_000,
        advantage: bool = True,
        season_epsilon: bool = False,
        seed: int = 0,
        n_jobs: int = 1,
    ):
        self.gamma = gamma
        self.n_estimators = n_estimators
        self.min_samples_leaf = min_samples_leaf
        self.n_iterations = n_iterations
        self.warm_iterations = warm_iterations
        self.refit_every = refit_every
        self.epsilon = epsilon
        self.epsilon_start = epsilon_start
        self.epsilon_decay_episodes = epsilon_decay_episodes
        self.max_samples = max_samples
        self.advantage = advantage
        self.season_epsilon = season_epsilon
        self.n_jobs = n_jobs
        self.rng = np.random.default_rng(seed)
        self.seed = seed
        self.model = None  # per action: an ensemble (of Q, or of the residual Q - V) or None
        self.value_model = None  # the shared V(s) ensemble (advantage=True)
        self.episodes = 0
        self.season_episodes = [0, 0]  # finished episodes in summer, in winter (the season flag of their steps)
        self._episode_winter: bool | None = None  # season of the episode being observed
        self._obs, self._act, self._rew, self._next, self._done, self._next_mask = [], [], [], [], [], []
        self._default_q = 0.0

    # ------------------------------------------------------------------ files
    def save(self, path) -> None:
        """Write the agent (Q ensembles, replay memory, counters, RNG state) to a pickle-free ``.skops`` file
        (:mod:`hvac_gym.fqi_io`)."""
        save_fqi(self.state(), path)

    @classmethod
    def load(cls, path) -> FQIController:
        """The agent written by :meth:`save`, acting, exploring and refitting as the saved one would (its trees
        are checked before use); :class:`~hvac_gym.fqi_io.FQIFileError` naming the file and the problem otherwise."""
        return cls.from_state(read_fqi(path))

    def state(self) -> dict[str, object]:
        """Everything :meth:`from_state` needs to rebuild the agent: the dict of :mod:`hvac_gym.fqi_io`'s
        docstring (constructor arguments, counters, RNG, ensembles, replay memory as arrays)."""
        return {
            "format": FQI_FORMAT,
            "version": FQI_FORMAT_VERSION,
            "params": {name: getattr(self, name) for name in PARAMS},
            "counters": {
                "episodes": int(self.episodes),
                "season_episodes": [int(n) for n in self.season_episodes],
                "episode_winter": self._episode_winter,
                "default_q": float(self._default_q),
            },
            "rng": self.rng,
            "model": self.model,
            "value_model": self.value_model,
            "transitions": {
                "obs": _rows(self._obs, np.float32, OBS_DIM),
                "act": _rows(self._act, np.int64),
                "rew": _rows(self._rew, np.float64),
                "next_obs": _rows(self._next, np.float32, OBS_DIM),
                "done": _rows(self._done, bool),
                "next_mask": _rows(self._next_mask, bool, N_ACTIONS),
            },
        }

    @classmethod
    def from_state(cls, state: dict) -> FQIController:
        """The agent of a :meth:`state` dict (as :func:`~hvac_gym.fqi_io.read_fqi` returns it, checked)."""
        agent = cls(**state["params"])
        agent.rng, agent.model, agent.value_model = state["rng"], state["model"], state["value_model"]
        counters, table = state["counters"], state["transitions"]
        agent.episodes, agent.season_episodes = counters["episodes"], counters["season_episodes"]
        agent._episode_winter, agent._default_q = counters["episode_winter"], counters["default_q"]
        agent._obs, agent._next, agent._next_mask = (
            list(table["obs"]),
            list(table["next_obs"]),
            list(table["next_mask"]),
        )
        agent._act, agent._rew, agent._done = table["act"].tolist(), table["rew"].tolist(), table["done"].tolist()
        return agent

    # ------------------------------------------------------------------ Q function
    def state_values(self, obs) -> np.ndarray:
        """The shared part ``V(s)`` of Q, shape (N,) for a batch (N, OBS_DIM) (zeros without the decomposition)."""
        o = np.ascontiguousarray(np.asarray(obs, dtype=np.float32).reshape(-1, OBS_DIM))
        if getattr(self, "value_model", None) is None:
            return np.zeros(len(o))
        return self._predict(self.value_model, o)

    def q_values(self, obs) -> np.ndarray:
        """Q(s, .): shape (15,) for one observation (OBS_DIM,), (N, 15) for a batch (N, OBS_DIM)."""
        o = np.ascontiguousarray(np.asarray(obs, dtype=np.float32).reshape(-1, OBS_DIM))
        single = np.asarray(obs).ndim == 1
        q = np.zeros((len(o), N_ACTIONS))
        if self.model is not None:
            for a, m in enumerate(self.model):
                q[:, a] = self._default_q if m is None else self._predict(m, o)
            q += self.state_values(o)[:, None]
        return q[0] if single else q

    @staticmethod
    def _predict(model, x: np.ndarray) -> np.ndarray:
        """ExtraTrees prediction; small batches skip scikit-learn's joblib dispatch (same result)."""
        if len(x) > 512:
            return model.predict(x)
        acc = np.zeros(len(x))
        for est in model.estimators_:
            acc += est.tree_.predict(x).reshape(len(x), -1)[:, 0]
        return acc / len(model.estimators_)

    def greedy(self, obs, mask=None) -> int:
        """The feasible action of highest Q (``mask``: shape (15,) bool, default :func:`action_mask`)."""
        mask = action_mask(obs) if mask is None else np.asarray(mask, dtype=bool)
        q = self.q_values(obs)
        q = np.where(mask, q, -np.inf)
        return int(np.argmax(q))

    def __call__(self, obs) -> int:
        return self.greedy(obs)

    def predict(self, obs, state=None, episode_start=None, deterministic=True, action_masks=None):
        o = np.asarray(obs)
        if o.ndim == 2:
            masks = action_mask(o) if action_masks is None else np.asarray(action_masks, dtype=bool)
            q = np.where(masks, self.q_values(o), -np.inf)
            return np.argmax(q, axis=1).astype(np.int64), state
        return np.int64(self.greedy(o, action_masks)), state

    # ------------------------------------------------------------------ online learning
    def current_epsilon(self, obs=None) -> float:
        """The exploration rate now: linear from ``epsilon_start`` to ``epsilon`` over ``epsilon_decay_episodes``
        finished episodes (with ``season_epsilon``, finished episodes of the season of ``obs``).

        :param obs: the observation about to be acted on (its season flag; used with ``season_epsilon``)
        """
        if self.epsilon_decay_episodes <= 0:
            return self.epsilon
        n = self.episodes
        if self.season_epsilon and obs is not None:
            n = self.season_episodes[int(np.asarray(obs).reshape(-1)[I_SEASON] > 0.5)]
        frac = min(1.0, n / self.epsilon_decay_episodes)
        return self.epsilon_start + frac * (self.epsilon - self.epsilon_start)

    def act(self, obs, mask=None) -> int:
        """Epsilon-greedy action among the feasible ones (the behaviour policy while training)."""
        mask = action_mask(obs) if mask is None else np.asarray(mask, dtype=bool)
        if self.model is None or self.rng.random() < self.current_epsilon(obs):
            return int(self.rng.choice(np.flatnonzero(mask)))
        return self.greedy(obs, mask)

    def observe(self, obs, action, reward, next_obs, done, next_mask=None) -> None:
        self._obs.append(np.asarray(obs, dtype=np.float32))
        self._act.append(int(action))
        self._rew.append(float(reward))
        self._next.append(np.asarray(next_obs, dtype=np.float32))
        self._done.append(bool(done))
        self._next_mask.append(action_mask(next_obs) if next_mask is None else np.asarray(next_mask, dtype=bool))
        self._episode_winter = bool(self._obs[-1][I_SEASON] > 0.5)

    def end_episode(self) -> None:
        self.episodes += 1
        if self._episode_winter is not None:
            self.season_episodes[int(self._episode_winter)] += 1
            self._episode_winter = None
        if self.episodes % self.refit_every == 0:
            self.fit(self.warm_iterations if self.model is not None else self.n_iterations)

    def fit(self, n_iterations: int | None = None) -> None:
        """Run FQI sweeps over all stored transitions (warm-started from the current Q).

        :param n_iterations: sweeps to run (default ``self.n_iterations``)
        """
        if not self._obs:
            return
        n_iterations = self.n_iterations if n_iterations is None else n_iterations
        obs = np.stack(self._obs)
        act = np.asarray(self._act)
        rew = np.asarray(self._rew)
        nxt = np.stack(self._next)
        done = np.asarray(self._done)
        nmask = np.stack(self._next_mask)
        if self.max_samples is not None and len(obs) > self.max_samples:
            keep = np.sort(self.rng.choice(len(obs), self.max_samples, replace=False))
            obs, act, rew, nxt, done, nmask = (
                obs[keep],
                act[keep],
                rew[keep],
                nxt[keep],
                done[keep],
                nmask[keep],
            )
        desc = (
            f"FQI fit ({len(obs)} transitions, {n_iterations} iteration(s), "
            f"{N_ACTIONS + int(self.advantage)} ensembles each)"
        )
        FQI_LOGGER.info("%s: started (%d iterations)", desc, n_iterations)
        t_start = time.monotonic()
        for it in range(n_iterations):
            if self.model is None:
                target = rew
            else:
                qn = np.where(nmask, self.q_values(nxt), -np.inf).max(axis=1)
                target = rew + self.gamma * np.where(done, 0.0, qn)
            if self.advantage:
                value_model = self._ensemble()
                value_model.fit(obs, target)
                resid = target - self._predict(value_model, obs)
            else:
                value_model, resid = None, target
            models = []
            for a in range(N_ACTIONS):
                sel = act == a
                if sel.sum() < 2 * self.min_samples_leaf:
                    models.append(None)  # (almost) never tried: neutral value below
                    continue
                m = self._ensemble()
                m.fit(obs[sel], resid[sel])
                models.append(m)
            # untried actions: Q = V(s) with the decomposition, else the mean target
            self._default_q = 0.0 if self.advantage else float(np.mean(target))
            self.model, self.value_model = models, value_model
            _log_iteration(desc, it + 1, n_iterations, time.monotonic() - t_start)

    def _ensemble(self):
        """A fresh, seeded ExtraTrees regressor with this agent's settings."""
        return ExtraTreesRegressor(
            n_estimators=self.n_estimators,
            min_samples_leaf=self.min_samples_leaf,
            random_state=int(self.rng.integers(2**31 - 1)),
            n_jobs=self.n_jobs,
        )

    @property
    def n_transitions(self) -> int:
        return len(self._obs)


def _log_iteration(desc: str, done: int, total: int, elapsed: float) -> None:
    """One progress line per FQI sweep (sweeps take seconds): amount done, rate and ETA, or the end line.

    :param desc: what is being fitted
    :param done: sweeps finished
    :param total: sweeps of this fit
    :param elapsed: s since the fit started
    """
    if done >= total:
        FQI_LOGGER.info("%s: done, %d iterations in %.1f s", desc, total, elapsed)
        return
    rate = done / elapsed if elapsed > 0 else float("inf")
    eta = (total - done) / rate if rate > 0 else float("inf")
    FQI_LOGGER.info(
        "%s: %d/%d iterations (%.1f%%), %.3g iterations/s, elapsed %.1f s, ETA %.1f s",
        desc,
        done,
        total,
        100.0 * done / total,
        rate,
        elapsed,
        eta,
    )


def make_controller(name: str, seed: int = 0, **kwargs):
    name = name.lower().replace("_", "-")
    if name == "pi-const":
        return PIConstController(**kwargs)
    if name == "fqi":
        return FQIController(seed=seed, **kwargs)
    raise ValueError(f"unknown controller {name!r}: expected 'pi-const' or 'fqi'")
