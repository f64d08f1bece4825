"""Stacked networks and a stacked Adam: M independent copies of one MLP trained as one graph.

Every ``nn.Linear`` of M networks of the same shape becomes one weight tensor (M, in, out) and one bias
(M, out); a layer is one ``torch.baddbmm`` over all members, ``x`` (M, B, in) -> (M, B, out). Because the
members share no tensor, the gradient of ``sum_m loss_m`` with respect to member m's slice is exactly the
gradient of ``loss_m`` alone, so M independent learners train in one backward pass.

:class:`StackedAdam` is ``torch.optim.Adam`` (L2 ``weight_decay``, no amsgrad) applied to those tensors with
a per-member learning rate (M,): the same update, elementwise, as M separate Adam optimisers.
"""

from __future__ import annotations

import itertools
import types
from collections.abc import Callable, Sequence
from typing import Any

import torch as th
from torch import nn

#: devices with PyTorch's fused Adam kernel (``torch._fused_adam_``)
FUSED_ADAM_DEVICES = ("cpu", "cuda")

_COPIES = itertools.count()


def own_code_copy(fn: Callable) -> Callable:
    """A copy of the plain function ``fn`` with a code object of its own.

    ``torch.compile`` keeps its graphs, guards and recompile limit (``torch._dynamo.config.recompile_limit``,
    8 by default) per code object. Compiling one shared :func:`mlp_forward` for every stacked network would
    make the actors, critics and targets of a batch (with and without gradients, of every chunk size, and of
    every later ``train_many`` call) share that one budget, and past it dynamo silently runs the function
    eagerly; a copy per network gives each its own.
    """
    code = fn.__code__.replace(co_name=f"{fn.__name__}_{next(_COPIES)}")
    return types.FunctionType(code, fn.__globals__, code.co_name, fn.__defaults__, fn.__closure__)


def mlp_forward(
    x: th.Tensor, weights: Sequence[th.Tensor], biases: Sequence[th.Tensor], activations: Sequence[Any]
) -> th.Tensor:
    """Runs stacked MLP layers: ``x`` (M, B, in) -> (M, B, out).

    :param x: member-major input (M, B, in)
    :param weights: per layer, weights (M, in, out): ``nn.Linear``'s weight transposed, so that neither the
        forward nor the backward pass copies a transposed operand
    :param biases: per layer, biases (M, out)
    :param activations: per layer, a tuple of elementwise modules applied after it (e.g. ``(nn.ReLU(),)``)
    """
    for weight, bias, acts in zip(weights, biases, activations):
        # bmm then an in-place bias add: baddbmm's backward would copy the broadcast bias gradient
        x = th.bmm(x, weight).add_(bias.unsqueeze(1))
        for act in acts:
            # in place on the fresh baddbmm output (which its backward does not need): no new allocation
            x = x.relu_() if type(act) is nn.ReLU else act(x)
    return x


def add_bias_(x: th.Tensor, bias: th.Tensor, acts: Sequence[Any]) -> th.Tensor:
    """``x`` (M, B, out) plus ``bias`` (M, out), then the activations ``acts``, in place, outside autograd.

    A lone ReLU on a CPU tensor is fused with the addition (``aten::_add_relu_``: one pass over ``x`` instead of
    two, the same bits as ``x.add_(bias).relu_()``).
    """
    if len(acts) == 1 and type(acts[0]) is nn.ReLU and x.device.type == "cpu":
        return th._add_relu_(x, bias.unsqueeze(1))
    x = x.add_(bias.unsqueeze(1))
    for act in acts:
        x = x.relu_() if type(act) is nn.ReLU else act(x)
    return x


