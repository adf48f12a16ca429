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
        blocks: list[list[torch.Tensor]] = [[] for _ in range(2 * (len(sizes) - 1))]
        for g in generators:
            for j, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
                bound = 3e-3 if j == len(sizes) - 2 else 1.0 / math.sqrt(fan_in)
                blocks[2 * j].append(torch.empty(fan_out, fan_in).uniform_(-bound, bound, generator=g))
                blocks[2 * j + 1].append(torch.empty(1, fan_out).uniform_(-bound, bound, generator=g))
        # All parameters live in one flat tensor (so Adam and the soft update are a few ops on one
        # tensor); `params` are contiguous views into it: W0, b0, W1, b1, ...
        self.flat = torch.cat([torch.stack(b).reshape(-1) for b in blocks])
        self._grad: torch.Tensor | None = None
        self.params = self._views(self.flat)

    def _views(self, flat: torch.Tensor) -> list[torch.Tensor]:
        views, offset = [], 0
        for fan_in, fan_out in zip(self.sizes[:-1], self.sizes[1:], strict=True):
            for shape in ((self.k, fan_out, fan_in), (self.k, 1, fan_out)):
                n = math.prod(shape)
                views.append(flat[offset : offset + n].view(shape))
                offset += n
        return views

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
        self, acts: list[torch.Tensor], grad_out: torch.Tensor, input_grad: bool = False, param_grad: bool = True
    ) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """Gradient of sum(grad_out * output) for the parameters, as one tensor laid out like
        `flat` (`grad_views` splits it like `params`; it is reused by the next call), and with
        `input_grad` also for the input. `param_grad=False` skips the parameter gradients."""
        g = grad_out
        if self.tanh_output:
            g = g * (1.0 - acts[-1] * acts[-1])
        if param_grad and self._grad is None:
            self._grad = torch.empty_like(self.flat)
            self._grad_views = self._views(self._grad)
        grad_in = None
        for j in range(self.n_layers - 1, -1, -1):
            if param_grad:
                torch.bmm(g.transpose(1, 2), acts[j], out=self._grad_views[2 * j])
                torch.sum(g, dim=1, keepdim=True, out=self._grad_views[2 * j + 1])
            if j > 0:
                g = torch.bmm(g, self.params[2 * j]) * (acts[j] > 0)  # through the ReLU of layer j - 1
            elif input_grad:
                grad_in = torch.bmm(g, self.params[0])
        return (self._grad if param_grad else None), grad_in

    def grad_views(self, flat_grad: torch.Tensor) -> list[torch.Tensor]:
        return self._views(flat_grad)

    def copy(self) -> StackedMLP:
        other = object.__new__(StackedMLP)
        other.sizes, other.k, other.tanh_output = list(self.sizes), self.k, self.tanh_output
        other._grad = None
        other.flat = self.flat.clone()
        other.params = other._views(other.flat)
        return other

    def soft_update_from(self, online: StackedMLP, tau: float) -> None:
        """self <- tau * online + (1 - tau) * self."""
        self.flat.lerp_(online.flat, tau)

    def load_flat(self, flat: torch.Tensor) -> None:
        if not isinstance(flat, torch.Tensor) or flat.shape != self.flat.shape:
            shape = tuple(flat.shape) if isinstance(flat, torch.Tensor) else type(flat).__name__
            raise ValueError(f"parameters of shape {shape} do not fit layer sizes {self.sizes} for {self.k} agent(s)")
        self.flat.copy_(flat)


class Adam:
    """Adam (Kingma and Ba 2015) on one flat parameter tensor; matches `torch.optim.Adam` (no
    weight decay, no amsgrad)."""

    def __init__(self, param: torch.Tensor, lr: float, betas=(0.9, 0.999), eps: float = 1e-8) -> None:
        self.lr, self.beta1, self.beta2, self.eps = lr, betas[0], betas[1], eps
        self.m = torch.zeros_like(param)
        self.v = torch.zeros_like(param)
        self.t = 0

    def step(self, param: torch.Tensor, grad: torch.Tensor) -> None:
        """param -= lr * m_hat / (sqrt(v_hat) + eps), in place."""
        self.t += 1
        self.m.lerp_(grad, 1.0 - self.beta1)
        self.v.mul_(self.beta2).addcmul_(grad, grad, value=1.0 - self.beta2)
        bias1 = 1.0 - self.beta1**self.t
        bias2 = 1.0 - self.beta2**self.t
        denom = self.v.sqrt().div_(math.sqrt(bias2)).add_(self.eps)
        param.addcdiv_(self.m, denom, value=-self.lr / bias1)

    def state_dict(self) -> dict:
        return {"m": self.m.clone(), "v": self.v.clone(), "t": self.t}

    def load_state_dict(self, state: dict) -> None:
        m, v = state["m"], state["v"]
        if not isinstance(m, torch.Tensor) or m.shape != self.m.shape or v.shape != self.v.shape:
            raise ValueError("optimiser state does not fit the network")
        self.m, self.v, self.t = m.clone(), v.clone(), int(state["t"])
