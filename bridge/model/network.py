"""The "unconstrained" network of MODEL.md: 4 inputs + 24 hidden senders, 24 hidden + 2
output receivers, W ``[n, 26, 28]`` and b ``[n, 26]`` per particle (754 parameters).

Receivers are ordered (24 hidden, 2 outputs); senders (4 inputs, 24 hidden).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # torch is imported inside the functions: the compiled path never loads it
    from torch import Tensor


N_INPUTS = 4
N_HIDDEN = 24
N_OUTPUTS = 2
N_SENDERS = N_INPUTS + N_HIDDEN  # 28
N_RECEIVERS = N_HIDDEN + N_OUTPUTS  # 26
N_PARAMETERS = N_RECEIVERS * N_SENDERS + N_RECEIVERS  # 754
INIT_STD = 0.1
# Below this squared norm z/|z| is taken as the local forward direction (MODEL.md).
Z_TINY = 1e-30


def init_parameters(rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Fresh networks: W, b ~ Normal(0, 0.1^2).

    Args:
        rng: the network stream of the run.
        count: how many networks.

    Returns:
        ``(W [count, 26, 28], b [count, 26])`` float64.
    """
    w = rng.normal(0.0, INIT_STD, size=(count, N_RECEIVERS, N_SENDERS))
    b = rng.normal(0.0, INIT_STD, size=(count, N_RECEIVERS))
    return w, b


