"""Several steps of a world of learners alone in one compiled call (the loop's fast lane).

Each step is what :meth:`bridge.sim.coupling.Coupling.step` does where nothing but the
learners moves (one policy, the paper's one kind, no walls, no cut-off): the collision
tally of the state at t (:func:`~bridge.model.contacts.overlapping_pairs`,
:func:`~bridge.model.contacts.tally_pairs`), the kernel (:func:`~bridge.model.kernels.step_serial`
or ``step_parallel``, handed in), the proof that the step is finite
(:func:`bridge.sim.divergence.proven_finite`'s two passes), the arrivals
(:func:`~bridge.model.metrics.arrived_into`) and the mean-loss row
(:func:`~bridge.model.metrics.column_means_into`): the same compiled functions on the same
arrays, so the same bits. Python's part of a step (``Coupling.step``) comes back once per
call, not once per step.

Beside the learners there may be bodies that move at constant velocity over the burst
(:data:`Drift`: SUMO's between its steps, :class:`bridge.sim.substeps.SubstepBackend`):
they enter the kernel's sums and the tally after the learners, at ``r + (k dt) v`` at the
k-th model step since their host step (at k = 0 where the host put them), as the
sub-step backend's snapshot has them.

A burst stops short of the first step that needs Python, leaving the state as it was at
that step's start, so that the caller runs it the ordinary way: an arrival (the world
stream draws a destination), a step not proven finite (the run's ``on_diverge`` decides),
or, beyond :data:`~bridge.model.contacts.BRUTE` learners, nobody within the contacts'
reach while the run's closest approach is farther
(:func:`~bridge.model.contacts.min_centre_distance` looks further with a k-d tree; up to
that many the burst runs its all-pairs search itself). A learner overlapping a drifting
body is tallied as the collision counter does (a person's contact apart).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from bridge.core import jit as aot
from bridge.core.jit import njit
from bridge.model import contacts, kernels, metrics
from bridge.model.kernels import all_finite
from bridge.model.neighbours import build_csr

#: why a burst stopped (its second result): ``steps`` done, or the next step needs Python
STOPS = ("steps", "arrival", "not finite", "far")
STEPS, ARRIVAL, NOT_FINITE, FAR = range(4)

#: the fixed buffers of a burst over the n learners then the m drifting bodies: the sizes
#: ``[n + m]``, the learner flags ``[n + m]`` (True, then False), arrivals scratch ``[n]``
#: bool, the mean-loss rows ``[steps, 4]``, the tallies ``[7]`` int64 (added to: events,
#: pair-steps, spawn pair-steps, then of learner-sensed pairs events and pair-steps, then of
#: those with a person the same), the arrival radius, the contacts' reach (the largest car
#: diagonal), whether every pair is a candidate (few bodies), every body's r, v and heading
#: at the current step (scratch ``[n + m, 2]``), the learners' velocity after each step
#: (``[steps, n, 2]``, written where it has rows), and which bodies are persons ``[n + m]``
Books = namedtuple(
    "Books",
    (
        "lengths", "widths", "learner", "arrived", "rows", "tallies", "radius", "reach",
        "every", "br", "bv", "bh", "velocities", "person",
    ),
)  # fmt: skip
#: the bodies that move at constant velocity beside the learners: where their host step
#: put them ``r [m, 2]``, their velocity ``v`` and heading ``[m, 2]``, the model steps ``k``
#: since that host step at the burst's first step, and one model step ``dt`` in the units
#: of v (positions at step k: ``r + (k dt) v``; at k = 0, r)
Drift = namedtuple("Drift", ("r", "v", "heading", "k", "dt"))
#: what the tally carries from step to step: the last step's overlapping pairs ``[q, 2]``
#: (sorted index pairs), the spawn pairs still in their first overlap (the same), and the
#: run's closest approach so far
Carry = namedtuple("Carry", ("pairs", "live", "min_distance"))


@njit(cache=True)
def _common(a, b):
    """The pairs in both ``[q, 2]`` sorted pair lists, sorted."""
    out = np.empty((min(a.shape[0], b.shape[0]), 2), np.int64)
    i = j = k = 0
    while i < a.shape[0] and j < b.shape[0]:
        if a[i, 0] == b[j, 0] and a[i, 1] == b[j, 1]:
            out[k, 0], out[k, 1] = a[i, 0], a[i, 1]
            i, j, k = i + 1, j + 1, k + 1
        elif a[i, 0] < b[j, 0] or (a[i, 0] == b[j, 0] and a[i, 1] < b[j, 1]):
            i += 1
        else:
            j += 1
    return out[:k].copy()


@njit(cache=True)
def _tally_step(r, hd, books, carry):
    """The collision tally of the bodies at t (``r``, ``hd`` ``[n + m, 2]``): ``(pairs,
    dmin, the counts to add, live spawn pairs)``, as
    :meth:`~bridge.model.contacts.CollisionCounter.update` counts them (the counts:
    learner events, pair-steps, learner-sensed events, pair-steps, with a person events,
    pair-steps; dmin: ``books.reach`` where no learner pair is within it)."""
    if books.every:
        offsets = neighbours = np.zeros(1, np.int64)
    else:
        offsets, neighbours = build_csr(r, r.shape[0], books.reach)
    pairs, dmin = contacts.overlapping_pairs(
        r, hd, books.lengths, books.widths, books.learner, offsets, neighbours, books.reach,
        books.every, True,
    )  # fmt: skip
    new, new_sensed, both, sensed = contacts.tally_pairs(pairs, carry.pairs, books.learner)
    person_events = person_steps = 0
    if sensed:
        person_events, person_steps = contacts.tally_persons(
            pairs, carry.pairs, books.learner, books.person
        )
    counts = (new, both, new_sensed, sensed, person_events, person_steps)
    return pairs, dmin, counts, _common(carry.live, pairs)


@njit(cache=True)
def _place(r, v, hd, drift, k, books):
    """Every body at model step ``k`` since the drift's host step into ``books.br``,
    ``bv``, ``bh``: the learners' ``r``, ``v``, ``hd`` ``[n, 2]``, then the drifting
    bodies (their velocity and heading at the burst's first step only: they do not
    change)."""
    n = r.shape[0]
    books.br[:n] = r
    books.bv[:n] = v
    books.bh[:n] = hd
    dt = k * drift.dt  # (as the sub-step backend's k eps)
    for i in range(drift.r.shape[0]):
        for c in range(2):
            # (no FMA: numba leaves a * b + c unfused without fastmath)
            books.br[n + i, c] = drift.r[i, c] + dt * drift.v[i, c] if k else drift.r[i, c]
            if k == drift.k:
                books.bv[n + i, c] = drift.v[i, c]
                books.bh[n + i, c] = drift.heading[i, c]


@njit(cache=True, error_model="numpy")
def _proven(out):
    """:func:`bridge.sim.divergence.proven_finite` of the learned policy: the quick fields
    (grad_norm for W), else the checked ones."""
    W, b, h, vn, rn, _, _, loss, gn = out
    if all_finite(loss, gn, b, h, vn, rn):
        return True
    return all_finite(loss, W.reshape(-1), b, h, vn, rn)


# Not cached: numba types the ``kernel`` argument by its dispatcher object, so each process
# writes a cache entry that no other reuses, and once the index holds entries of other
# processes numba fails to save a new one ("underlying object has vanished") and the run
# dies. The AOT build compiles the serial burst once, ahead of time.
@njit(error_model="numpy")
def run(net, spare, lrn, model, out, books, carry, drift, steps, kernel):
    """Up to ``steps`` steps of the learners ``lrn`` and the drifting bodies ``drift``.

    Args:
        net: ``(W, b, h)`` at t; spare: arrays of the same shapes, nobody else's (the
            steps write each new set into the other one).
        lrn: ``(r, v, heading, dest)`` ``[n, 2]``; r, v, heading are advanced in place.
        model: the kernel's :class:`~bridge.model.kernels.Model` as a tuple; out: the
            kernel's :class:`~bridge.model.kernels.Outputs` (its W, b, h ignored).
        books: :data:`Books`; carry: :data:`Carry` at t; drift: :data:`Drift` (m = 0:
            the learners alone).
        steps: at most this many; kernel: ``step_serial`` or ``step_parallel``.

    Returns:
        ``(steps done, why it stopped: an index of STOPS, the Carry's pairs, live pairs and
        closest approach after them)``: ``books.rows[:done]`` hold their mean-loss rows,
        ``books.tallies`` their counts added, and the parameters after them are in
        ``spare`` where ``done`` is odd, else in ``net``.
    """
    r, v, hd, dest = lrn
    _, _, _, vn, rn, hn, inp, loss, gn = out
    no_list = (np.zeros(1, np.int64), np.zeros(0, np.int64))  # (read with a cut-off only)
    done, why = 0, STEPS
    while done < steps:
        _place(r, v, hd, drift, drift.k + done, books)
        pairs, dmin, counts, live = _tally_step(books.br, books.bh, books, carry)
        if not dmin < books.reach:  # (as contacts(): none within reach is no distance)
            dmin = np.inf
            if carry.min_distance > books.reach:  # look further, as min_centre_distance
                if r.shape[0] > contacts.BRUTE:
                    why = FAR  # (a k-d tree, in Python)
                    break
                dmin = contacts.min_distance_brute(r)
        after = (spare[0], spare[1], spare[2], vn, rn, hn, inp, loss, gn)
        kernel(net, lrn, books.br, books.bv, no_list, model, after)
        if not _proven(after):
            why = NOT_FINITE
            break
        if metrics.arrived_into(rn, dest, books.radius, books.arrived):
            why = ARRIVAL
            break
        metrics.column_means_into(loss, books.rows[done])
        if done < books.velocities.shape[0]:
            books.velocities[done] = vn
        books.tallies[0] += counts[0]
        books.tallies[1] += counts[1]
        books.tallies[2] += live.shape[0]
        for c in range(4):
            books.tallies[3 + c] += counts[2 + c]
        carry = Carry(pairs, live, min(carry.min_distance, dmin))
        net, spare = spare, net
        r[:] = rn
        v[:] = vn
        hd[:] = hn
        done += 1
    return done, why, carry.pairs, carry.live, carry.min_distance


def outputs(n: int) -> tuple:
    """The kernel's output arrays of ``n`` learners that a burst writes (its v_next,
    r_next, heading_next ``[n, 2]``, inputs, loss ``[n, 4]``, grad_norm ``[n]``;
    float64), for :func:`advance` to reuse."""
    return tuple(np.empty((n, k)) for k in (2, 2, 2, 4, 4)) + (np.empty(n),)


def advance(net, spare, lrn, cfg, books: Books, carry: Carry, drift: Drift, steps: int,
            outs=None):  # fmt: skip
    """:func:`run` through the install's build where it has the step (the serial step of a
    float64 run, :func:`~bridge.model.kernels.has_built_step`), else JIT-compiled with the
    kernel :func:`~bridge.model.kernels.step_outputs` would pick for these bodies.

    Args:
        net, spare: ``(W, b, h)`` C-contiguous, as :func:`run`; lrn: ``(r, v, heading,
            dest)`` float64 C-contiguous ``[n, 2]`` (n >= 2); cfg: the
            :class:`~bridge.core.config.ModelConfig` (no cut-off, one kind).
        books, carry, drift, steps: as :func:`run`.
        outs: :func:`outputs` of these learners to write into (None: fresh ones).

    Returns:
        :func:`run`'s result.
    """
    n = lrn[0].shape[0]
    outs = outputs(n) if outs is None else outs
    model = kernels.model_of(cfg, False, math.inf)
    serial = n * books.br.shape[0] < kernels.PARALLEL_PAIRS  # (as step_outputs decides)
    if serial and kernels.has_built_step(cfg):
        built = aot.compiled().burst
        return built(*net, *spare, *lrn, *model, *outs, *books, *carry, *drift, steps)
    if isinstance(kernels.step_serial, aot.Jit):  # (numba types a dispatcher, not a Jit)
        aot.load()  # (every Jit of bridge's modules, both kernels among them)
    kernel = kernels.step_serial if serial else kernels.step_parallel
    aot.announce([run, kernel])
    return run(net, spare, lrn, tuple(model), (*spare, *outs), books, carry, drift, steps, kernel)


#: no drifting body (a burst of learners alone)
ALONE = Drift(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), 0, 0.0)
