"""The loop's fast lane: several steps in one compiled call where nothing needs Python.

Where the learners are alone in the world (no sensed body, nobody pending or leaving, no
FCD frame, evaluation, wall or route in the steps ahead) and one policy that
offers an array entry point (``burst``: the learned model's
:func:`bridge.model.burst.advance`) drives them all, :meth:`Coupling.advance` hands that
entry point the loop's own buffers (the state's arrays, the spare network set, the
collision tally's carry) and takes as many steps as it can in one call: the same bits as
:meth:`Coupling.step` one by one (tested), without its per-step objects. A step that
needs Python (an arrival, a step not proven finite, a closest approach to look for
further among more than 256 learners) ends the burst; ``Coupling.step`` takes it.

A backend says how many steps ahead are quiet (``quiet_steps``) and takes them
(``skip``): the standalone world as many as the lane asks for, SUMO one (a SUMO step
between model steps: the lane's step is one compiled call between libsumo's calls). The
burst's fixed buffers are kept on the coupling while its learners stay the same, so a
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
    lr, collisions = snap.learners, c.metrics.collisions
    if len(lr) < 2 or not collisions.counted or collisions.last_ids is not lr.ids:
        return None
    if not c._slots_cached(lr.ids) or not c._slot_cache[3]:  # every slot, in slot order
        return None
    groups, _ = c._groups(lr.ids)
    pol = groups[0][0]
    if groups[0][1] is not None or not getattr(pol, "bursts", False):
        return None
    return pol, snap, steps


def run(c, limit: int) -> tuple[int, int, np.ndarray] | None:
    """Up to ``limit`` steps of the :class:`~bridge.sim.coupling.Coupling` ``c`` (which
    imports this module) in one burst: ``(steps taken, why it stopped: an
    index of burst.STOPS, their mean-loss rows [k, 4])``, the rows in ``c.metrics`` too;
    None where the lane is closed for the next step."""
    opened = _open(c, limit)
    if opened is None:
        return None
    pol, snap, steps = opened
    lr, pop = snap.learners, c._pop
    collisions = c.metrics.collisions
    spare = c._buffers()
    net = (pop.W, pop.b, pop.h)
    if not c._owned:  # the population's set was handed out: the burst writes into copies
        net = tuple(a.copy() for a in net)
    n = len(lr)
    books, outs = _kept(c, lr)
    carry = burst.Carry(collisions.last_pairs, collisions.live_pairs(), collisions.min_distance)
    lrn = (lr.r, lr.v, lr.heading, np.ascontiguousarray(pop.dest))
    row = c.trace is not None and c.step_index % c.trace.every == 0
    if row:  # the trace row's state at t: the burst advances lrn in place
        at_t = lr.r.copy(), lr.v.copy(), lr.heading.copy()
    done, why, pairs, live, closest = pol.burst(net, spare, lrn, books, carry, steps, outs)
    if not done:
        c._spare = spare
        return 0, why, books.rows[:0]
    # the other set is the coupling's alone: its own population's, copies, or the spare
    final, c._spare = (spare, net) if done % 2 else (net, spare)
    c._set_population(type(pop)(pop.ids, pop.alive, *final, pop.dest, pop.dest_step), owned=True)
    rows = books.rows[:done].copy()  # (the buffer is the next burst's)
    c.metrics.record_rows(rows, n)
    collisions.absorb(books.tallies, pairs, live, closest)
    if row:  # (a burst ends short of an arrival: nobody arrived in its one step)
        c.trace.write(c.step_index, lr.ids, *at_t, pop.dest, outs[3], outs[4], np.zeros(n, bool))
    c.backend.write(lr.ids, lr.r, lr.v, lr.heading)
    c.backend.skip(done)
    c.step_index += done - 1
    c._tag_losses()  # at the last step's index: the host's step (SUMO) may take learners
    c.step_index += 1
    return done, why, rows


def _kept(c, lr) -> tuple:
    """``(books, outs)``: a burst's fixed :data:`~bridge.model.burst.Books` (tallies
    zeroed) and the kernel's output arrays for the learners ``lr``, kept on the coupling
    while their ids are the same array (a backend keeps their sizes with it)."""
    kept = c._lane_kept
    if kept is not None and kept[0] is lr.ids:
        kept[1].tallies[:] = 0
        return kept[1], kept[2]
    n = len(lr)
    # (writable copies: the build's one array type)
    lengths, widths = (np.array(a, np.float64) for a in (lr.length, lr.width))
    books = burst.Books(
        lengths,
        widths,
        np.ones(n, bool),
        np.empty(n, bool),
        np.empty((MOST, 4)),
        np.zeros(3, np.int64),
        float(c.config.world.arrival_radius),
        contacts.reach_of(lengths, widths),
        n <= contacts.SMALL,  # (as contacts(): every pair a candidate)
    )
    c._lane_kept = (lr.ids, books, burst.outputs(n))
    return books, c._lane_kept[2]
