"""The loss and the four-stage online learning step of MODEL.md, batched over particles.

All learning particles update in parallel from the same snapshot at t. Particle alpha's
loss depends on alpha's parameters alone, so one backward pass of sum_alpha H_alpha gives
every particle its own exact gradient.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from bridge.core.config import ModelConfig
from bridge.core.errors import ConfigError
from bridge.model import kernels
from bridge.model.equations import uses_kinds
from bridge.model.invariants import (
    BodyKinds,
    activation_invariants,
    interaction_terms,
    safe_norm,
)
from bridge.model.kinematics import estimate_others, heading_of, integrate
from bridge.model.network import forward, transform_inputs, velocity_activation

if TYPE_CHECKING:  # torch is imported inside the functions: the compiled path never loads it
    from torch import Tensor


@dataclass(frozen=True)
class StepInput:
    """Snapshot at time t (torch tensors, one dtype and device).

    Attributes:
        W: ``[n, 26, 28]`` weights; b: ``[n, 26]`` biases; h: ``[n, 24]`` hidden state.
        r, v, heading, dest: ``[n, 2]`` learning particles.
        sensed_r, sensed_v: ``[k, 2]`` other sensed bodies (they enter the beta sums but
            do not learn); k may be 0.
        sensed_kind: ``[k]`` int, each sensed body's code of
            :data:`bridge.core.config.KINDS`; None: all cars.
        walls: ``[w, 4]`` wall segments (x0, y0, x1, y1); None: none (MODEL.md section 15).
    """

    W: Tensor
    b: Tensor
    h: Tensor
    r: Tensor
    v: Tensor
    heading: Tensor
    dest: Tensor
    sensed_r: Tensor
    sensed_v: Tensor
    sensed_kind: Tensor | None = None
    walls: Tensor | None = None

    def map_arrays(self, how) -> StepInput:
        """This snapshot with ``how`` applied to every field that is not None (a
        conversion: ``torch.as_tensor``, ``lambda a: a.numpy()``, ...)."""
        fields = dataclasses.fields(self)
        given = {f.name: getattr(self, f.name) for f in fields}
        return StepInput(**{k: None if a is None else how(a) for k, a in given.items()})


@dataclass(frozen=True)
class StepOutput:
    """What one step computed.

    Attributes:
        W, b: updated parameters; h: hidden state h_t to carry.
        v_next, r_next, heading_next: ``[n, 2]`` state at t + eps.
        inputs: ``[n, 4]`` invariants x(t) (before any input transform).
        loss: ``[n, 4]`` (H, phi0, phi1, phi2) of the first forward pass.
        grad_norm: ``[n]`` 2-norm of each particle's gradient (before clipping); the
            compiled kernel makes it NaN where the new W or b is not finite.
    """

    W: Tensor
    b: Tensor
    h: Tensor
    v_next: Tensor
    r_next: Tensor
    heading_next: Tensor
    inputs: Tensor
    loss: Tensor
    grad_norm: Tensor


def bodies(s: StepInput) -> tuple[Tensor, Tensor]:
    """Every body the particles sense at t, learning particles first: ``[m, 2]`` each."""
    import torch

    return torch.cat((s.r, s.sensed_r)), torch.cat((s.v, s.sensed_v))


def kinds_of(s: StepInput, cfg: ModelConfig) -> BodyKinds | None:
    """The kinds path's :class:`~bridge.model.invariants.BodyKinds` of a snapshot, or None
    for the paper's one kind (``cfg.one_kind`` and no wall): MODEL.md section 15."""
    import torch

    if not uses_kinds(cfg, s.walls):
        return None
    walls = s.walls if s.walls is not None and len(s.walls) else None
    own = torch.zeros(s.r.shape[0], dtype=torch.long, device=s.r.device)
    others = s.sensed_kind
    if others is None:
        others = torch.zeros(s.sensed_r.shape[0], dtype=torch.long, device=s.r.device)
    return BodyKinds(torch.cat((own, others.long())), cfg.kind_table, walls)


def loss_terms(u: Tensor, s: StepInput, cfg: ModelConfig) -> Tensor:
    """H_alpha and its terms at the estimated next state (MODEL.md).

    rho_alpha = r + eps/2 (v + u); the others' estimates (order 0 or 1) carry no gradient.

    Args:
        u: ``[n, 2]`` the network's v(t + eps), carrying gradient.

    Returns:
        ``[n, 4]`` columns (H, phi0, phi1, phi2).
    """
    import torch

    rho = integrate(s.r, s.v, u, cfg.eps)
    body_r, body_v = bodies(s)
    body_rho, body_u = estimate_others(body_r, body_v, cfg.eps, cfg.order)
    u_rel = u / cfg.v_max
    to = rho - s.dest
    phi0 = (u_rel * to).sum(-1) / safe_norm(to, cfg.distance_floor) + torch.rsqrt(
        1.0 - (u_rel * u_rel).sum(-1)
    )
    phi1, phi2 = interaction_terms(
        rho,
        u,
        body_rho,
        body_u,
        cfg.lambda1,
        cfg.lambda2,
        cfg.distance_floor,
        cfg.cutoff,
        cfg.extent,
        kinds_of(s, cfg),
    )
    return torch.stack((phi0 + phi1 + phi2, phi0, phi1, phi2), dim=-1)


def network_velocity(
    W: Tensor, b: Tensor, x_net: Tensor, s: StepInput, cfg: ModelConfig
) -> tuple[Tensor, Tensor]:
    """Forward pass: ``(v(t + eps) [n, 2], h_t [n, 24])``."""
    w, h = forward(W, b, x_net, s.h, cfg.recurrence, cfg.settle_steps)
    return velocity_activation(w, s.heading, cfg.v_max, cfg.speed_floor), h


