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

import numpy as np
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
        self.n_layers = len(sizes) - 1
        blocks: list[list[torch.Tensor]] = [[] for _ in range(2 * (len(sizes) - 1))]
        for g in generators:
            for j, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
                bound = 3e-3 if j == len(sizes) - 2 else 1.0 / math.sqrt(fan_in)
                blocks[2 * j].append(torch.empty(fan_out, fan_in).uniform_(-bound, bound, generator=g))
                blocks[2 * j + 1].append(torch.empty(1, fan_out).uniform_(-bound, bound, generator=g))
        # All parameters live in one flat tensor (so Adam and the soft update are a few ops on one
        # tensor); `params` are contiguous views into it: W0, b0, W1, b1, ...
        self._set_flat(torch.cat([torch.stack(b).reshape(-1) for b in blocks]))

    def _set_flat(self, flat: torch.Tensor) -> None:
        self.flat = flat
        self._grad: torch.Tensor | None = None
        self.params = self._views(flat)
        # Made once, not per call: transposed weights (a view op costs ~1.5 us, a forward uses three)
        # and NumPy views of the same memory for `forward_numpy`.
        self._weights_t = [w.transpose(1, 2) for w in self.params[0::2]]
        self._numpy = [p.numpy() for p in self.params]
        self._numpy_t = [w.transpose(0, 2, 1) for w in self._numpy[0::2]]

    def _views(self, flat: torch.Tensor) -> list[torch.Tensor]:
        views, offset = [], 0
        for fan_in, fan_out in zip(self.sizes[:-1], self.sizes[1:], strict=True):
            for shape in ((self.k, fan_out, fan_in), (self.k, 1, fan_out)):
                n = math.prod(shape)
                views.append(flat[offset : offset + n].view(shape))
                offset += n
        return views

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """Output `(K, B, out)` and the activations the backward pass needs."""
        acts = [x]
        for j in range(self.n_layers):
            x = torch.baddbmm(self.params[2 * j + 1], x, self._weights_t[j])
            if j < self.n_layers - 1:
                x = x.clamp_(min=0.0)  # ReLU
            acts.append(x)
        if self.tanh_output:
            x = x.tanh_()
            acts[-1] = x
        return x, acts

    def forward_numpy(self, x: np.ndarray) -> np.ndarray:
        """The same forward pass in NumPy on the same memory, `(K, B, in)` float32 -> `(K, B, out)`,
        for acting: on one observation a torch call costs more than its arithmetic. Agrees with
        `forward` to float rounding (tested)."""
        for j in range(self.n_layers):
            x = np.matmul(x, self._numpy_t[j])
            x += self._numpy[2 * j + 1]
            if j < self.n_layers - 1:
                np.maximum(x, 0.0, out=x)
        if self.tanh_output:
            np.tanh(x, out=x)
        return x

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
            g = torch.ops.aten.tanh_backward(g, acts[-1])  # g * (1 - tanh^2)
        if param_grad and self._grad is None:
            self._grad = torch.empty_like(self.flat)
            self._grad_views = self._views(self._grad)
        grad_in = None
        for j in range(self.n_layers - 1, -1, -1):
            if param_grad:
                torch.bmm(g.transpose(1, 2), acts[j], out=self._grad_views[2 * j])
                torch.sum(g, dim=1, keepdim=True, out=self._grad_views[2 * j + 1])
            if j > 0:
                # Through the ReLU of layer j - 1: g * (acts[j] > 0), in one op.
                g = torch.ops.aten.threshold_backward(torch.bmm(g, self.params[2 * j]), acts[j], 0.0)
            elif input_grad:
                grad_in = torch.bmm(g, self.params[0])
        return (self._grad if param_grad else None), grad_in

    def grad_views(self, flat_grad: torch.Tensor) -> list[torch.Tensor]:
        return self._views(flat_grad)

    def copy(self) -> StackedMLP:
        other = object.__new__(StackedMLP)
        other.sizes, other.k, other.tanh_output = list(self.sizes), self.k, self.tanh_output
        other.n_layers = self.n_layers
        other._set_flat(self.flat.clone())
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
    weight decay, no amsgrad), whose fused CPU kernel does the arithmetic in one call:

        m <- beta1 m + (1 - beta1) g,   v <- beta2 v + (1 - beta2) g^2,   t <- t + 1
        param <- param - lr * (m / (1 - beta1^t)) / (sqrt(v / (1 - beta2^t)) + eps)
    """

    def __init__(self, param: torch.Tensor, lr: float, betas=(0.9, 0.999), eps: float = 1e-8) -> None:
        self.lr, self.beta1, self.beta2, self.eps = lr, betas[0], betas[1], eps
        self.m = torch.zeros_like(param)
        self.v = torch.zeros_like(param)
        self._step = torch.zeros((), dtype=torch.float32)  # the fused kernel reads t from a tensor

    @property
    def t(self) -> int:
        return int(self._step)

    def step(self, param: torch.Tensor, grad: torch.Tensor) -> None:
        """One Adam step on `param`, in place."""
        self._step += 1
        torch._fused_adam_(
            [param], [grad], [self.m], [self.v], [], [self._step],
            lr=self.lr, beta1=self.beta1, beta2=self.beta2, weight_decay=0.0, eps=self.eps,
            amsgrad=False, maximize=False,
        )  # fmt: skip

    def state_dict(self) -> dict:
        return {"m": self.m.clone(), "v": self.v.clone(), "t": self.t}

    def load_state_dict(self, state: dict) -> None:
        m, v = state["m"], state["v"]
        if not isinstance(m, torch.Tensor) or m.shape != self.m.shape or v.shape != self.v.shape:
            raise ValueError("optimiser state does not fit the network")
        self.m, self.v = m.clone(), v.clone()
        self._step = torch.tensor(float(int(state["t"])), dtype=torch.float32)
