"""The hand-written backward pass and Adam against PyTorch's autograd and torch.optim.Adam."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vcep_mj.nets import (
    FAST_PATH_AVAILABLE,
    ROW_ALIGN,
    Adam,
    StackedMLP,
    _flushing_denormals,
    denormals_flushed,
    padded_width,
)


def _autograd_grads(net: StackedMLP, x: torch.Tensor, grad_out: torch.Tensor):
    params = [p.clone().requires_grad_() for p in net.params]
    xr = x.clone().requires_grad_()
    h = xr
    for j in range(net.n_layers):
        h = torch.baddbmm(params[2 * j + 1], h, params[2 * j].transpose(1, 2))
        if j < net.n_layers - 1:
            h = torch.relu(h)
    if net.tanh_output:
        h = torch.tanh(h)
    (h * grad_out).sum().backward()
    return [p.grad for p in params], xr.grad


def test_backward_matches_autograd():
    for tanh in (False, True):
        gens = [torch.Generator().manual_seed(s) for s in range(3)]
        net = StackedMLP([5, 16, 8, 2], gens, tanh_output=tanh)
        net.params[-1].add_(0.5)  # push outputs away from zero so tanh' matters
        x = torch.randn(3, 10, 5, generator=torch.Generator().manual_seed(9))
        grad_out = torch.randn(3, 10, 2, generator=torch.Generator().manual_seed(10))
        _, acts = net.forward(x)
        flat_grad, grad_in = net.backward(acts, grad_out, input_grad=True)
        grads = net.grad_views(flat_grad)
        ref, ref_in = _autograd_grads(net, x, grad_out)
        for g, r in zip(grads, ref, strict=True):
            torch.testing.assert_close(g, r, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(grad_in, ref_in, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("fused", [True, False])
def test_adam_matches_torch_optim(fused):
    if fused and not FAST_PATH_AVAILABLE:
        pytest.skip("this torch lacks torch._fused_adam_")
    ours = torch.randn(2, 15, generator=torch.Generator().manual_seed(0))  # two agents, one row each
    ref = ours.clone().requires_grad_()
    opt, ref_opt = Adam(ours, lr=1e-2), torch.optim.Adam([ref], lr=1e-2)
    for _ in range(20):
        grad = torch.randn_like(ours)
        opt.step(ours, grad, fused=fused)
        ref.grad = grad.clone()
        ref_opt.step()
    torch.testing.assert_close(ours, ref.detach(), rtol=1e-5, atol=1e-6)


def _actors_with_adam(k: int):
    """K stacked 64-64 actors with one Adam for all rows, and each row alone with its own Adam."""
    net = StackedMLP([6, 64, 64, 1], [torch.Generator().manual_seed(s) for s in range(k)], tanh_output=True)
    alone = [net.select(torch.tensor([i])) for i in range(k)]
    return net, Adam(net.flat, lr=1e-3), alone, [Adam(a.flat, lr=1e-3) for a in alone]


def _step_stacked_and_alone(net, stacked, alone, alone_opts, grad) -> None:
    """One Adam step of the stacked rows on `grad`, and of each row alone on its own copy."""
    stacked.step(net.flat, grad)
    for k, (a, opt) in enumerate(zip(alone, alone_opts, strict=True)):
        opt.step(a.flat, grad[k : k + 1].clone())


def test_one_adam_call_for_all_rows_rounds_as_each_row_alone():
    if not FAST_PATH_AVAILABLE:
        pytest.skip("this torch lacks torch._fused_adam_")
    # Rows padded to ROW_ALIGN floats: the stacked call and K calls on single rows agree bit for bit,
    # for a row length (4673: DDPG's 64-64 actor) that is no multiple of any SIMD width.
    net, stacked, alone, alone_opts = _actors_with_adam(5)
    assert net.n_params == 4673 and net.flat.shape == (5, padded_width(4673)) and net.flat.shape[1] % ROW_ALIGN == 0
    gen = torch.Generator().manual_seed(1)
    for _ in range(5):
        grad = torch.zeros_like(net.flat)
        grad[:, : net.n_params] = torch.randn(5, net.n_params, generator=gen)
        _step_stacked_and_alone(net, stacked, alone, alone_opts, grad)
    for k, a in enumerate(alone):
        assert torch.equal(net.flat[k], a.flat[0]) and torch.equal(stacked.v[k], alone_opts[k].v[0])
    assert not net.flat[:, net.n_params :].any()  # the padding stays zero


def test_adam_rows_at_different_step_counts_match_each_row_alone_with_reused_buffers():
    # Agents of a lockstep group start learning at different env steps, so their step counts differ
    # and Adam steps row by row (`_one_call` off) on views of `param` and `grad` that it keeps while
    # the learner passes the same buffers (filled in place), and rebuilds for a new grad buffer.
    if not FAST_PATH_AVAILABLE:
        pytest.skip("this torch lacks torch._fused_adam_")
    net, stacked, alone, alone_opts = _actors_with_adam(3)
    stacked.set_row(1, torch.zeros(0), torch.zeros(0), 7)  # row 1 is 7 steps ahead
    assert not stacked._one_call
    alone_opts[1].set_row(0, torch.zeros(0), torch.zeros(0), 7)
    gen = torch.Generator().manual_seed(2)
    grad = torch.zeros_like(net.flat)
    for i in range(6):
        if i == 3:
            grad = torch.zeros_like(net.flat)  # a new buffer: the kept views must not be used
        grad[:, : net.n_params] = torch.randn(3, net.n_params, generator=gen)
        _step_stacked_and_alone(net, stacked, alone, alone_opts, grad)
    for k, a in enumerate(alone):
        assert torch.equal(net.flat[k], a.flat[0]) and torch.equal(stacked.m[k], alone_opts[k].m[0])
    assert stacked.steps.tolist() == [6.0, 13.0, 6.0]


def test_reference_forward_is_differentiable_and_matches_fast_path():
    for tanh in (False, True):
        net = StackedMLP([5, 16, 8, 3], [torch.Generator().manual_seed(s) for s in range(2)], tanh_output=tanh)
        x = torch.randn(2, 7, 5, generator=torch.Generator().manual_seed(4))
        flat = net.flat.detach().requires_grad_()
        out = net.apply(flat, x)
        torch.testing.assert_close(out, net(x), rtol=1e-6, atol=1e-6)
        grad_out = torch.randn(2, 7, 3, generator=torch.Generator().manual_seed(5))
        (ref,) = torch.autograd.grad((out * grad_out).sum(), flat)
        fast, _ = net.backward(net.forward(x)[1], grad_out)
        torch.testing.assert_close(fast, ref, rtol=1e-5, atol=1e-6)


def test_agent_in_a_stack_equals_agent_alone():
    sizes = [6, 32, 32, 1]
    alone = StackedMLP(sizes, [torch.Generator().manual_seed(7)])
    stack = StackedMLP(sizes, [torch.Generator().manual_seed(s) for s in (3, 7, 11)])
    for a, s in zip(alone.params, stack.params, strict=True):
        assert torch.equal(a[0], s[1])
    x = torch.randn(1, 64, 6, generator=torch.Generator().manual_seed(0))
    xs = torch.cat([torch.randn(1, 64, 6), x, torch.randn(1, 64, 6)])
    # Same weights, same maths, and bit for bit the same result: one-output layers are computed as
    # W x^T so that a matrix-vector product does not round differently for K = 1 and K = 3
    # (tests/test_training.py checks the same for whole training runs).
    assert torch.equal(alone(x)[0], stack(xs)[1])


def test_numpy_forward_matches_torch_forward():
    for tanh in (False, True):
        net = StackedMLP([6, 64, 64, 1], [torch.Generator().manual_seed(s) for s in (1, 2)], tanh_output=tanh)
        x = torch.randn(2, 5, 6, generator=torch.Generator().manual_seed(3))
        out = net.forward_numpy(x.numpy().copy())
        torch.testing.assert_close(torch.from_numpy(out), net(x), rtol=1e-5, atol=1e-6)
        net.flat.add_(0.1)  # the NumPy views follow in-place changes of the parameters
        torch.testing.assert_close(torch.from_numpy(net.forward_numpy(x.numpy().copy())), net(x), rtol=1e-5, atol=1e-6)


def test_updates_flush_subnormals_and_restore_the_thread_state():
    """Adam's moments that decay below 1.2e-38 become zero inside an update (x86 arithmetic on
    subnormals is many times slower), and the caller's floats are left as they were."""
    tiny = torch.finfo(torch.float32).tiny
    sub = torch.tensor([tiny / 8])
    assert (sub * 1.0).item() > 0  # subnormals survive outside
    with denormals_flushed():
        if not _flushing_denormals():
            pytest.skip("this CPU cannot flush subnormals (torch.set_flush_denormal returned False)")
        assert (sub * 1.0).item() == 0.0
        with denormals_flushed():  # nested: the outer block stays flushed
            pass
        assert _flushing_denormals()
    assert not _flushing_denormals()
    assert (sub * 1.0).item() > 0

    from vcep_mj.config import Config
    from vcep_mj.ddpg import DDPG

    agent = DDPG(3, 1, Config(batch_size=4, learning_starts=0))
    rng = np.random.default_rng(0)
    for i in range(6):
        agent.store(
            0,
            rng.random(3, dtype=np.float32),
            np.array([0.1], np.float32),
            0.5,
            rng.random(3, dtype=np.float32),
            i == 5,
        )
    m = agent.nets.critic_opt.m
    padding = slice(agent.nets.critic.n_params, None)
    assert m[0, padding].numel() > 0  # the row padding: its gradient is always zero
    m.fill_(tiny / 8)  # as the moments of weights whose gradients stayed zero become
    assert agent.learn([0]) == [0]
    assert bool((m[0, padding] == 0).all()), "0.9 x a subnormal moment is flushed to zero"
    assert not _flushing_denormals()