class StackedMLP:
    """M copies of an ``nn.Sequential`` of ``nn.Linear`` layers and parameter-free elementwise activations
    (ReLU, Tanh, ...), their parameters stacked along a leading member dimension.

    :param modules: the M networks (same architecture); their current weights are copied
    :param requires_grad: whether the stacked parameters are trained (False for target networks)
    :param compile_fn: optional wrapper of :func:`mlp_forward` (``torch.compile``)
    """

    def __init__(
        self,
        modules: Sequence[nn.Sequential],
        requires_grad: bool = True,
        compile_fn: Callable[[Callable], Callable] | None = None,
    ) -> None:
        if not modules:
            raise ValueError("StackedMLP needs at least one network")
        self.activations: list[tuple[nn.Module, ...]] = []
        layers = [self.linear_layers(m, self.activations if i == 0 else None) for i, m in enumerate(modules)]
        if len({len(layer) for layer in layers}) != 1:
            raise ValueError("the networks to stack differ in depth")
        with th.no_grad():
            self.weights = [th.stack([net[i].weight.t() for net in layers]).contiguous() for i in range(len(layers[0]))]
            self.biases = [th.stack([net[i].bias for net in layers]).clone() for i in range(len(layers[0]))]
        for p in self.parameters():
            p.requires_grad_(requires_grad)
        self.compiled = compile_fn is not None
        self._forward = mlp_forward if compile_fn is None else compile_fn(own_code_copy(mlp_forward))

    @staticmethod
    def linear_layers(module: nn.Sequential, activations: list | None = None) -> list[nn.Linear]:
        """The ``nn.Linear`` layers of ``module`` in order; fills ``activations`` with the modules after each."""
        linears: list[nn.Linear] = []
        pending: list[nn.Module] = []
        for child in module:
            if isinstance(child, nn.Linear):
                if linears and activations is not None:
                    activations.append(tuple(pending))
                elif not linears and pending:
                    raise ValueError(f"{type(module).__name__} starts with {pending[0]} before any nn.Linear")
                if child.bias is None:
                    raise ValueError("stacked networks need nn.Linear layers with a bias")
                linears.append(child)
                pending = []
            elif any(True for _ in child.parameters()):
                raise ValueError(f"cannot stack a network with a {type(child).__name__} layer that has parameters")
            else:
                pending.append(child)
        if activations is not None:
            activations.append(tuple(pending))
        return linears

    @property
    def n_members(self) -> int:
        return int(self.weights[0].shape[0])

    def parameters(self) -> list[th.Tensor]:
        """Weights and biases, layer by layer: ``[W_0, b_0, W_1, b_1, ...]``."""
        return [t for pair in zip(self.weights, self.biases) for t in pair]

    def set_parameters(self, tensors: Sequence[th.Tensor]) -> None:
        """Replaces the stacked tensors (the order of :meth:`parameters`)."""
        self.weights = list(tensors[0::2])
        self.biases = list(tensors[1::2])

    @property
    def relu_only(self) -> bool:
        """Whether every layer is followed by one ``nn.ReLU`` or by nothing: the networks that
        :meth:`forward_saved` and :meth:`backward` differentiate without autograd."""
        return all(len(acts) == 0 or (len(acts) == 1 and type(acts[0]) is nn.ReLU) for acts in self.activations)

    def forward_saved(self, x: th.Tensor) -> tuple[th.Tensor, list[th.Tensor]]:
        """Forward pass of all members without autograd, keeping what :meth:`backward` needs (only for
        :attr:`relu_only` networks; the same arithmetic as :func:`mlp_forward`, so the same output bits).

        :param x: member-major input (M, B, in)
        :return: the output (M, B, out), not tracked by autograd, and the saved tensors: every layer's input, then
            the output
        """
        saved = [x]
        with th.no_grad():
            for weight, bias, acts in zip(self.weights, self.biases, self.activations):
                x = add_bias_(th.bmm(x, weight), bias, acts)
                saved.append(x)
        return x, saved

    def backward(self, saved: list[th.Tensor], grad_out: th.Tensor) -> list[th.Tensor]:
        """Gradients of ``sum(grad_out * output)`` with respect to :meth:`parameters`, from :meth:`forward_saved`.

        The backward pass autograd would run (``BmmBackward``, ``ReluBackward``: the same kernels in the same
        order, so the same bits), without building a graph, without the gradient of the network's input, and with
        the ReLU masks applied in place on the fresh input gradients. The matrix products are the same; what it
        saves is the autograd bookkeeping per operation and a new tensor per ReLU.

        :param saved: the saved tensors of :meth:`forward_saved`
        :param grad_out: gradient of the loss with respect to the output (M, B, out)
        :return: ``[dW_0, db_0, dW_1, db_1, ...]``, weights in the stacked (M, in, out) layout
        """
        n = len(self.weights)
        grads: list[th.Tensor] = [grad_out] * (2 * n)
        grad = grad_out
        with th.no_grad():
            for i in reversed(range(n)):
                if self.activations[i]:  # ReLU: zero where its output is 0, in place unless it is the caller's
                    if grad is grad_out:
                        grad = th.ops.aten.threshold_backward(grad, saved[i + 1], 0)
                    else:
                        th.ops.aten.threshold_backward.grad_input(grad, saved[i + 1], 0, grad_input=grad)
                grads[2 * i] = th.bmm(saved[i].transpose(1, 2), grad)
                grads[2 * i + 1] = grad.sum(dim=1)
                if i > 0:
                    grad = th.bmm(grad, self.weights[i].transpose(1, 2))
        return grads

    def __call__(self, x: th.Tensor, members: slice | None = None) -> th.Tensor:
        """Forward pass of all members, or of ``members`` only (a slice: views, no copy): (M, B, in) -> (M, B, out)."""
        weights, biases = self.weights, self.biases
        if members is not None:
            weights, biases = [w[members] for w in weights], [b[members] for b in biases]
        if self.compiled or th.is_grad_enabled():
            return self._forward(x, weights, biases, self.activations)
        for weight, bias, acts in zip(weights, biases, self.activations):  # eager, no autograd: fused bias + ReLU
            x = add_bias_(th.bmm(x, weight), bias, acts)
        return x

    def write_member(self, member: int, module: nn.Sequential) -> None:
        """Copies member ``member``'s weights into ``module`` (same architecture)."""
        with th.no_grad():
            for layer, weight, bias in zip(self.linear_layers(module), self.weights, self.biases):
                layer.weight.copy_(weight[member].t())
                layer.bias.copy_(bias[member])

    def select(self, members: th.Tensor) -> None:
        """Keeps only ``members`` (an index tensor), e.g. when runs stop early."""
        with th.no_grad():
            self.set_parameters([p[members].clone().requires_grad_(p.requires_grad) for p in self.parameters()])