def clip_gradients(gW: Tensor, gb: Tensor, clip: float | None) -> tuple[Tensor, Tensor, Tensor]:
    """Per particle, scale a gradient of 2-norm above ``clip`` down to ``clip``.

    Returns:
        ``(gW, gb, norm [n])`` with norm measured before clipping.
    """
    import torch

    norm = torch.sqrt((gW * gW).sum((1, 2)) + (gb * gb).sum(1))
    if clip is None:
        return gW, gb, norm
    scale = torch.clamp(clip / torch.clamp(norm, min=torch.finfo(norm.dtype).tiny), max=1.0)
    return gW * scale[:, None, None], gb * scale[:, None], norm


def gradients(s: StepInput, x_net: Tensor, cfg: ModelConfig) -> tuple[Tensor, Tensor, Tensor]:
    """Steps 2 and 3 of MODEL.md up to the update: pass 1 (the forward pass with the
    parameters at t), the loss at the estimated next state and each particle's gradient
    dH_alpha/dQ_alpha. (Pass 2 is the forward pass with the updated parameters, step 4.)

    Reference implementation through torch.autograd of sum_alpha H_alpha.

    Returns:
        ``(loss [n, 4], dW [n, 26, 28], db [n, 26])``.
    """
    import torch

    with torch.enable_grad():
        W = s.W.detach().requires_grad_(True)
        b = s.b.detach().requires_grad_(True)
        u, _ = network_velocity(W, b, x_net, s, cfg)
        terms = loss_terms(u, s, cfg)
        gW, gb = torch.autograd.grad(terms[:, 0].sum(), (W, b))
    return terms.detach(), gW, gb


def step(s: StepInput, cfg: ModelConfig) -> StepOutput:
    """One step of MODEL.md for every learning particle.

    1. x from the state at t; 2. forward pass and loss at the estimated next state;
    3. Q <- Q - eta dH/dQ per particle (2 and 3 ``cfg.grad_steps`` times, each from the
    parameters the last one left, with the same x and h_{t-1}; the loss and gradient norm
    reported are the first's); 4. forward again with the new Q, the same x and the same
    h_{t-1}; integrate r and carry h_t.
    """
    body_r, body_v = bodies(s)
    x = activation_invariants(
        s.r,
        s.v,
        s.dest,
        body_r,
        body_v,
        cfg.lambda1,
        cfg.lambda2,
        cfg.distance_floor,
        cfg.cutoff,
        cfg.extent,
        kinds_of(s, cfg),
    )
    x_net = transform_inputs(x, cfg.inputs)
    W, b = s.W, s.b
    for k in range(cfg.grad_steps):
        at = s if k == 0 else dataclasses.replace(s, W=W, b=b)
        terms, gW, gb = gradients(at, x_net, cfg)
        gW, gb, norm = clip_gradients(gW, gb, cfg.grad_clip)
        if k == 0:
            loss, gnorm = terms, norm
        W = W - cfg.eta * gW
        b = b - cfg.eta * gb
    v_next, h = network_velocity(W, b, x_net, s, cfg)
    return StepOutput(
        W=W,
        b=b,
        h=h,
        v_next=v_next,
        r_next=integrate(s.r, s.v, v_next, cfg.eps),
        heading_next=heading_of(v_next, s.heading),
        inputs=x,
        loss=loss,
        grad_norm=gnorm,
    )


def step_arrays(
    s: StepInput, cfg: ModelConfig, neighbours=None, key=None, buffers=None
) -> StepOutput:
    """:func:`step` on numpy arrays through the configured kernel; numpy out.

    ``numba`` runs :func:`bridge.model.kernels.step_outputs`, a second implementation of the
    same equations with a hand-derived backward pass (its tests compare it with this module's
    autograd reference, equation by equation and on whole steps to 1e-10 relative: see
    that module's docstring for which inputs); ``torch`` runs :func:`step` on
    ``cfg.device``.
    """
    if cfg.resolved_kernel == "numba":
        return StepOutput(
            *kernels.step_outputs(
                s.W,
                s.b,
                s.h,
                s.r,
                s.v,
                s.heading,
                s.dest,
                s.sensed_r,
                s.sensed_v,
                cfg,
                neighbours,
                key,
                buffers,
                s.sensed_kind,
                s.walls,
            )
        )
    import torch

    dtype = torch.float64 if cfg.dtype == "float64" else torch.float32
    dev = torch.device(cfg.device)

    def t(name):
        a = getattr(s, name)
        if a is None:
            return None
        kind = torch.long if name == "sensed_kind" else dtype
        return torch.as_tensor(np.ascontiguousarray(a), dtype=kind, device=dev).reshape(a.shape)

    ts = StepInput(**{f.name: t(f.name) for f in dataclasses.fields(s)})
    with torch.no_grad():
        out = step(ts, cfg)
    return StepOutput(
        **{f.name: getattr(out, f.name).detach().cpu().numpy() for f in dataclasses.fields(out)}
    )


def check_device(device: str) -> None:
    """Refuse, before a run writes anything, a torch device this machine cannot run on.

    Raises:
        ConfigError: for a name torch does not know (``"gpu"``) or a device it cannot
            allocate on here (``"cuda"`` with a CPU-only torch, ``"cuda:3"`` on one GPU).
    """
    import torch

    try:
        torch.zeros(1, device=torch.device(device))
    except (AssertionError, RuntimeError, ValueError) as e:
        said = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ConfigError(f"device {device!r} cannot run torch here: {said}") from None
