"""Thread choice under load (sb3_offline.common.threads): never more threads than idle cores."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_offline import TD4BC
from sb3_offline.common import threads
from sb3_offline.common.threads import choose_num_threads, idle_cores, largest_matmul_macs, set_num_threads

NO_ENV: dict[str, str] = {}
BIG = 256 * 256 * 256  # 256-256 nets, batch 256: above the small-network limit


@pytest.fixture
def torch_threads():  # noqa: ANN201 - restores the process-wide setting the tests change
    before, last = th.get_num_threads(), threads._last_applied
    yield
    th.set_num_threads(before)
    threads._last_applied = last


def _auto(load: float, cores: int = 2, own: float = 0.0, macs: int | None = BIG, default: int = 2) -> int | None:
    return choose_num_threads("auto", macs, cores=cores, load=load, own=own, environ=NO_ENV, current=default)


@pytest.fixture
def default_two(monkeypatch: pytest.MonkeyPatch) -> None:
    """Pretend torch's default is 2 threads (the tests run with OMP_NUM_THREADS=1)."""
    monkeypatch.setattr(threads, "_TORCH_DEFAULT", 2)


def test_auto_uses_all_cores_when_idle_and_fewer_under_load(default_two: None) -> None:
    assert _auto(load=0.0) == 2
    assert _auto(load=0.4) == 2  # rounds to the nearest core: 1.6 idle cores
    assert _auto(load=0.6) == 1
    assert _auto(load=2.0) == 1  # a competing 2-thread job: one thread, never zero
    assert _auto(load=9.0) == 1  # overloaded (issue 9: load 4-9)


def test_auto_does_not_count_this_process_as_load(default_two: None) -> None:
    # our own single-threaded work (e.g. dataset generation) made the load 1.0: the other core is idle
    assert _auto(load=1.0, own=1.0) == 2
    assert _auto(load=1.0, own=0.0) == 1
    assert idle_cores(cores=2, load=0.5, own=3.0) == 2.0  # own share is capped at the load


def test_auto_never_exceeds_torch_default_or_cores(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(threads, "_TORCH_DEFAULT", 8)
    assert choose_num_threads("auto", BIG, cores=4, load=0.0, own=0.0, environ=NO_ENV, current=8) == 4
    monkeypatch.setattr(threads, "_TORCH_DEFAULT", 2)
    assert choose_num_threads("auto", BIG, cores=16, load=0.0, own=0.0, environ=NO_ENV, current=2) == 2
    assert choose_num_threads("auto", BIG, cores=16, load=13.2, own=0.0, environ=NO_ENV, current=2) == 2
    assert choose_num_threads("auto", BIG, cores=16, load=15.2, own=0.0, environ=NO_ENV, current=2) == 1


def test_auto_gives_small_networks_one_thread(default_two: None) -> None:
    assert _auto(load=0.0, macs=threads.SMALL_MATMUL_MACS) == 1
    assert _auto(load=0.0, macs=threads.SMALL_MATMUL_MACS + 1) == 2
    assert _auto(load=0.0, macs=None) == 2  # size unknown: the cores decide
    layer = th.nn.Sequential(th.nn.Linear(28, 256), th.nn.Linear(256, 256), th.nn.Linear(256, 15))
    assert largest_matmul_macs(layer, batch_size=256) == 256 * 256 * 256


def test_unknown_load_average_counts_as_idle(default_two: None, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(threads, "load_average", lambda: None)
    assert choose_num_threads("auto", BIG, cores=2, own=0.0, environ=NO_ENV, current=2) == 2


def test_explicit_choices_win(default_two: None) -> None:
    for env in ({"OMP_NUM_THREADS": "2"}, {"MKL_NUM_THREADS": "1"}):
        assert choose_num_threads("auto", BIG, cores=2, load=9.0, own=0.0, environ=env, current=2) is None
    # torch.set_num_threads(3) by the user (neither torch's default nor what we applied): left alone
    assert choose_num_threads("auto", BIG, cores=2, load=9.0, own=0.0, environ=NO_ENV, current=3) is None
    assert choose_num_threads(3, BIG, cores=2, load=9.0) == 3
    assert choose_num_threads("2", cores=2, load=9.0) == 2
    assert choose_num_threads(np.int64(2)) == 2
    assert choose_num_threads(None) is None


@pytest.mark.parametrize("bad", [0, -1, "four", 1.5, True])
def test_invalid_requests_are_refused(bad: object) -> None:
    with pytest.raises(ValueError, match="num_threads"):
        choose_num_threads(bad)  # type: ignore[arg-type]


def test_set_num_threads_applies_and_auto_can_raise_again(
    torch_threads: None, default_two: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(threads.os, "environ", {})
    th.set_num_threads(2)  # torch's default (patched to 2)
    assert set_num_threads("auto", cores=2, load=2.0, own=0.0) == 1 == th.get_num_threads()
    # what we applied ourselves is not mistaken for a user choice: the next call on an idle machine raises it
    assert set_num_threads("auto", cores=2, load=0.0, own=0.0) == 2 == th.get_num_threads()
    th.set_num_threads(1)  # the user's own choice now
    threads._last_applied = 2
    assert set_num_threads("auto", cores=2, load=0.0, own=0.0) == 1


def test_learn_offline_applies_num_threads(torch_threads: None) -> None:
    rng = np.random.default_rng(0)
    data = dict(
        observations=rng.normal(size=(64, 3)).astype(np.float32),
        actions=rng.integers(0, 2, 64),
        rewards=rng.normal(size=64).astype(np.float32),
        next_observations=rng.normal(size=(64, 3)).astype(np.float32),
        terminals=np.zeros(64, dtype=bool),
    )
    model = TD4BC.load_dataset(
        data,
        observation_space=spaces.Box(-np.inf, np.inf, (3,), np.float32),
        action_space=spaces.Discrete(2),
        policy_kwargs=dict(net_arch=[8]),
        batch_size=16,
        device="cpu",
        seed=0,
    )
    th.set_num_threads(1)
    model.learn_offline(2, num_threads=2)
    assert th.get_num_threads() == 2
    model.learn(2, num_threads=1)
    assert th.get_num_threads() == 1
    model.learn_offline(2, num_threads=None)  # None: left alone
    assert th.get_num_threads() == 1
