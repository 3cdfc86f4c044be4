"""Where each driven body is going: its destination after an arrival, and the point it
steers for on the way there.

A body's destination R is what its arrivals are measured against (MODEL.md section 11):
after an arrival it is drawn anew in the driving area (the paper's rule), or it is the
next goal of the body's route (a :class:`~bridge.sim.layout.Layout`'s goals and its
``on_arrival``), or the body parks or leaves. In a walled area that is not convex (an
obstacle, an L-shaped square) a straight line to R may cross a wall: there every policy
is handed, in R's place, a point just past the next corner of the shortest path inside the
area (:class:`bridge.core.routing.Router`, :meth:`Goals.steer`), recomputed
every step from where the body is, so a redrawn destination or a body pushed off its path
needs nothing more. With a hold (``route_hold``, :class:`~bridge.core.config.WorldConfig`)
a body keeps the corner it steered for while the way round it is at most that much longer
than the shortest, so that it does not turn back and forth where two ways round an
obstacle are equally long. Intermediate corners are not goals: reaching one is not an
arrival and ends no trip.
"""

from __future__ import annotations

import numpy as np

from bridge.core import routing
from bridge.core.area import Area
from bridge.core.config import RunConfig, WorldConfig
from bridge.core.routing import Router


def route_margin(world: WorldConfig) -> float:
    """How far routes keep a car's centre off the walls: 0.7 car widths (98 for the
    paper's car). More than half a width, so a car driving a route clears the wall; less
    than half a doorway two car widths wide, so such a doorway stays open."""
    return 0.7 * world.car_width


def router_of(world: WorldConfig, area: Area | None = None) -> Router | None:
    """The :class:`~bridge.core.routing.Router` of a world (margin :func:`route_margin`)
    where it has walls and a straight line can cross one (``routing.needed``), else None:
    an unwalled polygon confines nobody and routes nobody.

    Args:
        area: the world's area, if made already (default ``Area.of(world)``).
    """
    area = Area.of(world) if area is None else area
    return Router(area, route_margin(world)) if world.walled and routing.needed(area) else None


class Goals:
    """The routes of the bodies that have one, and the steering of a walled area.

    Args:
        area: where destinations are drawn (:class:`~bridge.core.area.Area`).
        router: the walled area's :class:`~bridge.core.routing.Router`, or None where
            every destination is in sight (a convex area without obstacles).
        routes: a checkpoint's ``{id: [goals, index, on_arrival]}`` (JSON lists).
        past: how far beyond a route's corner the point steered for lies (model units):
            two steps at v_max (:meth:`of`).
        hold: :meth:`bridge.core.routing.Router.choose`'s ``hold`` (model units; 0: every
            step the shortest path's corner).
        corners: a checkpoint's ``{id: corner}``, the corner each body steered for.
    """

    def __init__(
        self,
        area: Area,
        router=None,
        routes: dict | None = None,
        past: float = 2.0,
        hold: float = 0.0,
        corners: dict | None = None,
    ) -> None:
        self.area, self.router, self.past, self.hold = area, router, float(past), float(hold)
        #: id -> [goals [k, 2], index of the goal in use, on_arrival]
        self.routes: dict[str, list] = {
            k: [np.asarray(g, float).reshape(-1, 2), int(i), str(o)]
            for k, (g, i, o) in (routes or {}).items()
        }
        #: id -> the corner it steered for at the last step (index into the router's)
        self.corners: dict[str, int] = {str(k): int(v) for k, v in (corners or {}).items()}

    @staticmethod
    def of(area: Area, config: RunConfig, state: dict | None = None) -> Goals:
        """The goals of a run in ``area``, routed by :func:`router_of`; ``state``: a
        checkpoint's (its ``routes`` and ``corners``)."""
        model, state = config.model, state or {}
        router = router_of(config.world, area)
        past, hold = 2.0 * model.eps * model.v_max, config.world.route_hold or 0.0
        return Goals(area, router, state.get("routes"), past, hold, state.get("corners"))

    def follow(self, vid: str, route: np.ndarray, on_arrival: str) -> None:
        """Body ``vid`` drives ``route`` ``[k, 2]`` from its first goal."""
        self.routes[vid] = [route, 0, on_arrival]

    def forget(self, ids) -> None:
        """Bodies that left."""
        for i in ids:
            self.routes.pop(i, None)
            self.corners.pop(i, None)

    def steer(self, ids, r: np.ndarray, dest: np.ndarray) -> np.ndarray:
        """What each body ``ids [n]`` drives at, ``[n, 2]``: its destination ``dest`` where
        it is in sight from ``r`` ``[n, 2]``; else a corner c of a path there, the one it
        steered for the step before or the next of its shortest path
        (:meth:`bridge.core.routing.Router.choose`), carried :attr:`past` further along
        the ray from r through c.

        Not the corner itself: a policy that slows to arrive (the baselines, within a step
        of their goal) would crawl up to every corner and never pass it. Only a little
        past it, so the point stays inside the area (a corner is the route's margin off
        every wall), where JuPedSim needs its targets.
        """
        if self.router is None or not len(r):
            return dest
        if self.hold > 0:
            names, held = [str(i) for i in ids], self.corners
            kept = np.array([held.get(i, -1) for i in names]) if held else None
            k = self.router.choose(r, dest, kept, self.hold)
            held.update(zip(names, k.tolist(), strict=True))  # (the other policies' stay)
        else:
            k = self.router.choose(r, dest)
        corner = self.router.points(k, dest)
        to = corner - r
        near = np.hypot(to[:, 0], to[:, 1])
        bent = np.flatnonzero((corner != dest).any(1) & (near > 0.0))
        if not len(bent):
            return corner
        out = corner.copy()
        out[bent] += to[bent] * (self.past / near[bent])[:, None]
        return out

    def after_arrivals(self, ids, slots, arrived, dest, rng) -> dict[str, list]:
        """Each arrived body's next destination, written into ``dest`` (a copy the caller
        owns, indexed by slot): drawn from ``rng``, the next goal of its route, or none.

        Args:
            ids: ``[n]`` the step's bodies; slots: ``[n]`` their rows of ``dest``;
                arrived: ``[n]`` bool.

        Returns:
            ``{"stop": ids, "leave": ids}``: the bodies whose route ended there.
        """
        done: dict[str, list] = {"stop": [], "leave": []}
        for j in np.flatnonzero(arrived):
            k, i = slots[j], ids[j]
            self.corners.pop(str(i), None)  # a new destination: the shortest way to it
            route = self.routes.get(i) if self.routes else None
            if route is None:  # the paper's rule
                dest[k] = self.area.sample(rng)
                continue
            goals, index, on = route
            if index + 1 < len(goals):
                route[1] = index + 1
            elif on == "next":
                route[1] = 0
            elif on == "redraw":
                del self.routes[i]
                dest[k] = self.area.sample(rng)
                continue
            else:
                done[on].append(i)
                continue
            dest[k] = goals[route[1]]
        return done

    def state(self) -> dict:
        """The routes as JSON lists (a checkpoint's ``routes``)."""
        return {k: [g.tolist(), i, o] for k, (g, i, o) in self.routes.items()}
