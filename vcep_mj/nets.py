"""Small MLPs with a hand-written backward pass, and Adam, for K agents at once.

Two paths compute the same update:
- the fast path: `StackedMLP.backward`, a hand-written backward pass, and `Adam.step` through
  PyTorch's fused CPU Adam kernel. At 64-64 units and batch 64 a DDPG update is almost all per-op
  overhead (graph building, the autograd engine, `torch.optim`); writing the backward out makes an
  update 1.4x to 2.4x cheaper. It uses three private torch APIs (`torch._fused_adam_`,
  `aten.tanh_backward`, `aten.threshold_backward`), and each new kind of layer needs its derivation;
- the reference path: `StackedMLP.apply`, a plain differentiable forward pass for PyTorch's
  autograd, and `Adam`'s plain-tensor arithmetic. Any layer added to `apply` works there at once.
`FAST_PATH_AVAILABLE` says whether this torch has the private APIs; without them everything runs on
the reference path (`vcep_mj.ddpg` says so once). The tests check the hand-written gradients
against autograd and `Adam` against `torch.optim.Adam`, on both paths.

Shapes: parameters `(K, P)` (row k is agent k), weights `(K, out, in)` and biases `(K, 1, out)` are
views into them, inputs `(K, B, in)`. A row holds the `n_params` parameters followed by zeros up to
a multiple of `ROW_ALIGN` floats, so that every row starts on the same SIMD lanes: then one fused
Adam call over the whole `(K, P)` tensor rounds each agent's numbers exactly as a call on its row
alone does (with an odd row length the kernel's vector and scalar tails fall differently and the
last bits differ). `scripts/bench_lockstep.py` measured the update at K = 30 falling from 0.23 to
0.17 ms per agent-step with it (README).

Denormals: an update runs with subnormal floats flushed to zero (`denormals_flushed`). Adam's
moments of weights whose gradients stay exactly zero (a saturated tanh output, dead ReLU units)
decay geometrically into the subnormal range (below 1.2e-38), where x86 arithmetic is many times
slower: in the paper study's runs a third of the actor's first moments were subnormal after 100
episodes. Flushing changes only numbers below 1.2e-38; in the runs compared, the returns and
weights were the same bit for bit (only the moments differ). Acting and the physics run without
it. `scripts/bench_update.py` measures the update both ways (README, Speed).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator

import numpy as np
import torch

FAST_PATH_AVAILABLE = all(
    (
        hasattr(torch, "_fused_adam_"),
        hasattr(torch.ops.aten, "tanh_backward"),
        hasattr(torch.ops.aten, "threshold_backward"),
    )
)
"""Whether this torch has the private APIs of the fast path (see the module docstring)."""
ROW_ALIGN = 64
"""Rows of the parameter tensor are padded to a multiple of this many floats (256 bytes: a whole
number of AVX-512 vectors, and of any narrower SIMD width)."""


def _flushing_denormals() -> bool:
    """Whether this thread flushes subnormal floats to zero now (a subnormal times one is zero)."""
    return bool(np.float32(1e-40) * np.float32(1.0) == 0.0)


@contextlib.contextmanager
def denormals_flushed() -> Iterator[None]:
    """Run the block with subnormal floats flushed to zero (`torch.set_flush_denormal`, this thread's
    FTZ/DAZ flags: torch, NumPy and MuJoCo alike), then restore what was set before. A no-op where
    the CPU cannot (`set_flush_denormal` returns False)."""
    if _flushing_denormals():
        yield
        return
    changed = torch.set_flush_denormal(True)
    try:
        yield
    finally:
        if changed:
            torch.set_flush_denormal(False)


def padded_width(n_params: int) -> int:
    """The row length that holds `n_params` parameters: the next multiple of `ROW_ALIGN`."""
    return -(-n_params // ROW_ALIGN) * ROW_ALIGN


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
        self.n_params = sum(i * o + o for i, o in zip(sizes[:-1], sizes[1:], strict=True))
        pad = torch.zeros(padded_width(self.n_params) - self.n_params)
        rows = []
        for g in generators:
            row = []
            for j, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
                bound = 3e-3 if j == len(sizes) - 2 else 1.0 / math.sqrt(fan_in)
                row.append(torch.empty(fan_out * fan_in).uniform_(-bound, bound, generator=g))
                row.append(torch.empty(fan_out).uniform_(-bound, bound, generator=g))
            rows.append(torch.cat([*row, pad]))
        # All parameters live in one (K, P) tensor, one row per agent (so Adam and the soft update
        # are a few ops on one tensor, and agent k is the row flat[k]); `params` are views into it:
        # W0, b0, W1, b1, ..., then the padding (zeros: their gradient is 0, so they stay 0).
        self._set_flat(torch.stack(rows))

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
            for shape in ((fan_out, fan_in), (1, fan_out)):
                n = math.prod(shape)
                views.append(flat[:, offset : offset + n].view(self.k, *shape))
                offset += n
        return views

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """Output `(K, B, out)` and the activations the backward pass needs."""
        acts = [x]
        for j in range(self.n_layers):
            if self.sizes[j + 1] == 1:
                # One output unit: as (W x^T)^T, which, unlike x W^T (a matrix-vector product),
                # rounds the same for each agent whatever K is (so a stacked agent equals itself alone).
                x = torch.baddbmm(self.params[2 * j + 1], self.params[2 * j], x.transpose(1, 2)).transpose(1, 2)
            else:
                x = torch.baddbmm(self.params[2 * j + 1], x, self._weights_t[j])
            if j < self.n_layers - 1:
                x = x.clamp_(min=0.0)  # ReLU
            acts.append(x)
        if self.tanh_output:  # acts[-2]: the pre-tanh output z; acts[-1]: tanh(z)
            x = torch.tanh(x)
            acts.append(x)
        return x, acts

    def apply(self, flat: torch.Tensor, x: torch.Tensor, pre_tanh: bool = False) -> torch.Tensor:
        """The forward pass with parameters `flat` (`(K, P)`, laid out like `self.flat`), in plain
        differentiable ops: the reference path, for autograd. Equals `forward` to float rounding.
        `pre_tanh`: return the output before the tanh (z, of which the output is tanh(z))."""
        params = self._views(flat)
        for j in range(self.n_layers):
            x = torch.baddbmm(params[2 * j + 1], x, params[2 * j].transpose(1, 2))
            if j < self.n_layers - 1:
                x = torch.relu(x)
        return torch.tanh(x) if self.tanh_output and not pre_tanh else x

    def forward_numpy(self, x: np.ndarray, rows: int | list[int] | None = None) -> np.ndarray:
        """The same forward pass in NumPy on the same memory, `(n, B, in)` float32 -> `(n, B, out)`,
        for acting: on one observation a torch call costs more than its arithmetic. `rows` picks the
        agents (an int: that one, n = 1; a list: those; None: all K). Agrees with `forward` to float
        rounding (tested)."""
        if rows is None:
            weights_t, params = self._numpy_t, self._numpy
        elif isinstance(rows, int):
            weights_t = [w[rows : rows + 1] for w in self._numpy_t]
            params = [p[rows : rows + 1] for p in self._numpy]
        else:
            weights_t = [w[rows] for w in self._numpy_t]
            params = [p[rows] for p in self._numpy]
        for j in range(self.n_layers):
            x = np.matmul(x, weights_t[j])
            x += params[2 * j + 1]
            if j < self.n_layers - 1:
                np.maximum(x, 0.0, out=x)
        if self.tanh_output:
            np.tanh(x, out=x)
        return x

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        return self.forward(x)[0]

    def backward(
        self,
        acts: list[torch.Tensor],
        grad_out: torch.Tensor,
        input_grad: bool = False,
        param_grad: bool = True,
        pre_tanh_grad: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """Gradient of sum(grad_out * output) for the parameters, as one tensor laid out like
        `flat` (`grad_views` splits it like `params`; it is reused by the next call), and with
        `input_grad` also for the input. `param_grad=False` skips the parameter gradients. With a
        tanh output, `pre_tanh_grad` (the shape of the output) is a gradient at the pre-tanh
        output z (`acts[-2]`) added to the one through the tanh: a loss term on z itself."""
        g = grad_out
        if self.tanh_output:
            g = torch.ops.aten.tanh_backward(g, acts[-1])  # g * (1 - tanh^2)
            if pre_tanh_grad is not None:
                g = g + pre_tanh_grad
        elif pre_tanh_grad is not None:
            raise ValueError("pre_tanh_grad needs a tanh output")
        if param_grad and self._grad is None:
            self._grad = torch.zeros_like(self.flat)  # the padding's gradient: 0, never written
            self._grad_views = self._views(self._grad)
        grad_in = None
        for j in range(self.n_layers - 1, -1, -1):
            if param_grad:
                if self.sizes[j + 1] == 1:  # sum over the batch of g * x: K-independent rounding, as above
                    torch.sum(g * acts[j], dim=1, keepdim=True, out=self._grad_views[2 * j])
                else:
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

    def _with_flat(self, flat: torch.Tensor) -> StackedMLP:
        other = object.__new__(StackedMLP)
        other.sizes, other.k, other.tanh_output = list(self.sizes), len(flat), self.tanh_output
        other.n_layers, other.n_params = self.n_layers, self.n_params
        other._set_flat(flat)
        return other

    def copy(self) -> StackedMLP:
        return self._with_flat(self.flat.clone())

    def select(self, index: torch.Tensor) -> StackedMLP:
        """A new stack of the agents (rows) in `index`, copied."""
        return self._with_flat(self.flat.index_select(0, index))

    def assign_rows(self, index: torch.Tensor, other: StackedMLP) -> None:
        """Copy the rows of `other` (a `select` of this stack) back into rows `index`, in place."""
        self.flat[index] = other.flat

    @staticmethod
    def stack(nets: list[StackedMLP]) -> StackedMLP:
        """One stack of the agents of `nets` (same sizes), copied, in order."""
        first = nets[0]
        if any(n.sizes != first.sizes or n.tanh_output != first.tanh_output for n in nets):
            raise ValueError("only networks of the same sizes and output can be stacked")
        return first._with_flat(torch.cat([n.flat for n in nets]))

    def soft_update_from(self, online: StackedMLP, tau: float) -> None:
        """self <- tau * online + (1 - tau) * self."""
        self.flat.lerp_(online.flat, tau)


class Adam:
    """Adam (Kingma and Ba 2015) for the `(K, P)` parameters of K agents, each row with its own step
    count; matches `torch.optim.Adam` (no weight decay, no amsgrad), whose fused CPU kernel does the
    arithmetic in one call for all K rows:

        m <- beta1 m + (1 - beta1) g,   v <- beta2 v + (1 - beta2) g^2,   t <- t + 1
        param <- param - lr * (m / (1 - beta1^t)) / (sqrt(v / (1 - beta2^t)) + eps)
    """

    def __init__(self, param: torch.Tensor, lr: float, betas=(0.9, 0.999), eps: float = 1e-8) -> None:
        if param.dim() != 2:
            raise ValueError(f"Adam expects (K, P) parameters, one row per agent, got shape {tuple(param.shape)}")
        self.lr, self.beta1, self.beta2, self.eps = lr, betas[0], betas[1], eps
        self._set_state(torch.zeros_like(param), torch.zeros_like(param), torch.zeros(len(param)))

    def _set_state(self, m: torch.Tensor, v: torch.Tensor, steps: torch.Tensor) -> None:
        self.m, self.v = m, v
        self.steps = steps.to(torch.float32)  # (K,): the fused kernel reads t from a tensor per row
        self._rows = (list(m.unbind(0)), list(v.unbind(0)), list(self.steps.unbind(0)))
        self._steps_changed()

    def _steps_changed(self) -> None:
        """Note whether all rows have the same step count (then one fused call serves them all); every
        write of `steps` other than `step`'s own increment must call this (`assign_rows`, `set_row`)."""
        self._first_step = self.steps[:1]  # a view: follows the in-place increments
        self._one_call = len(self.steps) == 1 or bool((self.steps == self.steps[0]).all())

    @staticmethod
    def stack(opts: list[Adam]) -> Adam:
        """One optimiser over the rows of `opts` (same hyperparameters), state copied, in order."""
        first = opts[0]
        if any((o.lr, o.beta1, o.beta2, o.eps) != (first.lr, first.beta1, first.beta2, first.eps) for o in opts):
            raise ValueError("only optimisers with the same hyperparameters can be stacked")
        return first._with_state(
            torch.cat([o.m for o in opts]), torch.cat([o.v for o in opts]), torch.cat([o.steps for o in opts])
        )

    def select(self, index: torch.Tensor) -> Adam:
        """The optimiser of the rows in `index`, state copied."""
        return self._with_state(self.m[index], self.v[index], self.steps[index])

    def _with_state(self, m: torch.Tensor, v: torch.Tensor, steps: torch.Tensor) -> Adam:
        other = object.__new__(Adam)
        other.lr, other.beta1, other.beta2, other.eps = self.lr, self.beta1, self.beta2, self.eps
        other._set_state(m, v, steps)
        return other

    @property
    def t(self) -> int:
        """The step count of agent 0 (the only agent of a `DDPG`)."""
        return int(self.steps[0])

    def assign_rows(self, index: torch.Tensor, other: Adam) -> None:
        """Copy the state of `other` (a `select` of this optimiser) back into rows `index`."""
        self.m[index], self.v[index], self.steps[index] = other.m, other.v, other.steps
        self._steps_changed()

    def set_row(self, k: int, m: torch.Tensor, v: torch.Tensor, t: int) -> None:
        """Row k's state from a checkpoint: m and v (the first `m.numel()` entries) and step count t."""
        self.m[k, : m.numel()].copy_(m)
        self.v[k, : v.numel()].copy_(v)
        self.steps[k] = float(t)
        self._steps_changed()

    def step(self, param: torch.Tensor, grad: torch.Tensor, fused: bool = FAST_PATH_AVAILABLE) -> None:
        """One Adam step on each row of `param`, in place: PyTorch's fused kernel, or (`fused=False`)
        the same formula in plain tensor ops."""
        self.steps += 1
        if not fused:
            self._plain_step(param, grad)
            return
        options = {"lr": self.lr, "beta1": self.beta1, "beta2": self.beta2, "eps": self.eps}
        options.update(weight_decay=0.0, amsgrad=False, maximize=False)
        if self._one_call:
            # One call for all rows (equal step counts): the same numbers as row by row, as the rows
            # are padded to whole SIMD vectors (module docstring).
            torch._fused_adam_([param], [grad], [self.m], [self.v], [], [self._first_step], **options)
            return
        m, v, steps = self._rows
        params, grads = self._param_rows(param, grad)
        torch._fused_adam_(params, grads, m, v, [], steps, **options)

    def _param_rows(self, param: torch.Tensor, grad: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """The row views of `param` and `grad`, kept while they are the same tensors over the same
        memory (a learner passes the same buffers every update): `unbind` is ~3% of an update at K = 10."""
        key = (id(param), param.data_ptr(), id(grad), grad.data_ptr())
        if getattr(self, "_param_key", None) != key:
            self._param_key = key
            self._param_views = (list(param.unbind(0)), list(grad.unbind(0)))
        return self._param_views

    def _plain_step(self, param: torch.Tensor, grad: torch.Tensor) -> None:
        """`torch.optim.Adam`'s arithmetic (its for-loop implementation), row by row at once."""
        self.m.lerp_(grad, 1.0 - self.beta1)
        self.v.mul_(self.beta2).addcmul_(grad, grad, value=1.0 - self.beta2)
        t = self.steps.unsqueeze(1)
        step_size = self.lr / (1.0 - self.beta1**t)
        denom = (self.v.sqrt() / (1.0 - self.beta2**t).sqrt()).add_(self.eps)
        param.addcdiv_(self.m * step_size, denom, value=-1.0)

    def state_dict(self) -> dict:
        """One agent's state (K = 1): its rows of m and v (as long as the parameter rows it was made
        for) and the integer step t. Checkpoints store m and v without the padding (`checkpoint`)."""
        if len(self.steps) != 1:
            raise ValueError("state_dict holds one agent; take rows of m, v and steps for a stack")
        return {"m": self.m[0].clone(), "v": self.v[0].clone(), "t": self.t}

    def load_state_dict(self, state: dict) -> None:
        m, v = state["m"], state["v"]
        if (
            not isinstance(m, torch.Tensor)
            or not isinstance(v, torch.Tensor)
            or m.numel() != self.m.numel()
            or v.numel() != self.v.numel()
            or len(self.steps) != 1
        ):
            raise ValueError("optimiser state does not fit the network")
        steps = torch.tensor([float(int(state["t"]))])
        self._set_state(m.reshape(self.m.shape).clone(), v.reshape(self.v.shape).clone(), steps)
