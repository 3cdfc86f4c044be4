"""The loop's fast lane: several steps in one compiled call where nothing needs Python.

Where nothing but the learners moves, or bodies the backend moves at constant velocity
(no other sensed body, nobody pending or leaving, no FCD frame, evaluation, wall or route
in the steps ahead) and one policy that offers an array entry point (``burst``: the
learned model's :func:`bridge.model.burst.advance`) drives them all,
:meth:`Coupling.advance` hands that entry point the loop's own buffers (the state's
arrays, the spare network set, the collision tally's carry) and takes as many steps as it
can in one call: the same bits as :meth:`Coupling.step` one by one (tested), without its
per-step objects. A step that needs Python (an arrival, a step not proven finite, a
closest approach to look for further among more than 256 learners) ends the burst;
``Coupling.step`` takes it.

A backend says how many steps ahead are quiet (``quiet_steps``) and takes them
(``skip``): the standalone world as many as the lane asks for, SUMO one (a SUMO step
between model steps: the lane's step is one compiled call between libsumo's calls). A
backend with sensed bodies in quiet steps says how they move (``drift()``, a
:data:`~bridge.model.burst.Drift`) and takes the steps with the learners' state after them
and their velocity after each (``take``): the sub-step backend, whose SUMO bodies move at
their velocity between SUMO's steps, up to and including the sub-step that writes to SUMO.
The burst's fixed buffers are kept on the coupling while its bodies stay the same, so a
one-step burst costs little more than its compiled call. A burst ends before the next
step the trace keeps a row of; that step is a burst of its own, whose row the lane
writes.
"""

from __future__ import annotations

import numpy as np

from bridge.model import burst, contacts

#: at most this many steps in one burst (its mean-loss rows ``[steps, 4]`` are allocated
#: before it runs)
MOST = 1000


def _open(c, limit: int):
    """``(policy, snapshot, steps)``, the lane's policy and at most how many steps it may
    take now; None where the next step needs :meth:`Coupling.step`."""
    quiet = getattr(c.backend, "quiet_steps", None)
    if quiet is None or c.evaluation is not None or c.walls is not None:
        return None
    if c.goals.router is not None or c._restored is not None:
        return None
    steps = quiet(min(limit, MOST))
    if c.trace is not None:  # up to the next step it keeps a row of; that one alone
        steps = min(steps, -c.step_index % c.trace.every or 1)
    if steps < 1:
        return None
    snap = c.backend.read()
    lr, s, collisions = snap.learners, snap.sensed, c.metrics.collisions
    if len(lr) < 2 or not collisions.counted:
        return None
    if not c._slots_cached(lr.ids) or not c._slot_cache[3]:  # every slot, in slot order
        return None
    drift = burst.ALONE
    if len(s):
        offered = getattr(c.backend, "drift", None)
        if offered is None or (drift := offered()) is None:
            return None
    groups, _ = c._groups(lr.ids)
    pol = groups[0][0]
    if groups[0][1] is not None or not getattr(pol, "bursts", False):
        return None
    return pol, snap, steps, drift


