"""Which of SUMO's bodies the learners sense: those near the driving area, read by SUMO's
own spatial means, so that far traffic costs nothing per step.

With a sensing *reach* R (m; the scenario's ``bridge.sense`` or ``--set sense=R``), a SUMO
vehicle or person, or a parked learner, enters the learners' sums when its SUMO position
(a vehicle's front-bumper centre) lies within R of the driving polygon (inside it, or at
most R from its boundary). SUMO finds them: two points of interest the bridge adds at the
centre of the polygon's bounding box carry one context subscription each (vehicles,
persons) of range circumradius + R, which SUMO answers inside ``simulationStep`` from its
lanes (bridge/sumo/SUMO.md: exact, and the cheapest of the spatial means measured); the
bridge keeps those within R of the polygon itself, in the order they departed. SUMO's
context subscriptions find bodies on lanes (parking ones too), not a SUMO vehicle someone
else's TraCI call keeps off the road. ``sense=all`` is the exact all-bodies behaviour:
every body SUMO shows, off-road ones included, read every step.

The default reach (:func:`default_sense_m`) is where a body's contribution to a learner's
beta sums falls below the per-pair bound the cut-off is measured by
(:func:`bridge.model.neighbours.pair_bounds`): a body at distance d >= R from every learner
changes phi1 by at most lambda1 / d^3 and phi2 by at most lambda2 |dv| / d^3, so

    R = extent + (max(lambda1, lambda2 * dv_max) / tol)^(1/3)   (model units; x metres)

with tol = :data:`SENSE_TOLERANCE` (phi1 of one pair at the bench's cut-off 1000 at
lambda 10^6) and dv_max = v_max + :data:`BODY_SPEED_M_S` in model units; with a cut-off rc
bodies beyond rc + eps dv_max never count, so R is at most that. It holds for learners
inside the polygon, at the bodies' SUMO positions (a body's centre may be half its length
nearer); a learner that left the area by s meets the cut at R - s.

Sizes come from the bodies' vTypes, read once per type (:meth:`Sensing._type_size`).
The mixin's methods run inside the backend's guards; nothing here imports libsumo.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from itertools import chain

import numpy as np

from bridge.core.config import ModelConfig
from bridge.core.errors import ConfigError
from bridge.core.units import Scale
from bridge.model.contacts import PERSON_PREFIX
from bridge.sim.backend import Bodies
from bridge.sumo.reading import (
    EMPTY,
    EMPTY_ROWS,
    INVALID_DOUBLE,
    Rows,
    shown,
    subscription_columns,
    to_bodies,
    with_held,
)

#: the per-pair bound of the default reach: phi1 (and phi2) of one body at the reach
SENSE_TOLERANCE = 1e-3
#: the fastest body the default reach allows for (m/s; 50 km/h, a city's limit)
BODY_SPEED_M_S = 13.89
#: the points of interest that carry the context subscriptions (one per domain: SUMO
#: merges a point's domains into one dict keyed by id, where a person and a vehicle of
#: the same id would collide)
POI_VEHICLES = "bridge.sense.vehicles"
POI_PERSONS = "bridge.sense.persons"
INVISIBLE = (0, 0, 0, 0)  # the points' colour in sumo-gui


def reach_units(lambda1: float, lambda2: float, dv_max: float, tol=SENSE_TOLERANCE) -> float:
    """The distance (model units) beyond which one body changes phi1 and phi2 by at most
    ``tol`` (:func:`bridge.model.neighbours.pair_bounds`' phi1, phi2 at that distance)."""
    return (max(lambda1, lambda2 * dv_max) / tol) ** (1.0 / 3.0)


def default_sense_m(model: ModelConfig, scale: Scale) -> float:
    """The default sensing reach (m) of a run's model and scale (module docstring): the
    farthest of the kinds SUMO drives (cars, vehicles, persons; MODEL.md section 15)."""
    dv_max = model.v_max + BODY_SPEED_M_S / scale.speed
    reach = max(
        extent + reach_units(lambda1, lambda2, dv_max)
        for lambda1, lambda2, extent in model.kind_table[:3]
    )
    if model.cutoff is not None:
        reach = min(reach, model.cutoff + model.eps * dv_max)
    return reach * scale.metres


def circle(polygon_m) -> tuple[float, float, float]:
    """``(x, y, radius)`` m: the centre of the polygon's bounding box and the distance from
    it to the farthest vertex."""
    p = np.asarray(polygon_m, dtype=np.float64)
    centre = (p.min(0) + p.max(0)) / 2.0
    return float(centre[0]), float(centre[1]), float(np.hypot(*(p - centre).T).max())


class Reach:
    """The region within ``reach_m`` of a polygon (inside it, or at most ``reach_m`` from
    its boundary), for testing points quickly: the edges' arrays are built once."""

    def __init__(self, polygon_m, reach_m: float) -> None:
        a = np.asarray(polygon_m, dtype=np.float64)
        ab = np.roll(a, -1, axis=0) - a  # [m, 2] the edges, from each vertex to the next
        self.a, self.ab, self.reach2 = a, ab, reach_m * reach_m
        self.inv = 1.0 / np.maximum((ab * ab).sum(1), 1e-300)
        flat = ab[:, 1] == 0.0  # (a horizontal edge never spans a point's y: any slope)
        self.slope = np.where(flat, 0.0, ab[:, 0] / np.where(flat, 1.0, ab[:, 1]))
        self.lo_y, self.hi_y = (
            np.minimum(a[:, 1], a[:, 1] + ab[:, 1]),
            np.maximum(a[:, 1], a[:, 1] + ab[:, 1]),
        )

        # a point within the reach of the centre lies in the region if the centre lies
        # inside the polygon: most of those SUMO answers need no edge-by-edge test
        x, y, _ = circle(a)
        self.centre = np.array([x, y])
        self.sure2 = self.reach2 if self._inside(self.centre[None])[0] else -1.0

    def near(self, points: np.ndarray) -> np.ndarray:
        """``[n]`` bool: which ``points [n, 2]`` (m) lie in the region."""
        gap = points - self.centre
        sure = (gap * gap).sum(1) <= self.sure2
        if sure.all():
            return sure
        rest = ~sure
        sure[rest] = self._exact(points[rest])
        return sure

    def _inside(self, points: np.ndarray) -> np.ndarray:
        """``[n]`` bool: which points lie inside the polygon: an odd number of edges
        crossed by the ray towards +x (even-odd rule)."""
        d = points[:, None, :] - self.a  # [n, m, 2]
        y = points[:, 1:2]
        spans = (self.lo_y <= y) & (y < self.hi_y)
        return (spans & (d[..., 0] < (y - self.a[:, 1]) * self.slope)).sum(1) % 2 == 1

    def _exact(self, points: np.ndarray) -> np.ndarray:
        """:meth:`near`, edge by edge."""
        d = points[:, None, :] - self.a  # [n, m, 2]
        t = np.clip((d[..., 0] * self.ab[:, 0] + d[..., 1] * self.ab[:, 1]) * self.inv, 0.0, 1.0)
        gx, gy = d[..., 0] - t * self.ab[:, 0], d[..., 1] - t * self.ab[:, 1]
        return ((gx * gx + gy * gy).min(1) <= self.reach2) | self._inside(points)


def near(points: np.ndarray, polygon_m, reach_m: float) -> np.ndarray:
    """``[n]`` bool: which ``points [n, 2]`` (m) lie inside the polygon or within
    ``reach_m`` of its boundary (:class:`Reach`)."""
    return Reach(polygon_m, reach_m).near(points)


class Sensing:
    """The :class:`~bridge.sumo.backend.SumoBackend`'s part in sensing SUMO's bodies within
    its reach ``self.sense_m`` (None: all of them, read by the backend as before).

    Needs of the backend: ``api``, ``run``, ``scale``, ``sense_m``, ``_sensed`` (SUMO's
    vehicles that departed and are there: id -> departure rank), ``_type`` (their vTypes,
    read as they departed), ``_persons`` (likewise), ``_person_size`` and
    ``_person_results`` (``sense=all``), ``_parked``, ``_size``, ``_losses`` and
    ``_others_known`` (getters, less those SUMO no longer knows); it forgets a person's
    ``_person_rows`` when the person arrives.
    """

    def _start_sensing(
        self, variables: tuple, type_key: int, riding: int, vehicles: int, persons: int
    ) -> None:
        """With a reach: the two points and their context subscriptions of ``variables``
        (position, angle, speed) in the domains ``vehicles``, ``persons``; persons also of
        ``riding`` (the vehicle a person rides: a passenger is no body of its own, its
        vehicle is). A body's type is no variable of theirs: read once per body (a
        vehicle's as it departs, a person's when first sensed), not every step for every
        body in range. ``sense=all`` subscribes each person to its ``type_key`` too."""
        self._type_sizes: dict[str, tuple[float, float]] = {}
        # a sensed person's (name, type, size), read when it was first sensed
        self._person_rows: dict[str, tuple[str, str, tuple[float, float]]] = {}
        # SUMO's vehicles and persons that came within the reach at least once
        self._within: tuple[set[str], set[str]] = (set(), set())
        self._sense_keys, self._type_key, self._riding = variables, type_key, riding
        self._rows: Rows | None = None  # this step's sensed bodies, once read
        if self.sense_m is None:
            return
        x, y, radius = circle(self.run.scenario.polygon_m)
        self._reach = Reach(self.run.scenario.polygon_m, self.sense_m)
        keys = ((POI_VEHICLES, vehicles, variables), (POI_PERSONS, persons, (*variables, riding)))
        for poi, domain, what in keys:
            self.api.poi.add(poi, x, y, INVISIBLE)
            self.api.poi.subscribeContext(poi, domain, radius + self.sense_m, what)

    def _subscribe_persons(self, persons_in: list[str]) -> None:
        """``sense=all``, after a step: every person by subscription (of the reach's
        variables, its type and the vehicle it rides): those that departed in it
        subscribed and their sizes read, then every person's results read."""
        person, keys = self.api.person, (*self._sense_keys, self._type_key, self._riding)
        for pid in persons_in:
            person.subscribe(pid, keys)
            self._person_size[pid] = (person.getLength(pid), person.getWidth(pid))
        if self._persons or persons_in:
            self._person_results = person.getAllSubscriptionResults()

    def _type_size(self, kind: str) -> tuple[float, float]:
        """A vType's (length, width) m, read once (vehicles' and persons' types alike)."""
        size = self._type_sizes.get(kind)
        if size is None:
            t = self.api.vehicletype
            size = self._type_sizes[kind] = (t.getLength(kind), t.getWidth(kind))
        return size

    def _sensed_rows(self) -> Rows | None:
        """This step's sensed bodies as SUMO gave them (:class:`~bridge.sumo.reading.Rows`;
        None: none), read once per step: within the reach (:meth:`_near_rows`), or with
        ``sense=all`` every body SUMO shows (:meth:`_all_rows`)."""
        if self._rows is None:
            if not (self._sensed or self._persons or self._parked):
                rows = None  # nobody SUMO could show (the learners are alone)
            else:
                rows = self._all_rows() if self.sense_m is None else self._near_rows()
            self._rows = EMPTY_ROWS if rows is None else rows
        return None if self._rows is EMPTY_ROWS else self._rows

    def _sensed_bodies(self) -> Bodies:
        """:meth:`_sensed_rows` in model units."""
        rows = self._sensed_rows()
        if rows is None:
            return EMPTY
        columns = (rows.front, rows.angle, rows.speed)
        return to_bodies(rows.named, columns, rows.size, self.scale, np.array(rows.named, object))

    def _near_rows(self) -> Rows | None:
        """The bodies within the reach: SUMO's vehicles, then the parked learners, then
        the persons (ids prefixed in ``named``), each in the order they departed; one
        region test for all."""
        pos, angle, speed = self._sense_keys
        results = self.api.poi.getContextSubscriptionResults
        res = results(POI_VEHICLES)
        vehicles = sorted(filter(self._sensed.__contains__, res), key=self._sensed.__getitem__)
        people = results(POI_PERSONS)
        persons = sorted(self._on_foot(people, people), key=self._persons.__getitem__)
        parts = [subscription_columns(res, vehicles, pos, angle, speed)] if vehicles else []
        if self._parked:
            parts.append(self._parked_columns())
        if persons:
            parts.append(subscription_columns(people, persons, pos, angle, speed))
        if not parts:
            return None
        ids = list(chain.from_iterable(p[0] for p in parts))
        front, heading, v = (np.concatenate([p[k] for p in parts]) for k in (1, 2, 3))
        keep = (front[:, 0] != INVALID_DOUBLE) & self._reach.near(front)  # (reading.shown)
        if not keep.any():
            return None
        where = np.flatnonzero(keep).tolist()
        split = bisect_left(where, len(ids) - len(persons))
        bodies = [ids[k] for k in where[:split]]  # SUMO's vehicles and parked learners
        walkers = [ids[k] for k in where[split:]]
        self._within[0].update(filter(res.__contains__, bodies))
        self._within[1].update(walkers)
        rows = self._person_rows
        for i in walkers:
            if i not in rows:
                kind = str(self.api.person.getTypeID(i))
                rows[i] = (PERSON_PREFIX + i, kind, self._type_size(kind))
        walking = [rows[i] for i in walkers]
        kinds = [self._type[i] for i in bodies] + [r[1] for r in walking]
        size = [self._size[i] for i in bodies] + [r[2] for r in walking]
        named = bodies + [r[0] for r in walking]
        sizes = np.array(size, dtype=np.float64).T
        return Rows(bodies + walkers, named, front[keep], heading[keep], v[keep], sizes, kinds)

    def _on_foot(self, results: dict, ids) -> list[str]:
        """Of ``ids``, in their order, the persons that departed, are in ``results``
        (subscription results by id) and ride no vehicle."""
        riding, persons = self._riding, self._persons
        return [i for i in ids if i in persons and i in results and not results[i][riding]]

    def sensed_counts(self, departed: dict[str, int]) -> dict[str, int]:
        """SUMO's vehicles and persons that entered the learners' sums at least once: with
        a reach, those that came within it; ``sense=all``: every one that ``departed``."""
        if self.sense_m is None:
            return dict(departed)
        return {"vehicles": len(self._within[0]), "persons": len(self._within[1])}

    def _all_rows(self) -> Rows | None:
        """``sense=all``: every vehicle (sensed or parked learner) SUMO shows, by getters,
        then every person, from its subscription (ids prefixed in ``named``)."""
        parts = []
        if self._sensed or self._parked:
            ids, *columns = shown(*self._others())
            if ids:
                kinds = [self._type[i] for i in ids]
                parts.append(Rows(ids, ids, *columns, [self._size[i] for i in ids], kinds))
        pres = self._person_results
        ids = self._on_foot(pres, self._persons) if self._persons else ()
        if ids:
            (pos, angle, speed), kind = self._sense_keys, self._type_key
            ids, *columns = shown(*subscription_columns(pres, ids, pos, angle, speed))
            if ids:
                named = [PERSON_PREFIX + i for i in ids]
                kinds = [pres[i][kind] for i in ids]
                sizes = [self._person_size[i] for i in ids]
                parts.append(Rows(ids, named, *columns, sizes, kinds))
        if not parts:
            return None
        return Rows(
            *(list(chain.from_iterable(getattr(p, f) for p in parts)) for f in ("ids", "named")),
            *(np.concatenate([getattr(p, f) for p in parts]) for f in ("front", "angle", "speed")),
            np.array([s for p in parts for s in p.size], dtype=np.float64).reshape(-1, 2).T,
            [t for p in parts for t in p.types],
        )

    def _parked_columns(self) -> tuple:
        """``(ids, front, angle, speed)`` of the parked learners, by getters; a held one's
        row is the place it is held at (:mod:`bridge.sumo.losses`)."""
        ids, held = list(self._parked), self._losses.held
        if held and not held.keys().isdisjoint(ids):
            live = self._others_known([i for i in ids if i not in held])
            return with_held(ids, live, {i: held[i].state for i in ids if i in held})
        return self._others_known(ids)


def check_reach(value, origin: str) -> float | None:
    """A reach as the settings give it (metres, or ``"all"``: None), checked."""
    if value == "all":
        return None
    if not (isinstance(value, float) and math.isfinite(value) and value >= 0.0):
        raise ConfigError(f"{origin}: a reach is metres >= 0 or all, got {value!r}")
    return value