class StackedAdam:
    """``torch.optim.Adam`` on stacked tensors with one learning rate per member.

    Uses PyTorch's fused Adam kernel (one pass over memory instead of about ten, which is what dominates
    the step of many small networks on a CPU) where the device has it. With equal learning rates it updates
    the parameters directly; otherwise the kernel writes the unit-rate step into a scratch buffer that is then
    scaled per member.

    :param params: stacked tensors (M, ...), e.g. :meth:`StackedMLP.parameters`
    :param betas: Adam's (beta1, beta2)
    :param eps: Adam's eps
    :param weight_decay: L2 penalty added to the gradient (``torch.optim.Adam``'s, not AdamW's)
    """

    def __init__(
        self,
        params: Sequence[th.Tensor],
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
        weight_decay: float = 0.0,
    ) -> None:
        self.params = list(params)
        self.beta1, self.beta2 = float(betas[0]), float(betas[1])
        self.eps = float(eps)
        self.weight_decay = float(weight_decay)
        self.exp_avgs = [th.zeros_like(p).detach() for p in self.params]
        self.exp_avg_sqs = [th.zeros_like(p).detach() for p in self.params]
        self.n_steps = 0
        self.fused = self.params[0].device.type in FUSED_ADAM_DEVICES
        self._scratch: list[th.Tensor] | None = None
        self._step: th.Tensor | None = None  # the step count the fused kernel reads (a float32 scalar tensor)

    def step(self, grads: Sequence[th.Tensor], lr: th.Tensor, lr_values: Sequence[float] | None = None) -> None:
        """One Adam step of every member.

        :param grads: gradients, one per parameter (same shapes)
        :param lr: learning rates (M,), one per member
        :param lr_values: the same as floats (saves a device sync); when they are all equal the fused
            kernel updates the parameters in place
        """
        self.n_steps += 1
        grads = [g.detach() for g in grads]
        if lr_values is None:
            lr_values = lr.tolist()
        if self.fused:
            self._fused_step(grads, lr, lr_values)
        else:
            self._foreach_step(grads, lr)

    def _fused_step(self, grads: list[th.Tensor], lr: th.Tensor, lr_values: Sequence[float]) -> None:
        # the kernel reads the step count of each parameter (it does not increment it): one tensor serves all
        if self._step is None or self._step.device != self.params[0].device:
            self._step = th.zeros((), device=self.params[0].device)
        steps = [self._step.fill_(float(self.n_steps))] * len(self.params)
        common = dict(amsgrad=False, beta1=self.beta1, beta2=self.beta2, eps=self.eps, maximize=False)
        with th.no_grad():
            if len(set(lr_values)) == 1:
                params = [p.detach() for p in self.params]
                th._fused_adam_(
                    params, grads, self.exp_avgs, self.exp_avg_sqs, [], steps,
                    lr=float(lr_values[0]), weight_decay=self.weight_decay, **common,
                )  # fmt: skip
                return
            if self.weight_decay:
                grads = th._foreach_add(grads, [p.detach() for p in self.params], alpha=self.weight_decay)
            if self._scratch is None or [s.shape for s in self._scratch] != [p.shape for p in self.params]:
                self._scratch = [th.empty_like(p).detach() for p in self.params]
            # scratch <- 0 - 1 * m_hat / (sqrt(v_hat) + eps), then p <- p + lr_m * scratch
            th._foreach_zero_(self._scratch)
            th._fused_adam_(
                self._scratch, grads, self.exp_avgs, self.exp_avg_sqs, [], steps,
                lr=1.0, weight_decay=0.0, **common,
            )  # fmt: skip
            for p, update in zip(self.params, self._scratch):
                p.addcmul_(update, lr.view((-1,) + (1,) * (p.dim() - 1)))

    def _foreach_step(self, grads: list[th.Tensor], lr: th.Tensor) -> None:
        if self.weight_decay:
            grads = th._foreach_add(grads, [p.detach() for p in self.params], alpha=self.weight_decay)
        th._foreach_lerp_(self.exp_avgs, grads, 1.0 - self.beta1)
        th._foreach_mul_(self.exp_avg_sqs, self.beta2)
        th._foreach_addcmul_(self.exp_avg_sqs, grads, grads, 1.0 - self.beta2)
        bias_correction1 = 1.0 - self.beta1**self.n_steps
        bias_correction2_sqrt = (1.0 - self.beta2**self.n_steps) ** 0.5
        denom = th._foreach_sqrt(self.exp_avg_sqs)
        th._foreach_div_(denom, bias_correction2_sqrt)
        th._foreach_add_(denom, self.eps)
        updates = th._foreach_div(self.exp_avgs, denom)
        neg_step = lr * (-1.0 / bias_correction1)  # -lr / (1 - beta1^t), per member
        th._foreach_mul_(updates, [neg_step.view((-1,) + (1,) * (p.dim() - 1)) for p in self.params])
        with th.no_grad():
            th._foreach_add_(self.params, updates)

    def set_params(self, params: Sequence[th.Tensor]) -> None:
        self.params = list(params)
        self._scratch = None

    def select(self, members: th.Tensor) -> None:
        """Keeps only the moment estimates of ``members``."""
        self.exp_avgs = [m[members].clone() for m in self.exp_avgs]
        self.exp_avg_sqs = [v[members].clone() for v in self.exp_avg_sqs]

    def member_state(self, member: int, param_index: int, transpose: bool = False) -> dict[str, th.Tensor]:
        """``torch.optim.Adam``'s state of one member's slice of parameter ``param_index`` (``transpose``: of a
        weight stored as (in, out), returned in ``nn.Linear``'s (out, in))."""
        exp_avg, exp_avg_sq = self.exp_avgs[param_index][member], self.exp_avg_sqs[param_index][member]
        if transpose:
            exp_avg, exp_avg_sq = exp_avg.t(), exp_avg_sq.t()
        return {
            "step": th.tensor(float(self.n_steps), dtype=th.float32),
            "exp_avg": exp_avg.contiguous().clone(),
            "exp_avg_sq": exp_avg_sq.contiguous().clone(),
        }
