"""What K models must share to be trained as one batch, and what the batch reads from them.

:func:`update_algorithm` names the update a class gets (``TD3BC``'s or ``TD4BC``'s: a subclass with its own
update is refused), :func:`check_shared` compares every setting that changes the update, the networks, the
optimizer and the data, :func:`heads` and :func:`transition_table` take the networks and transitions out of a
model, and :func:`generator_from_global` gives each run the RNG stream its single run would draw from.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch as th
from torch import nn

from sb3_offline.common.offline_algorithm import OfflineAlgorithm
from sb3_offline.td3bc import TD3BC
from sb3_offline.td4bc import TD4BC


def generator_from_global(device: th.device) -> th.Generator:
    """A generator holding the current global RNG state of ``device`` (what the next single-run draw would use)."""
    if device.type == "cuda":
        generator = th.Generator(device=device)
        generator.set_state(th.cuda.get_rng_state(device))
    elif device.type == "cpu":
        generator = th.Generator()
        generator.set_state(th.get_rng_state())
    else:  # other backends: a generator seeded from the global CPU stream (reproducible, not the single run's)
        generator = th.Generator(device=device)
        generator.manual_seed(int(th.randint(0, 2**62, (1,)).item()))
    return generator


#: the methods whose arithmetic the batched update re-runs: a subclass that overrides one of them would be trained
#: with its parent's update instead of its own, so :func:`update_algorithm` refuses it
UPDATE_METHODS = ("train", "_target_q", "_q1", "_create_heads", "_normalize")


def update_algorithm(algo_class: type) -> type[TD3BC] | type[TD4BC]:
    """The algorithm whose update the batched learner runs for models of ``algo_class``: ``TD4BC`` or ``TD3BC``
    itself, or a subclass that keeps its parent's update; raises ``TypeError`` for any other class."""
    for algo in (TD4BC, TD3BC):
        if isinstance(algo_class, type) and issubclass(algo_class, algo):
            own = [name for name in UPDATE_METHODS if getattr(algo_class, name) is not getattr(algo, name)]
            if own:
                raise TypeError(
                    f"{algo_class.__name__} overrides {', '.join(own)} of {algo.__name__}: the batched learner runs "
                    f"{algo.__name__}'s update and would ignore it; train each model with learn_offline instead"
                )
            return algo
    raise TypeError(
        f"batched training supports TD3BC and TD4BC (and subclasses keeping their update), got {algo_class!r}"
    )


def heads(model: OfflineAlgorithm) -> tuple[nn.Sequential, nn.Sequential, list[nn.Sequential], list[nn.Sequential]]:
    """The MLPs one update trains: (actor, actor target, critics, critic targets), on normalised states."""
    if update_algorithm(type(model)) is TD4BC:
        actor, actor_target = model.actor.logits_net, model.actor_target.logits_net
    else:
        actor, actor_target = model.actor.mu, model.actor_target.mu
    return actor, actor_target, list(model.critic.q_networks), list(model.critic_target.q_networks)


def adam_settings(model: OfflineAlgorithm) -> dict[str, Any]:
    """The Adam hyperparameters of the model's two optimizers (which must agree), as ``StackedAdam`` takes them."""
    found = []
    for optimizer in (model.actor.optimizer, model.critic.optimizer):
        if type(optimizer) is not th.optim.Adam:
            raise ValueError(f"batched training implements torch.optim.Adam only, got {type(optimizer).__name__}")
        group = optimizer.param_groups[0]
        if group.get("amsgrad") or group.get("maximize"):
            raise ValueError("batched training does not implement Adam's amsgrad / maximize options")
        found.append(dict(betas=tuple(group["betas"]), eps=group["eps"], weight_decay=group["weight_decay"]))
    if found[0] != found[1]:
        raise ValueError(f"the actor's Adam settings {found[0]} differ from the critic's {found[1]}")
    return found[0]


