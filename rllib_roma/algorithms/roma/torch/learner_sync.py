"""Keeps several learners (``num_learners > 1``) identical, without torch's DDP wrapper.

Why not RLlib's way: `TorchLearner` wraps every module in `TorchDDPRLModule` (ray 2.60),
whose gradient all-reduce hooks fire only on ``loss.backward()`` through the wrapper's
own ``forward``. RoMA's losses run through the joint multi-module methods (one batched pass
for all agents) and differentiate with `torch.autograd.grad` (so that a frozen parameter
never gets a ``.grad``): DDP would never reduce a gradient, and the wrapper hides the
modules' attributes (the v0.4 crash, ``'TorchDDPRLModule' object has no attribute
'target_policy'``). Instead, with the process group RLlib's learner group sets up (gloo on
CPU, nccl on GPU):

* `broadcast_modules`: the first learner's parameters and buffers to every learner — after
  the build (as DDP's constructor does) and after each roster change (a new module's
  random start, a baseline's re-initialised encoders);
* `all_reduce_gradients`: every learner's gradients averaged (DDP's mean over learners) in
  one flat collective; a parameter no learner has a gradient for keeps ``None`` (Adam then
  skips it, as with one learner), so a frozen or absent agent never steps.
"""

from __future__ import annotations

import torch
import torch.distributed as dist


def world_size() -> int:
    """Learners in the process group (1 without one)."""
    return dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1


@torch.no_grad()
def broadcast_modules(modules) -> int:
    """Every tensor of each module's state (parameters and buffers, in state-dict order)
    := the first learner's. Every learner must call it with the same modules. Returns the
    bytes broadcast (0 without a process group)."""
    if world_size() == 1:
        return 0
    sent = 0
    for module in modules:
        for tensor in module.state_dict(keep_vars=True).values():
            data = tensor.data if isinstance(tensor, torch.nn.Parameter) else tensor
            dist.broadcast(data, src=0)
            sent += data.numel() * data.element_size()
    return sent


@torch.no_grad()
def all_reduce_gradients(params, grads: dict) -> dict:
    """``grads`` ({param: gradient}, ``None``/absent: no gradient here) averaged over the
    learners, for ``params`` — the same parameters in the same order on every learner
    (``(key, param)`` pairs; the keys are only for that order). Returns {param: mean
    gradient} for every parameter at least one learner had a gradient for."""
    n = world_size()
    if n == 1:
        return grads
    ordered = [p for _, p in sorted(params, key=lambda kp: kp[0])]
    if not ordered:
        return grads
    device = ordered[0].device
    has = torch.tensor([float(grads.get(p) is not None) for p in ordered], device=device)
    flat = torch.cat([grads[p].reshape(-1).float() if grads.get(p) is not None
                      else torch.zeros(p.numel(), device=device) for p in ordered] + [has])
    dist.all_reduce(flat, op=dist.ReduceOp.SUM)
    counts = flat[-len(ordered):]
    out, offset = {}, 0
    for p, count in zip(ordered, counts, strict=True):
        size = p.numel()
        if count > 0:
            out[p] = (flat[offset:offset + size] / n).view_as(p).to(p.dtype)
        offset += size
    return out