def trainable_mask(recurrence: str, settle_steps: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Which parameters a one-step gradient can reach in each recurrence mode.

    The loss of a step depends on this step's outputs w only, so a parameter learns only
    if it lies on a path to w (the ReLU masks of a given step can remove more: these are
    upper bounds, reached over enough inputs; tests check them against autograd):

    - ``elman``: all 754 (the hidden rows feed this step's outputs; W_hh sees h_{t-1}).
    - ``sync``: the 2 output rows only, 58 (the hidden rows' update reaches w next step).
    - ``settle-1``: the output rows' input columns and biases, 10 (h = 0 when w is read).
    - ``settle-2``: the output rows (58) plus the hidden rows' input columns and biases
      (120), 178: W_hh multiplies h = 0 in the first update, whose output the second
      update's outputs read.
    - ``settle-K``, K >= 3: all 754.

    Args:
        recurrence: ``elman``, ``sync`` or ``settle-K``.
        settle_steps: K of ``settle-K`` (ignored otherwise).

    Returns:
        ``(W [26, 28], b [26])`` bool masks.
    """
    W = np.zeros((N_RECEIVERS, N_SENDERS), dtype=bool)
    b = np.zeros(N_RECEIVERS, dtype=bool)
    out, hid = slice(N_HIDDEN, None), slice(None, N_HIDDEN)
    if recurrence == "elman":
        W[:], b[:] = True, True
    elif recurrence == "sync":
        W[out], b[out] = True, True
    elif settle_steps >= 1:
        W[out, : N_SENDERS if settle_steps >= 2 else N_INPUTS] = True
        b[out] = True
        if settle_steps >= 2:
            W[hid, : N_SENDERS if settle_steps >= 3 else N_INPUTS] = True
            b[hid] = True
    else:
        raise ValueError(f"unknown recurrence {recurrence!r}")
    return W, b


def trainable_parameters(recurrence: str, settle_steps: int = 0) -> int:
    """How many of the 754 parameters a one-step gradient can reach (see
    :func:`trainable_mask`): elman 754, sync 58, settle-1 10, settle-2 178, settle-K>=3 754."""
    W, b = trainable_mask(recurrence, settle_steps)
    return int(W.sum() + b.sum())


def transform_inputs(x: Tensor, mode: str) -> Tensor:
    """What the network sees of x: ``raw`` (the paper) or ``log1p`` (sign(phi) log(1+|phi|)
    on phi1 and phi2 only).

    Args:
        x: ``[n, 4]``.
    """
    import torch

    if mode == "raw":
        return x
    head = torch.sign(x[:, :2]) * torch.log1p(torch.abs(x[:, :2]))
    return torch.cat((head, x[:, 2:]), dim=-1)


def _receive(W: Tensor, b: Tensor, x: Tensor, h: Tensor) -> Tensor:
    """One synchronous update of all receivers: W (x, h) + b, ``[n, 26]``."""
    import torch

    s = torch.cat((x, h), dim=-1)
    return torch.einsum("nij,nj->ni", W, s) + b


def forward(
    W: Tensor, b: Tensor, x: Tensor, h_prev: Tensor, recurrence: str, settle_steps: int = 0
) -> tuple[Tensor, Tensor]:
    """Output pre-activations w and the hidden state to carry.

    Modes (MODEL.md):
        ``elman``: h = ReLU(W_hx x + W_hh h_prev + b_h); w = W_ox x + W_oh h + b_o.
        ``sync``: one synchronous update of all neurons from (x, h_prev).
        ``settle-K``: K synchronous updates from h = 0; nothing carried (returns zeros).

    The modes do not train the same parameters under the one-step gradient of MODEL.md:
    elman 754, sync 58, settle-1 10, settle-2 at most 178, settle-K>=3 754
    (:func:`trainable_mask`).

    Args:
        W: ``[n, 26, 28]``; b: ``[n, 26]``.
        x: ``[n, 4]`` network inputs.
        h_prev: ``[n, 24]`` hidden state of the previous step.

    Returns:
        ``(w [n, 2], h [n, 24])``.
    """
    import torch

    if recurrence == "elman":
        hid = torch.relu(_receive(W[:, :N_HIDDEN], b[:, :N_HIDDEN], x, h_prev))
        w = _receive(W[:, N_HIDDEN:], b[:, N_HIDDEN:], x, hid)
        return w, hid
    if recurrence == "sync":
        y = _receive(W, b, x, h_prev)
        return y[:, N_HIDDEN:], torch.relu(y[:, :N_HIDDEN])
    if settle_steps < 1:
        raise ValueError(f"unknown recurrence {recurrence!r}")
    hid = torch.zeros_like(h_prev)
    for _ in range(settle_steps):
        y = _receive(W, b, x, hid)
        hid = torch.relu(y[:, :N_HIDDEN])
    return y[:, N_HIDDEN:], torch.zeros_like(h_prev)


def rotate(heading: Tensor, local: Tensor) -> Tensor:
    """Rot(o) applied to a particle-frame vector (local x along the heading o).

    Args:
        heading: ``[n, 2]`` unit vectors.
        local: ``[n, 2]``.

    Returns:
        ``[n, 2]`` in the global frame.
    """
    import torch

    c, s = heading[:, 0], heading[:, 1]
    a, d = local[:, 0], local[:, 1]
    return torch.stack((c * a - s * d, s * a + c * d), dim=-1)


SIGMA_MAX = 1.0 / (1.0 + math.exp(-math.sqrt(2.0)))  # sigma(sqrt 2): |z| <= sqrt 2


#: relative distance from the top speed sigma(sqrt 2) v_max below which a speed counts as
#: saturated: |z| = sqrt 2 to about 5e-9, so tanh's slope 1 - z_i^2 at each output is below
#: about 2e-8
SATURATION_TOLERANCE = 1e-9


def saturated(v: np.ndarray, v_max: float = 1.0) -> np.ndarray:
    """Whether each velocity ``[n, 2]`` comes from a saturated output layer: ``[n]`` bool.

    The speed v_max S(sigma(|z|)) reaches its top sigma(sqrt 2) v_max (with any speed
    floor) only at |z| = sqrt 2, where both outputs z = (tanh(w1/5), tanh(w2/5)) are at
    +-1; e = z/|z| then points 45 or 135 degrees off the heading, so the heading turns by
    that angle every step and the car circles in place, and tanh's slope leaves the outputs
    almost no gradient (MODEL.md section 4). A speed within :data:`SATURATION_TOLERANCE`
    (relative) of the top counts.
    """
    v = np.asarray(v, dtype=np.float64).reshape(-1, 2)
    top = SIGMA_MAX * v_max
    return np.abs(np.hypot(v[:, 0], v[:, 1]) - top) <= SATURATION_TOLERANCE * top


def speed_slope(speed_floor: float) -> float:
    """The slope k of :func:`speed_of` (the compiled kernel takes it as a number)."""
    return (SIGMA_MAX - speed_floor) / (SIGMA_MAX - 0.5)


def speed_of(sig: Tensor, speed_floor: float) -> Tensor:
    """The speed (share of v_max) from sigma(|z|): sigma itself at the paper's floor 0.5,
    else sigma's range [0.5, sigma(sqrt 2)] mapped affinely onto [speed_floor, sigma(sqrt 2)]:
    speed_floor + (sigma - 1/2) k with k = :func:`speed_slope`.
    """
    if speed_floor == 0.5:
        return sig
    return speed_floor + (sig - 0.5) * speed_slope(speed_floor)


def velocity_activation(
    w: Tensor, heading: Tensor, v_max: float, speed_floor: float = 0.5
) -> Tensor:
    """v = v_max Rot(o) sigma(|z|) z/|z| with z = tanh(w/5) (MODEL.md).

    At |z| = 0, z/|z| is the local forward direction (1, 0), with zero gradient. With
    ``speed_floor`` below 0.5 (an option) sigma(|z|) is replaced by :func:`speed_of`.

    Args:
        w: ``[n, 2]`` output pre-activations.
        heading: ``[n, 2]`` unit heading o(t).
        v_max: maximum speed.
        speed_floor: the slowest speed as a share of v_max (0.5: the paper).

    Returns:
        ``[n, 2]`` velocity in the global frame; speed in [speed_floor, sigma(sqrt 2)] v_max.
    """
    import torch

    z = torch.tanh(w / 5.0)
    n2 = (z * z).sum(-1)
    small = n2 < Z_TINY
    norm = torch.sqrt(torch.clamp(n2, min=Z_TINY))
    forward_dir = torch.zeros_like(z)
    forward_dir[:, 0] = 1.0
    unit = torch.where(small[:, None], forward_dir, z / norm[:, None])
    return v_max * rotate(heading, speed_of(torch.sigmoid(norm), speed_floor)[:, None] * unit)