#: settings every model of one batch must share, by algorithm: whatever changes the update except alpha and the
#: learning rate (which are per run)
SHARED_SETTINGS = {
    OfflineAlgorithm: ("batch_size", "policy_delay", "gamma", "tau", "use_bc", "device"),
    TD4BC: ("target_policy",),
    TD3BC: ("target_policy_noise", "target_noise_clip"),
}


def _update_settings(model: OfflineAlgorithm) -> dict[str, Any]:
    """Every setting of ``model`` that changes its update, besides alpha and the learning rate."""
    algo = update_algorithm(type(model))
    names = SHARED_SETTINGS[OfflineAlgorithm] + SHARED_SETTINGS[algo]
    settings: dict[str, Any] = {name: getattr(model, name) for name in names}
    actor, _, critics, _ = heads(model)
    settings["algorithm"] = algo.__name__
    settings["n_critics"] = len(critics)
    settings["actor network"] = repr(actor)  # layer sizes and activations
    settings["critic networks"] = [repr(q) for q in critics]
    settings["Adam"] = adam_settings(model)
    return settings


def _same_data(model: OfflineAlgorithm, first: OfflineAlgorithm) -> str | None:
    """None if both models train on the same transitions and normalisation, else what differs."""
    if not (th.equal(model._obs_mean, first._obs_mean) and th.equal(model._obs_std, first._obs_std)):
        return "observation normalisation (mean / std)"
    if model.replay_buffer is first.replay_buffer:
        return None
    if len(model.replay_buffer) != len(first.replay_buffer):
        return f"dataset size ({len(model.replay_buffer)} vs {len(first.replay_buffer)} transitions)"
    if model.replay_buffer.masks_used != first.replay_buffer.masks_used:
        return "action masks (one dataset has them, the other not)"
    mine, theirs = model.replay_buffer.fields(), first.replay_buffer.fields()
    for name in sorted(set(mine) | set(theirs)):
        if name not in mine or name not in theirs or not th.equal(mine[name], theirs[name]):
            return f"dataset field {name!r}"
    return None


def check_shared(models: Sequence[OfflineAlgorithm]) -> None:
    """Raises unless the models are of one algorithm and share everything one batch shares: the dataset and its
    normalisation, the network shapes, the optimizer and every update setting but alpha and the learning rate
    (the batch trains on model 0's transitions with one set of update settings)."""
    first = models[0]
    expected = _update_settings(first)
    for i, model in enumerate(models[1:], start=1):
        if type(model) is not type(first):
            raise TypeError(f"model {i} is a {type(model).__name__}, model 0 a {type(first).__name__}")
        for name, value in _update_settings(model).items():
            if value != expected[name]:
                raise ValueError(
                    f"model {i}: {name}={value!r} differs from model 0's {expected[name]!r}; "
                    "it must be shared within one batch"
                )
        differs = _same_data(model, first)
        if differs is not None:
            raise ValueError(f"model {i} trains on other data than model 0: its {differs} differs")


def transition_table(model: OfflineAlgorithm) -> tuple[th.Tensor, th.Tensor | None]:
    """The model's buffer as one float table, gathered once per step instead of once per field.

    Columns: normalised states, TD3-BC's actions, normalised next states, reward, done
    (``obs_dim + [act_dim] + obs_dim + 2``). The states are normalised here once, with the very elementwise
    ``(s - mu) / sigma`` of the single-run ``_normalize``, so each gathered row holds bitwise what the single run
    computes on its batch. TD4-BC's actions stay integers: they are returned as the second table (N,).

    :param model: a ``TD3BC`` or ``TD4BC`` model with its dataset in the buffer
    :return: ``(table (N, width) float32, actions (N,) long or None)``
    """
    fields = model.replay_buffer.fields()
    discrete = update_algorithm(type(model)) is TD4BC
    with th.no_grad():
        columns = [model._normalize(fields["observations"])]
        if not discrete:
            columns.append(fields["actions"].reshape(len(fields["actions"]), -1).float())
        columns += [model._normalize(fields["next_observations"]), fields["rewards"][:, None], fields["dones"][:, None]]
    return th.cat(columns, dim=1).contiguous(), (fields["actions"] if discrete else None)
