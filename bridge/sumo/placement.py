"""Where SUMO looks when the bridge places a learner: ``moveToXY``'s ``matchThreshold``.

The bridge moves every placed learner with ``moveToXY(keepRoute=2)`` every step, exactly
to its (x, y) however far from any lane. SUMO first looks for a lane to map the vehicle
onto among the edges within ``matchThreshold`` of that point (100 m unless told), scoring
every lane of them (``libsumo::Helper::moveToXYMap``), and then keeps the vehicle on the
winning lane only where it overlaps it: its distance to the lane's centre line below half
the lane's width plus half its own (``MSVehicle::Influencer::postProcessRemoteControl``);
elsewhere it is off-road. So a lane farther than that never holds a learner, yet with the
default threshold SUMO scores every lane within 100 m of each learner at every step: in a
city about 90 000 instructions a call, 40 % of the bridge's own cost per step (bench.md
round 17).

The threshold the bridge passes (:func:`match_threshold`) is half the widest lane's width
plus half the widest learner's, plus :data:`SLACK_M`: every lane a learner can overlap is
still a candidate, so a learner off every lane is off-road, exactly at its (x, y), as with
the default (every golden digest; the real cities' A runs: SUMO's trips as plain SUMO's).
Over a street the choice can differ: SUMO scores a candidate's distance relative to the
farthest candidate's (capped at 3.2 m) and counts whether its edge is on the vehicle's
route (which a far match replaced), so with fewer candidates it may pick another of the
lanes a learner overlaps, or none (Doerpfeld B, scenarios/README.md: 50.7 % of
learner-steps on a lane, 44.6 % with the default). Nothing here imports libsumo.
"""

from __future__ import annotations

#: moveToXY's keepRoute: 2 lets the vehicle leave the road network; any lane may be used
FREE_PLACEMENT = 2
#: beyond the widest overlap (m): SUMO's shapes carry POSITION_EPS (0.1 m) of slack
SLACK_M = 1.0


def match_threshold(api, learner_types) -> float:
    """``matchThreshold`` (m) for placing the learners of ``learner_types`` (vType ids;
    those SUMO does not know are skipped) in the running simulation ``api``: half the
    widest lane's width plus half the widest learner's, plus :data:`SLACK_M`."""
    lanes, types = api.lane, api.vehicletype
    widest_lane = max(map(lanes.getWidth, lanes.getIDList()), default=0.0)
    known = set(types.getIDList())
    widest = max((types.getWidth(t) for t in learner_types if t in known), default=0.0)
    return 0.5 * (widest_lane + widest) + SLACK_M
