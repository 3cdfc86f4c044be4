"""The lock-step loop: read backend -> model step -> write back -> bookkeeping -> advance.

One :class:`Coupling` owns one run, for either backend. It holds the learning state
(:class:`~bridge.model.population.Population`), the random streams, the metrics and the
optional recorders; the backend holds positions and velocities.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridge.core.area import Area
from bridge.core.config import RunConfig
from bridge.core.errors import ConfigError
from bridge.model import metrics
from bridge.model.burst import STEPS
from bridge.model.contacts import PERSON_PREFIX
from bridge.model.metrics import RunMetrics
from bridge.model.network import init_parameters, saturated
from bridge.model.population import Population
from bridge.model.walls import WallContacts
from bridge.policies import registry as policies
from bridge.policies.base import Policy, PolicyInput, PolicyOutput
from bridge.sim import lane
from bridge.sim.admission import Admission
from bridge.sim.backend import Backend, Bodies, Snapshot
from bridge.sim.checkpoint import CHECKPOINT_VERSION
from bridge.sim.divergence import Divergence, proven_finite
from bridge.sim.evaluation import Evaluation
from bridge.sim.goals import Goals
from bridge.sim.layout import Layout
from bridge.sim.recording import TraceWriter, save_checkpoint
from bridge.sim.spinning import Spinning


@dataclass(frozen=True)
class StepRecord:
    """What one step saw and computed (numpy, model units).

    Attributes:
        step: index of the step (state at its start).
        ids: ``[n]`` learning particles in backend order.
        r, v, heading, dest: ``[n, 2]`` at the start of the step (dest: R used).
        inputs: ``[n, 4]`` (phi1..phi4); loss: ``[n, 4]`` (H, phi0, phi1, phi2).
        r_next, v_next, heading_next: ``[n, 2]`` after the step.
        arrived: ``[n]`` bool.
        sensed: the other bodies at the start of the step.

    A record is the caller's to keep: its arrays are never written later (each is new every
    step; ``dest`` a read-only view of destinations that arrivals replace, not overwrite).
    Network parameters are in :attr:`Coupling.population`.
    """

    step: int
    ids: np.ndarray
    r: np.ndarray
    v: np.ndarray
    heading: np.ndarray
    dest: np.ndarray
    inputs: np.ndarray
    loss: np.ndarray
    r_next: np.ndarray
    v_next: np.ndarray
    heading_next: np.ndarray
    arrived: np.ndarray
    sensed: Bodies


_NO_ROWS = np.zeros((0, 4))
_NO_ROWS.flags.writeable = False


def make_streams(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """The world stream (spawns, headings, destinations) and the network stream."""
    world, net = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(world), np.random.default_rng(net)


class Coupling:
    """Owns the loop of one run.

    Args:
        backend: the host world.
        config: the run's configuration (model, world geometry, seed, policy).
        polygon: where spawns and destinations are drawn (default: the area of
            ``config.world``, :class:`~bridge.core.area.Area`).
        trace: optional :class:`~bridge.sim.recording.TraceWriter`.
        state: internal, used by :meth:`resume`.
        initial: optional :class:`~bridge.sim.layout.Layout`: a positional one is consumed by
            the first admission; a keyed one (``ids``) places each body as it is admitted.
        on_destinations: optional ``f(ids [n], dest [n, 2])`` of every live learner, called
            after the admission of a step whenever a destination was drawn or a learner
            joined or left (e.g. ``SumoBackend.show_destinations`` for the GUI).
        assign: optional ``f(ids) -> policy names`` for bodies being admitted (a SUMO
            scenario's per-vType ``bridge.policy``); default: ``config.policy.name``.
        evaluate: also accumulate :class:`~bridge.sim.evaluation.Evaluation` (near misses,
            trip and path ratios, deadlock), reported by :meth:`summary`.
        uses: the policies ``assign`` may name, built here (a missing library: no output).
    """

    def __init__(
        self,
        backend: Backend,
        config: RunConfig,
        polygon: Area | None = None,
        trace: TraceWriter | None = None,
        state: dict | None = None,
        initial: Layout | None = None,
        on_destinations=None,
        assign=None,
        evaluate: bool = False,
        uses: tuple[str, ...] = (),
    ) -> None:
        self.backend, self.config, self.trace = backend, config, trace
        if initial is not None and "stop" in initial.on_arrival and not hasattr(backend, "park"):
            raise ConfigError(
                "layout on_arrival stop needs a backend that can park bodies "
                "(the standalone world; use leave in SUMO)"
            )
        self.evaluation = None
        if evaluate or (state is not None and state.get("evaluation")):
            w = config.world
            self.evaluation = Evaluation(
                config.model.eps, policies.cruise_speed(config), w.arrival_radius, w.car_length
            )
            if state is not None and state.get("evaluation"):
                self.evaluation.restore(state["evaluation"])
        self._on_destinations, self._dest_shown = on_destinations, None
        self._assign = assign
        self.model = config.model
        self._area(polygon or Area.of(config.world), initial, state or {})
        self.policies: dict[str, Policy] = {}
        self.policy_of: dict[str, str] = {}  # driven body id -> policy name
        self._group_cache = self._kind_cache = None
        np_dtype = np.float64 if self.model.dtype == "float64" else np.float32
        # the host's record of learners it took away (SUMO: bridge.sumo.losses), if any
        self._new_losses = getattr(backend, "new_losses", None)
        resumed = {} if state is None else state.get("divergence") or {}
        self.divergence = Divergence(config.output.on_diverge, resumed, resuming=bool(state))
        self.spinning = Spinning(config.model.v_max, (state or {}).get("saturations"))
        if trace is not None:  # looked for at the rows the trace keeps
            trace.observe = self.spinning.see
        self._restored = None  # rows restored in this step (left out of its mean loss)
        if state is None:
            self.rng_world, self.rng_net = make_streams(config.seed)
            self._pop = Population.empty(config.world.n, np_dtype)
            self.metrics = RunMetrics()
            self.step_index = 0
            self._admit(backend.read(), np.zeros((0, 2)))
            self._show_destinations()
            backend.commit()
            self._tag_losses()
        else:
            self.rng_world, self.rng_net = state["rng_world"], state["rng_net"]
            self._pop, self.metrics = state["population"], state["metrics"]
            self.step_index = state["step"]
            self.policy_of = dict(state.get("policy_of", {}))
            if self.admission.layouts is None and state.get("layout"):
                # for departures to come
                self.admission.layouts = Layout.from_state(state["layout"])
            ids = self._pop.alive_ids
            for name in {self.policy_of.get(i, config.policy.name) for i in ids}:
                if not policies.get_spec(name).resumable:
                    raise ConfigError(
                        f"policy {name} cannot be resumed: its library's state "
                        "is not saved in a checkpoint (rerun from the start)"
                    )
        self._closed = False
        self._slot_cache = self._lane_kept = None  # (the lane's buffers: bridge.sim.lane)
        # the caller built the population of a resume (it may hold it): not ours to reuse
        self._owned = state is None
        self._spare: tuple | None = None
        self._learner_mask: np.ndarray | None = None
        #: the mean-loss rows ``[k, 4]`` of the last :meth:`advance`'s burst (none: empty)
        self.burst_rows = _NO_ROWS
        for name in dict.fromkeys((config.policy.name, *uses)):
            self.policy(name)

    def _area(self, area: Area, initial: Layout | None, state: dict) -> None:
        """Where bodies enter and go (:class:`Admission`, :class:`Goals`) and the walls'
        tallies (:class:`~bridge.model.walls.WallContacts`, where the world has walls)."""
        w = self.config.world
        self.polygon = area
        # spawns and destinations keep half a car's diagonal from every wall: none starts
        # touching one (the area itself, for the metrics, is the whole polygon less holes)
        draw = area.keeping(0.5 * np.hypot(w.car_length, w.car_width)) if w.walled else area
        self.admission = Admission(draw, w.clearance, initial)
        self.goals = Goals.of(draw, self.config, state)
        self.walls = WallContacts(area) if w.walled else None
        if self.walls is not None and state.get("walls"):
            self.walls.restore(state["walls"])

    @property
    def neighbours(self):
        """The learned policy's neighbour list (None without a cut-off or a learner)."""
        return getattr(self.policies.get("learned"), "neighbours", None)

    def policy(self, name: str) -> Policy:
        """The policy ``name`` of this run (built on first use)."""
        if name not in self.policies:
            self.policies[name] = policies.build(self.config, name)
        return self.policies[name]

    def _all_learners(self, n: int) -> np.ndarray:
        if self._learner_mask is None or len(self._learner_mask) != n:
            self._learner_mask = np.ones(n, bool)
        return self._learner_mask

    @property
    def population(self) -> Population:
        """The per-slot learning state (:class:`~bridge.model.population.Population`), the
        caller's to keep: the coupling never writes into its arrays again (:meth:`_buffers`)."""
        self._owned = False  # handed out: these W, b, h are no longer the coupling's to reuse
        return self._pop

    def _set_population(self, pop: Population, owned: bool) -> None:
        """Replace the population; ``owned``: its W, b, h are arrays nobody outside holds."""
        self._pop, self._owned = pop, owned

    def _buffers(self) -> tuple:
        """``(W, b, h)`` arrays shaped like the population's for the policy to write the new
        parameters into: the spare set, else fresh ones. Explicit ownership, a double
        buffer: the coupling holds the population's set and at most one spare, and writes
        into a set only while nobody outside can see it. When the policy has written the
        new parameters into the buffers, they become the population's and the
        population's old set becomes the spare, unless it was handed out through
        :attr:`population` (or came in with a resume's ``state``): then it is the
        caller's, kept as it is, and the next buffers are fresh. Reusing the spare spares
        the page faults of fresh [n, 26, 28] arrays (at n = 10^4 those cost more than the
        step).
        """
        pop, spare, self._spare = self._pop, self._spare, None
        if spare is None or spare[0].shape != pop.W.shape or spare[0].dtype != pop.W.dtype:
            spare = (np.empty_like(pop.W), np.empty_like(pop.b), np.empty_like(pop.h))
        return spare

    def _slots_cached(self, ids: np.ndarray) -> bool:
        """Neither the snapshot's learners nor the population changed since the last step."""
        c = self._slot_cache
        return c is not None and c[0] is ids and c[1] is self._pop.ids

    def _slots(self, ids: np.ndarray) -> np.ndarray:
        """Slots of the snapshot's learners, cached while neither side changed."""
        if self._slots_cached(ids):
            return self._slot_cache[2]
        slots = self._pop.slots_of(ids)
        contiguous = len(slots) == len(self._pop.ids) and np.array_equal(
            slots, np.arange(len(slots))
        )
        self._slot_cache = (ids, self._pop.ids, slots, contiguous)
        return slots

    # -- the loop -------------------------------------------------------------------

    def step(self) -> StepRecord:
        """One lock-step: read, model step, write back, bookkeeping, advance."""
        snap = self.backend.read()
        lr = snap.learners
        if not self._slots_cached(lr.ids):
            gone = sorted(set(self._pop.alive_ids) - set(lr.ids.tolist()) - set(snap.pending))
            if gone:
                self._set_population(self._pop.remove(gone), owned=True)
                if self.divergence.restoring:
                    self.divergence.origins.forget(gone)
                for i in gone:
                    self.policy_of.pop(i, None)
                self.goals.forget(gone)
        slots = self._slots(lr.ids)
        out = self._policy_step(snap, slots)
        r_next, v_next, h_next = (
            np.asarray(a, dtype=np.float64) for a in (out.r_next, out.v_next, out.heading_next)
        )
        self.backend.write(lr.ids, r_next, v_next, h_next)
        record = self._bookkeeping(snap, slots, out, r_next, v_next, h_next)
        self._admit(snap, r_next)
        self._show_destinations()
        self.backend.advance()
        self._tag_losses()
        self.step_index += 1
        return record

    def advance(self, limit: int) -> int:
        """Up to ``limit`` steps; how many were taken. Where the fast lane is open
        (:mod:`bridge.sim.lane`) as many as one compiled call takes, and the step that
        ended it; else one :meth:`step`. The same bits as :meth:`step` one by one."""
        burst = lane.run(self, limit)
        self.burst_rows = _NO_ROWS if burst is None else burst[2]
        if burst is not None and burst[1] == STEPS:
            return burst[0]
        taken = 0 if burst is None else burst[0]
        if taken < limit:
            self.step()
            taken += 1
        return taken

    def run(self, steps: int, on_step=None) -> None:
        """Run ``steps`` steps; ``on_step(record)`` after each (without it, in bursts where
        the fast lane is open: :meth:`advance`)."""
        if on_step is None:
            end = self.step_index + steps
            while self.step_index < end:
                self.advance(end - self.step_index)
            return
        for _ in range(steps):
            on_step(self.step())

    def close(self) -> None:
        """Close the trace and the backend (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            if self.trace is not None:
                self.trace.close()
        finally:
            self.backend.close()

    # -- pieces ---------------------------------------------------------------------

    def _tag_losses(self) -> None:
        """Each learner loss the host recorded in the step just taken gets its step."""
        if self._new_losses is not None:
            for event in self._new_losses():
                event["step"] = self.step_index

    def _groups(self, ids: np.ndarray) -> tuple[list, np.ndarray | None]:
        """``([(policy, rows or None for all)], rows whose loss is scored or None for
        all)``, cached while the snapshot's ids are the same array."""
        c = self._group_cache
        if c is not None and c[0] is ids:
            return c[1], c[2]
        default = self.config.policy.name
        names = np.array([self.policy_of.get(i, default) for i in ids.tolist()], dtype=object)
        kinds = list(dict.fromkeys(names.tolist())) or [default]
        if len(kinds) == 1:
            groups = [(self.policy(kinds[0]), None)]
            scored = None
        else:
            groups = [(self.policy(k), np.flatnonzero(names == k)) for k in kinds]
            scored = np.zeros(len(ids), bool)
            for p, rows in groups:
                scored[rows] = "loss" in p.checked
        self._group_cache = (ids, groups, scored)
        return groups, scored

    def _kinds(self, ids: np.ndarray, sensed: int) -> np.ndarray:
        """Each body's kind for the collision tally: its policy's name, then ``sensed``."""
        default = self.config.policy.name
        driven = [self.policy_of.get(i, default) for i in ids.tolist()]
        return np.array(driven + ["sensed"] * sensed, dtype=object)

    def _sensed_kinds(self, s: Bodies) -> np.ndarray | None:
        """Each sensed body's kind code (:data:`~bridge.core.config.KINDS`): a person
        (:data:`~bridge.model.contacts.PERSON_PREFIX`) 2, any other 1; None where the model
        has one kind (then nobody reads them). Cached while the ids are the same array."""
        if self.model.one_kind:
            return None
        c = self._kind_cache
        if c is None or c[0] is not s.ids:
            codes = [2 if str(i).startswith(PERSON_PREFIX) else 1 for i in s.ids.tolist()]
            c = self._kind_cache = (s.ids, np.array(codes, np.int8))
        return c[1]

    def _policy_step(self, snap: Snapshot, slots: np.ndarray) -> PolicyOutput:
        """Every policy's bodies over one step, from the same snapshot."""
        pop, lr, s = self._pop, snap.learners, snap.sensed
        groups, _ = self._groups(lr.ids)
        if groups[0][1] is None:  # one policy drives every body
            contiguous = self._slot_cache[3]  # the snapshot holds every slot, in slot order
            take = (lambda a: a) if contiguous else (lambda a: a[slots])
            buffers = self._buffers() if contiguous else None
            pol = groups[0][0]
            inp = PolicyInput(
                self.step_index,
                lr.ids,
                lr.r,
                lr.v,
                lr.heading,
                self.goals.steer(lr.ids, lr.r, take(pop.dest)),
                take(pop.W),
                take(pop.b),
                take(pop.h),
                s.ids,
                s.r.reshape(-1, 2),
                s.v.reshape(-1, 2),
                s.heading.reshape(-1, 2),
                s.length,
                s.width,
                buffers,
                self._sensed_kinds(s),
                lr.length,
                lr.width,
            )
            out = self._check_finite(pol.step(inp), lr.ids, pol, inp, buffers or ())
            self._carry(out, slots, buffers)
            return out
        n = len(lr)
        r_next, v_next, h_next = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
        inputs, loss = np.full((n, 4), np.nan), np.full((n, 4), np.nan)
        W, b, h = pop.W.copy(), pop.b.copy(), pop.h.copy()
        cars = np.zeros(n, np.int8)
        for pol, rows in groups:
            rest = np.ones(n, bool)
            rest[rows] = False
            k = slots[rows]

            def others(a, c, rest=rest):
                return np.concatenate((a[rest], c))

            inp = PolicyInput(
                self.step_index,
                lr.ids[rows],
                lr.r[rows],
                lr.v[rows],
                lr.heading[rows],
                self.goals.steer(lr.ids[rows], lr.r[rows], pop.dest[k]),
                pop.W[k],
                pop.b[k],
                pop.h[k],
                others(lr.ids, s.ids),
                others(lr.r, s.r.reshape(-1, 2)),
                others(lr.v, s.v.reshape(-1, 2)),
                others(lr.heading, s.heading.reshape(-1, 2)),
                others(lr.length, s.length),
                others(lr.width, s.width),
                others_kind=None if (sk := self._sensed_kinds(s)) is None else others(cars, sk),
                length=lr.length[rows],
                width=lr.width[rows],
            )
            out = self._check_finite(pol.step(inp), lr.ids[rows], pol, inp, rows=rows)
            r_next[rows], v_next[rows], h_next[rows] = out.r_next, out.v_next, out.heading_next
            inputs[rows], loss[rows] = out.inputs, out.loss
            W[k], b[k], h[k] = out.W, out.b, out.h
        self._set_population(
            Population(pop.ids, pop.alive, W, b, h, pop.dest, pop.dest_step), owned=True
        )
        return PolicyOutput(r_next, v_next, h_next, inputs, loss, W[slots], b[slots], h[slots])

    def _carry(self, out: PolicyOutput, slots: np.ndarray, buffers: tuple | None) -> None:
        """The population after one policy's step of every body: its new W, b, h.

        ``buffers``: what :meth:`_buffers` lent the policy (None: the snapshot is not in
        slot order, so the output is scattered into copies).
        """
        pop = self._pop
        W, b, h, owned = pop.W, pop.b, pop.h, self._owned
        if buffers is None:
            if out.W is not pop.W:
                W, b, h, owned = pop.W.copy(), pop.b.copy(), pop.h.copy(), True
                W[slots], b[slots], h[slots] = out.W, out.b, out.h
        elif out.W is buffers[0] and out.b is buffers[1] and out.h is buffers[2]:
            # the swap: the policy wrote into the buffers; the old set is the spare if it
            # is still the coupling's alone
            self._spare = (pop.W, pop.b, pop.h) if self._owned else None
            W, b, h, owned = out.W, out.b, out.h, True
        else:
            self._spare = buffers  # unused: still nobody else's
            if out.W is not pop.W:  # the policy's own new arrays (torch): not ours to reuse
                W, b, h, owned = out.W, out.b, out.h, False
        # direct construction: dataclasses.replace costs more than the rest of the step
        self._set_population(
            Population(pop.ids, pop.alive, W, b, h, pop.dest, pop.dest_step), owned
        )

    def _check_finite(self, out, ids, pol: Policy, inp=None, own=(), rows=None) -> PolicyOutput:
        """``out`` once one compiled pass proves ``pol.checked`` finite
        (:func:`~bridge.sim.divergence.proven_finite`); else :meth:`_culprit` decides.
        ``rows``: the step's rows of these ids (None: all)."""
        if not len(ids) or proven_finite(out, pol):
            return out
        out, bad = self._culprit(out, ids, pol.checked, inp, own)
        if len(bad):
            bad = bad if rows is None else np.asarray(rows)[bad]
            self._restored = bad if self._restored is None else np.union1d(self._restored, bad)
        return out

    def _culprit(self, out, ids, checked, inp=None, own=()):
        """The run's :class:`~bridge.sim.divergence.Divergence` on a step not proven finite:
        ``(out, rows restored)``, or :class:`ModelDiverged` naming the first particle and
        field of ``checked`` that is not finite."""
        return self.divergence.resolve(self.step_index, out, ids, checked, inp, own)

    def _bookkeeping(self, snap, slots, out, r_next, v_next, h_next) -> StepRecord:
        pop, lr, w = self._pop, snap.learners, self.config.world
        if self._slot_cache[3]:
            # no copy: arrivals below draw new destinations into a copy, never into
            # pop.dest; read-only, so that nobody changes it through the record either
            dest_used = pop.dest.view()
            dest_used.flags.writeable = False
        else:
            dest_used = pop.dest[slots]
        arrived, count = metrics.arrived(r_next, dest_used, w.arrival_radius)
        dest_step_used = pop.dest_step[slots] if self.evaluation is not None else None
        trips = self._arrivals(slots, lr.ids, arrived) if count else None
        inputs, loss = (np.asarray(a, dtype=np.float64) for a in (out.inputs, out.loss))
        _, scored = self._groups(lr.ids)
        if self._restored is not None:  # a restored particle has no loss this step
            scored = np.ones(len(lr), bool) if scored is None else scored.copy()
            scored[self._restored], self._restored = False, None
        if scored is None:
            self.metrics.record_step(lr.ids, loss, arrived, trips)
        else:  # the mean loss over the bodies that have one
            self.metrics.record_step(lr.ids, loss, arrived, trips, scored)
        s = snap.sensed
        bodies = self._all_bodies(lr, s)
        self.metrics.collisions.update(*bodies)
        if self.walls is not None:
            self.walls.update(lr.ids, lr.r, lr.heading, lr.length, lr.width)
        if self.evaluation is not None:
            v_all = np.concatenate((lr.v, s.v.reshape(-1, 2))) if len(s) else lr.v
            every = (bodies[0], bodies[2], v_all, bodies[3], bodies[4], bodies[5], bodies[1])
            self.evaluation.update(
                self.step_index, lr.ids, dest_step_used, lr.r, r_next, dest_used, arrived, every
            )
            self.evaluation.count_kinds(
                bodies[0], self._kinds(lr.ids, len(s)), self.metrics.collisions.last_pairs
            )
        if self.trace is not None:
            self.trace.write(
                self.step_index, lr.ids, lr.r, lr.v, lr.heading, dest_used, inputs, loss, arrived
            )
        return StepRecord(
            self.step_index,
            lr.ids,
            lr.r,
            lr.v,
            lr.heading,
            dest_used,
            inputs,
            loss,
            r_next,
            v_next,
            h_next,
            arrived,
            s,
        )

    def _arrivals(self, slots: np.ndarray, ids: np.ndarray, arrived: np.ndarray) -> np.ndarray:
        """Each arrived body's next goal (:meth:`Goals.after_arrivals`), in a new
        destinations array; the bodies whose route ended park or leave. Returns every
        body's trip time ``[n]``."""
        pop = self._pop
        trips = self.step_index + 1 - pop.dest_step[slots]
        dest, dest_step = pop.dest.copy(), pop.dest_step.copy()
        dest_step[slots[arrived]] = self.step_index + 1
        done = self.goals.after_arrivals(ids, slots, arrived, dest, self.rng_world)
        self._pop = dataclasses.replace(pop, dest=dest, dest_step=dest_step)  # same W, b, h
        if done["leave"]:
            self.backend.remove(done["leave"])
        if done["stop"]:
            park = getattr(self.backend, "park", None)
            if park is None:
                raise ConfigError(
                    "on-arrival stop needs a backend that can park bodies (the standalone world)"
                )
            park(done["stop"])
        return trips

    def _all_bodies(self, lr: Bodies, s: Bodies) -> list:
        """Learners then sensed bodies, as the collision tally reads them: ``[ids, is
        learner, r, heading, length, width]``."""
        if not len(s):
            return [lr.ids, self._all_learners(len(lr)), lr.r, lr.heading, lr.length, lr.width]
        pairs = (
            (lr.ids, s.ids),
            (np.ones(len(lr), bool), np.zeros(len(s), bool)),
            (lr.r, s.r.reshape(-1, 2)),
            (lr.heading, s.heading.reshape(-1, 2)),
            (lr.length, s.length),
            (lr.width, s.width),
        )
        return [np.concatenate((a, b)) for a, b in pairs]

    def _show_destinations(self) -> None:
        """``on_destinations`` when the destinations array changed (drawn, joined, left:
        every such change replaces ``population.dest``)."""
        pop = self._pop
        if self._on_destinations is None or pop.dest is self._dest_shown:
            return
        self._dest_shown = pop.dest
        self._on_destinations(pop.ids[pop.alive], pop.dest[pop.alive])

    def _admit(self, snap: Snapshot, learner_positions: np.ndarray) -> None:
        """Spawn every pending learner (:class:`~bridge.sim.admission.Admission`): position,
        heading, destination, route, network."""
        if not snap.pending:
            return
        occupied = np.concatenate((learner_positions, snap.sensed.r.reshape(-1, 2)))
        entry = self.admission.admit(snap.pending, occupied, self.rng_world)
        if entry is None:
            return
        W, b = self._networks(entry.ids, entry.W, entry.b)
        self._assign_policies(entry.ids)
        for i, route, on in entry.routes:
            self.goals.follow(i, route, on)
        self._set_population(self._pop.add(entry.ids, W, b, entry.dest, self.step_index), True)
        self.backend.place(entry.ids, entry.r, entry.heading)

    def _networks(self, ids: list[str], W=None, b=None) -> tuple:
        """The admitted ``ids``' initial ``(W, b)``: the given ones, else drawn from the
        network stream; with ``on_diverge = restore`` their origins are kept."""
        origins = self.divergence.origins
        if W is not None and b is not None:
            if origins is not None:
                origins.keep(ids, W, b)
            return W, b
        if origins is not None:
            return origins.draw(self.rng_net, ids)
        return init_parameters(self.rng_net, len(ids))

    def _assign_policies(self, ids: list[str]) -> None:
        """Which policy drives each admitted body (checked here, once)."""
        if self._assign is None:
            return  # config.policy.name: nothing to store
        for i, name in zip(ids, self._assign(ids), strict=True):
            self.policy(name)
            if name != self.config.policy.name:
                self.policy_of[i] = name

    def summary(self) -> dict:
        """The summary's metrics: :class:`~bridge.model.metrics.RunMetrics`, plus the comparison
        metrics when evaluating; learners of a layout still waiting for their start to be
        free, if any (``waiting_for_start``)."""
        out = self.metrics.summary()
        if self.evaluation is not None:
            out.update(self.evaluation.summary())
        if self.walls is not None:
            out.update(self.walls.summary())
        if self.admission.waiting:
            out["waiting_for_start"] = list(self.admission.waiting)
        return out

    def divergence_summary(self) -> dict:
        """``summary.json``'s restores (:meth:`Divergence.summary`; none in stop mode)."""
        return self.divergence.summary()

    def headcount(self) -> dict:
        """Over how many learners the metrics are taken: ``learners`` (every one they saw,
        each counted from its first step until it left), ``learners_at_end`` (those still
        driving) and ``learner_steps``."""
        return {
            "learners": len(self.metrics.seen_ids),
            "learners_at_end": len(self.metrics.seen_ids.intersection(self._pop.alive_ids)),
            "learner_steps": self.metrics.particle_steps,
        }

    def saturated_ids(self) -> list[str]:
        """The learners whose network outputs are saturated now (their speed at the top,
        :func:`bridge.model.network.saturated`): each turns 45 or 135 degrees a step, in
        place. Only bodies of a policy with a loss (the learned model) count."""
        lr = self.backend.read().learners
        groups, scored = self._groups(lr.ids)
        if scored is None:
            scored = np.full(len(lr.ids), "loss" in groups[0][0].checked)
        hit = saturated(lr.v, self.config.model.v_max) & scored
        return sorted(lr.ids[hit].astype(str).tolist())

    # -- checkpoints ----------------------------------------------------------------

    def checkpoint(self, path: Path, extra: dict | None = None) -> None:
        """Everything an exact resume needs, as ``checkpoint-<step>.npz``."""
        snap = self.backend.read()
        lr, pop = snap.learners, self._pop  # copies below (fancy indexing): nothing lent
        slots = pop.slots_of(lr.ids)
        arrays = {
            "W": pop.W[slots],
            "b": pop.b[slots],
            "h": pop.h[slots],
            "r": lr.r,
            "v": lr.v,
            "heading": lr.heading,
            "dest": pop.dest[slots],
            "dest_step": pop.dest_step[slots],
            "ids": lr.ids.astype(str),
            "step": np.array(self.step_index),
        }
        meta = {
            "version": CHECKPOINT_VERSION,
            "config": self.config.to_dict(),
            "rng_world": self.rng_world.bit_generator.state,
            "rng_net": self.rng_net.bit_generator.state,
            "metrics": self.metrics.state(),
            "pending": list(snap.pending),
            "time": snap.time,
            "policy_of": self.policy_of,
            "routes": self.goals.state(),
            "corners": dict(self.goals.corners),
            "walls": None if self.walls is None else self.walls.state(),
            "evaluation": None if self.evaluation is None else self.evaluation.state(),
            "backend": self.backend.state() if hasattr(self.backend, "state") else {},
            "layout": None if (lay := self.admission.layouts) is None else lay.to_state(),
            **({"divergence": d} if (d := self.divergence.state()) is not None else {}),
            "saturations": self.spinning.events,
            **(extra or {}),
        }
        save_checkpoint(path, arrays, meta)
