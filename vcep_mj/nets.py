"""Small MLPs with a hand-written backward pass, and Adam, for K agents at once.

Why not `nn.Module` + autograd: at 64-64 units and batch 64 a DDPG update is almost all per-op
overhead (graph building, the autograd engine, `torch.optim`). Writing the three-layer backward out
(it is short: see `StackedMLP.backward`) makes an update about 3x cheaper, and the same code trains
K agents with stacked weights (`torch.baddbmm`), one slice per agent. The tests check the gradients
against autograd and `Adam` against `torch.optim.Adam`.

Shapes: weights `(K, out, in)`, biases `(K, 1, out)`, inputs `(K, B, in)`.
"""

from __future__ import annotations

import math

import torch


class StackedMLP:
    """K MLPs of the same sizes: ReLU hidden layers, linear or tanh output.

    Initialisation as in the DDPG paper: hidden layers U(-1/sqrt(fan_in), 1/sqrt(fan_in)) (PyTorch's
    `nn.Linear` default), the output layer U(-3e-3, 3e-3) so that initial outputs are near zero.
    Agent k is initialised from `generators[k]` alone, so it gets the same weights inside a stack
    as alone.
    """

    def __init__(self, sizes: list[int], generators: list[torch.Generator], tanh_output: bool = False) -> None:
        if len(sizes) < 2 or any(s < 1 for s in sizes):
            raise ValueError(f"layer sizes must be two or more positive integers, got {sizes}")
        self.sizes, self.k, self.tanh_output = list(sizes), len(generators), tanh_output
        self.params: list[torch.Tensor] = []  # W0, b0, W1, b1, ...
        weights = [[] for _ in range(2 * (len(sizes) - 1))]
        for g in generators:
            for j, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
                bound = 3e-3 if j == len(sizes) - 2 else 1.0 / math.sqrt(fan_in)
                weights[2 * j].append(torch.empty(fan_out, fan_in).uniform_(-bound, bound, generator=g))
                weights[2 * j + 1].append(torch.empty(1, fan_out).uniform_(-bound, bound, generator=g))
        self.params = [torch.stack(w) for w in weights]

    @property
    def n_layers(self) -> int:
        return len(self.params) // 2

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """Output `(K, B, out)` and the activations the backward pass needs."""
        acts = [x]
        for j in range(self.n_layers):
            w, b = self.params[2 * j], self.params[2 * j + 1]
            x = torch.baddbmm(b, x, w.transpose(1, 2))
            if j < self.n_layers - 1:
                x = x.clamp_(min=0.0)  # ReLU
            acts.append(x)
        if self.tanh_output:
            x = x.tanh()
            acts[-1] = x
        return x, acts

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        return self.forward(x)[0]

    def backward(
        self, acts: list[torch.Tensor], grad_out: torch.Tensor, input_grad: bool = False
    ) -> tuple[list[torch.Tensor], torch.Tensor | None]:
        """Gradients of sum(grad_out * output) for every parameter (same order as `params`), and
        with `input_grad` also for the input."""
        g = grad_out
        if self.tanh_output:
            g = g * (1.0 - acts[-1] * acts[-1])
        grads: list[torch.Tensor] = [torch.empty(0)] * len(self.params)
        grad_in = None
        for j in range(self.n_layers - 1, -1, -1):
            grads[2 * j] = torch.bmm(g.transpose(1, 2), acts[j])
            grads[2 * j + 1] = g.sum(dim=1, keepdim=True)
            if j > 0:
                g = torch.bmm(g, self.params[2 * j]) * (acts[j] > 0)  # through the ReLU of layer j - 1
            elif input_grad:
                grad_in = torch.bmm(g, self.params[0])
        return grads, grad_in

    def copy(self) -> StackedMLP:
        other = object.__new__(StackedMLP)
        other.sizes, other.k, other.tanh_output = list(self.sizes), self.k, self.tanh_output
        other.params = [p.clone() for p in self.params]
        return other

    def soft_update_from(self, online: StackedMLP, tau: float) -> None:
        """self <- tau * online + (1 - tau) * self."""
        torch._foreach_lerp_(self.params, online.params, tau)

    def agent(self, i: int) -> list[torch.Tensor]:
        return [p[i].clone() for p in self.params]

    def load_params(self, params: list[torch.Tensor]) -> None:
        if len(params) != len(self.params) or any(a.shape != b.shape for a, b in zip(params, self.params, strict=False)):
            shapes = [tuple(p.shape) for p in params]
            raise ValueError(f"parameter shapes {shapes} do not fit layer sizes {self.sizes} for {self.k} agent(s)")
        self.params = [p.clone().float() for p in params]


class Adam:
    """Adam (Kingma and Ba 2015) on a list of tensors, with `torch._foreach` ops; matches
    `torch.optim.Adam` (no weight decay, no amsgrad). One step count for all of them."""

    def __init__(self, params: list[torch.Tensor], lr: float, betas=(0.9, 0.999), eps: float = 1e-8) -> None:
        self.lr, self.beta1, self.beta2, self.eps = lr, betas[0], betas[1], eps
        self.m = [torch.zeros_like(p) for p in params]
        self.v = [torch.zeros_like(p) for p in params]
        self.t = 0

    def step(self, params: list[torch.Tensor], grads: list[torch.Tensor]) -> None:
        self.t += 1
        torch._foreach_lerp_(self.m, grads, 1.0 - self.beta1)
        torch._foreach_mul_(self.v, self.beta2)
        torch._foreach_addcmul_(self.v, grads, grads, value=1.0 - self.beta2)
        bias1 = 1.0 - self.beta1**self.t
        bias2 = 1.0 - self.beta2**self.t
        denom = torch._foreach_sqrt(self.v)
        torch._foreach_div_(denom, math.sqrt(bias2))
        torch._foreach_add_(denom, self.eps)
        torch._foreach_addcdiv_(params, self.m, denom, value=-self.lr / bias1)

    def state_dict(self) -> dict:
        return {"m": [x.clone() for x in self.m], "v": [x.clone() for x in self.v], "t": self.t}

    def load_state_dict(self, state: dict) -> None:
        if len(state["m"]) != len(self.m) or any(a.shape != b.shape for a, b in zip(state["m"], self.m, strict=False)):
            raise ValueError("optimiser state does not fit the network")
        self.m = [x.clone() for x in state["m"]]
        self.v = [x.clone() for x in state["v"]]
        self.t = int(state["t"])