def run(c, limit: int) -> tuple[int, int, np.ndarray] | None:
    """Up to ``limit`` steps of the :class:`~bridge.sim.coupling.Coupling` ``c`` (which
    imports this module) in one burst: ``(steps taken, why it stopped: an
    index of burst.STOPS, their mean-loss rows [k, 4])``, the rows in ``c.metrics`` too;
    None where the lane is closed for the next step."""
    opened = _open(c, limit)
    if opened is None:
        return None
    pol, snap, steps, drift = opened
    lr, pop = snap.learners, c._pop
    collisions = c.metrics.collisions
    spare = c._buffers()
    net = (pop.W, pop.b, pop.h)
    if not c._owned:  # the population's set was handed out: the burst writes into copies
        net = tuple(a.copy() for a in net)
    n = len(lr)
    take = getattr(c.backend, "take", None)
    books, outs = _kept(c, lr, snap.sensed, take is not None)
    ids = np.concatenate((lr.ids, snap.sensed.ids)) if len(snap.sensed) else lr.ids
    before, live = collisions.pairs_in(ids), collisions.live_pairs(ids)
    carry = burst.Carry(before, live, collisions.min_distance)
    lrn = (lr.r, lr.v, lr.heading, np.ascontiguousarray(pop.dest))
    row = c.trace is not None and c.step_index % c.trace.every == 0
    if row:  # the trace row's state at t: the burst advances lrn in place
        at_t = lr.r.copy(), lr.v.copy(), lr.heading.copy()
    done, why, pairs, live, closest = pol.burst(net, spare, lrn, books, carry, drift, steps, outs)
    if not done:
        c._spare = spare
        return 0, why, books.rows[:0]
    # the other set is the coupling's alone: its own population's, copies, or the spare
    final, c._spare = (spare, net) if done % 2 else (net, spare)
    c._set_population(type(pop)(pop.ids, pop.alive, *final, pop.dest, pop.dest_step), owned=True)
    rows = books.rows[:done].copy()  # (the buffer is the next burst's)
    c.metrics.record_rows(rows, n)
    collisions.absorb(books.tallies, ids, pairs, live, closest)
    if row:  # (a burst ends short of an arrival: nobody arrived in its one step)
        c.trace.write(c.step_index, lr.ids, *at_t, pop.dest, outs[3], outs[4], np.zeros(n, bool))
    if take is None:
        c.backend.write(lr.ids, lr.r, lr.v, lr.heading)
        c.backend.skip(done)
    else:
        take(done, lr.ids, lr.r, lr.v, lr.heading, books.velocities[:done])
    c.step_index += done - 1
    c._tag_losses()  # at the last step's index: the host's step (SUMO) may take learners
    c.step_index += 1
    return done, why, rows


def _kept(c, lr, s, velocities: bool) -> tuple:
    """``(books, outs)``: a burst's fixed :data:`~bridge.model.burst.Books` (tallies
    zeroed) and the kernel's output arrays for the learners ``lr`` and the sensed bodies
    ``s`` (``velocities``: with room for the learners' velocity after each step), kept on
    the coupling while the learners' ids are the same array (a backend keeps their sizes
    with it); the parts of the sensed bodies while they are the same bodies."""
    kept = c._lane_kept
    if kept is not None and kept[0] is lr.ids:
        books, outs = kept[2], kept[3]
        books.tallies[:] = 0
        if not _same_sensed(kept[1], s):
            books = books._replace(**_bodies_part(lr, s))
    else:
        n = len(lr)
        books = burst.Books(
            arrived=np.empty(n, bool),
            rows=np.empty((MOST, 4)),
            tallies=np.zeros(7, np.int64),
            radius=float(c.config.world.arrival_radius),
            velocities=np.empty((MOST if velocities else 0, n, 2)),
            **_bodies_part(lr, s),
        )
        outs = burst.outputs(n)
    c._lane_kept = (lr.ids, s, books, outs)
    return books, outs


def _bodies_part(lr, s) -> dict:
    """The :data:`~bridge.model.burst.Books` fields of every body, the learners ``lr``
    then the sensed ``s``: their sizes, kinds, the contacts' reach and scratch."""
    n, p = len(lr), len(lr) + len(s)
    # (writable copies: the build's one array type)
    lengths, widths = (np.concatenate((a, b), dtype=np.float64) for a, b in
                       ((lr.length, s.length), (lr.width, s.width)))  # fmt: skip
    return {
        "lengths": lengths,
        "widths": widths,
        "learner": np.arange(p) < n,
        "reach": contacts.reach_of(lengths, widths),
        "every": p <= contacts.SMALL,  # (as contacts(): every pair a candidate)
        "br": np.empty((p, 2)),
        "bv": np.empty((p, 2)),
        "bh": np.empty((p, 2)),
        "person": np.concatenate((np.zeros(n, bool), contacts.persons_of(s.ids.tolist()))),
    }


def _same_sensed(a, b) -> bool:
    """Whether the sensed bodies ``a`` and ``b`` are the same bodies of the same sizes, in
    the same order (SUMO's snapshot of each step is new arrays of the same bodies)."""
    if a.ids is b.ids or not (len(a) or len(b)):
        return True
    return (
        len(a) == len(b)
        and bool((a.ids == b.ids).all())
        and np.array_equal(a.length, b.length)
        and np.array_equal(a.width, b.width)
    )
