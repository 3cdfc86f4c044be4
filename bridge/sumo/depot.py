"""The hidden depot: where learning vehicles depart, on any net, without the user's help.

A vehicle that has never been on a lane crashes SUMO (FCD output, road queries:
bridge/sumo/SUMO.md), so a learner must first depart onto a lane and be moved off-road
one step later. No lane of the user's net will do: a learner departing there would share
it with SUMO's traffic for a step. So the bridge gives SUMO, through its own command-line
options, files the user never writes:

- a second net file (SUMO accepts ``--net-file a.net.xml,b.net.xml``) with one 10 km edge
  ``bridge.depot`` 1 km below both the net's boundary and the driving polygon, so no
  free-moving vehicle is ever captured onto it;
- an additional file defining the route ``bridge.depot`` on it;
- copies of the route (and additional) files that define learners or a learning vType,
  in which every learning vehicle, trip or flow departs on that route at rest
  (``departPos="free"``, ``departSpeed="0"``) whatever routing it had, and draws no random
  number from the streams SUMO's own traffic uses: ``speedFactor="1"`` (else SUMO draws it
  from the vType's ``speedDev``, out of the stream every car's factor comes from), and the
  learning vType follows IDM (Krauss dawdles, drawing from the lane's random stream at
  every step, even with ``sigma="0"``, and lanes share 64 streams: one step on the depot
  would change the time losses of SUMO cars elsewhere). Neither matters to a learner:
  the bridge sets its position and speed every step;
- in those copies every learning vType has a *depot twin*, the same vType with
  ``timeToTeleport="-1"``, which a learner wears while it waits on the depot
  (:func:`depot_type`): a learner stands there, and SUMO would take the front one for
  jammed after ``--time-to-teleport`` (in a resume's replay to the checkpoint, or a long
  wait for a spawn) and teleport it;
- in those copies every learning vType gets ``<param key="has.tripinfo.device"
  value="false"/>`` unless it sets that param itself: SUMO's tripinfo output and its
  statistics (``--duration-log.statistics``, ``--statistic-output``), which average over
  the tripinfo devices, leave the learners out. A user who wants them in writes
  ``value="true"`` on the learning vType. No vType gets an FCD device: the bridge writes
  the run's FCD itself (:mod:`bridge.sumo.frames`).

Other files are passed on unchanged; a copy is written plain (a gzip'd input is read
through :func:`bridge.sumo.files.parse_xml`), its ``<include>`` s inlined, and its
relative ``file`` attributes (detector outputs) made absolute. Pure functions of the
parsed scenario; nothing here imports libsumo.
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
from pathlib import Path

from bridge.core.errors import ConfigError
from bridge.sumo.files import VEHICLE_TAGS, parse_xml, seconds

EDGE_ID = "bridge.depot"
ROUTE_ID = "bridge.depot"
DEPOT_LENGTH_M = 10_000.0  # 1,000+ learners (length + minGap 7.7 m each) depart in one step
DEPOT_DISTANCE_M = 1_000.0  # below the net and the polygon
LANE_OFFSET_M = 1.6  # the lane centre lies half a (3.2 m) lane right of the edge's axis
# a learner's own routing and departure, replaced by the depot's
ROUTING_ATTRS = (
    "route",
    "from",
    "to",
    "via",
    "fromJunction",
    "toJunction",
    "viaJunctions",
    "fromTaz",
    "toTaz",
    "fromXY",
    "toXY",
    "viaXY",
    "fromLonLat",
    "toLonLat",
    "viaLonLat",
    "departEdge",
    "arrivalEdge",
    "departLane",
    "departPos",
    "departSpeed",
    "departPosLat",
    "arrivalLane",
    "arrivalPos",
    "arrivalSpeed",
    "arrivalPosLat",
    "speedFactor",
)
ROUTING_CHILDREN = ("route", "routeDistribution", "stop")
STAY_PARAM = "bridge.stay"
# the learning vType's car-following model: one that draws no random numbers
LEARNING_TYPE = (("carFollowModel", "IDM"),)
#: the learning vType's param that keeps learners out of SUMO's tripinfo and statistics
TRIPINFO_PARAM = "has.tripinfo.device"
#: the prefix of a learning vType's depot twin (:func:`depot_type`)
DEPOT_TYPE_PREFIX = "bridge.depot."
DEPARTURE = (
    ("route", ROUTE_ID),
    ("departLane", "0"),
    ("departPos", "free"),
    ("departSpeed", "0"),
    ("speedFactor", "1"),
)


def depot_y(boundary: tuple[float, float, float, float], polygon) -> float:
    """The depot's axis (m): 1 km below the lowest of the net's boundary and the polygon."""
    low = min([boundary[1]] + [y for _, y in polygon])
    return low - DEPOT_DISTANCE_M


#: the depot net's ``<net>`` attributes where the user's net gives none
NET_ATTRIBUTES = (("version", "1.20"), ("junctionCornerDetail", "5"), ("limitTurnSpeed", "5.50"))


def net_xml(location: dict[str, str], boundary, polygon, attributes=()) -> str:
    """The depot's net file, in the user's net's coordinates (its ``<location>`` copied, so
    SUMO combines both nets with the same offset and projection) and with its ``<net>``
    ``attributes`` (``(name, value)`` pairs; none: :data:`NET_ATTRIBUTES`): SUMO keeps
    those of the last net it loads, and a net's ``version`` changes how SUMO simulates it
    (bridge/sumo/SUMO.md)."""
    y = depot_y(boundary, polygon)
    x0 = 0.5 * (boundary[0] + boundary[2]) - 0.5 * DEPOT_LENGTH_M
    x1 = x0 + DEPOT_LENGTH_M
    lane_y = y - LANE_OFFSET_M
    loc = " ".join(f'{k}="{_esc(v)}"' for k, v in location.items())
    net = " ".join(f'{k}="{_esc(v)}"' for k, v in attributes or NET_ATTRIBUTES)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<!-- written by bridge (bridge/sumo/depot.py): learners depart here and are moved off-road -->
<net {net}>
    <location {loc}/>
    <edge id="{EDGE_ID}" from="{EDGE_ID}.start" to="{EDGE_ID}.end" priority="-1">
        <lane id="{EDGE_ID}_0" index="0" speed="13.89" length="{DEPOT_LENGTH_M:.2f}" \
shape="{x0:.2f},{lane_y:.2f} {x1:.2f},{lane_y:.2f}"/>
    </edge>
    <junction id="{EDGE_ID}.end" type="dead_end" x="{x1:.2f}" y="{y:.2f}" \
incLanes="{EDGE_ID}_0" intLanes="" shape="{x1:.2f},{y - 3.2:.2f} {x1:.2f},{y:.2f}"/>
    <junction id="{EDGE_ID}.start" type="dead_end" x="{x0:.2f}" y="{y:.2f}" \
incLanes="" intLanes="" shape="{x0:.2f},{y:.2f} {x0:.2f},{y - 3.2:.2f}"/>
</net>
"""


ROUTE_XML = f"""<?xml version="1.0" encoding="UTF-8"?>
<!-- written by bridge (bridge/sumo/depot.py): the learners' route -->
<additional>
    <route id="{ROUTE_ID}" edges="{EDGE_ID}"/>
</additional>
"""


def depot_type(type_id: str) -> str:
    """The id of a learning vType's depot twin: the same vType with ``timeToTeleport="-1"``,
    which a learner has while it waits on the depot (there it stands: IDM at a learner's
    speeds does not set off, so SUMO would take the front one for jammed after
    ``--time-to-teleport`` and teleport it; bridge/sumo/SUMO.md)."""
    return DEPOT_TYPE_PREFIX + type_id


def depot_twin(vtype: ET.Element) -> ET.Element:
    """A learning ``<vType>`` element's depot twin (:func:`depot_type`)."""
    twin = copy.deepcopy(vtype)
    twin.set("id", depot_type(vtype.get("id", "")))
    twin.set("timeToTeleport", "-1")
    twin.tail = vtype.tail
    return twin


def _is_learner(el: ET.Element, learner_types: set[str]) -> bool:
    return el.tag in VEHICLE_TAGS and el.get("type") in learner_types


def _is_learning_type(el: ET.Element, learner_types: set[str]) -> bool:
    return el.tag == "vType" and el.get("id") in learner_types


def has_learners(root: ET.Element, learner_types: set[str]) -> bool:
    """Whether a file defines learners or a learning vType (then it is copied)."""
    return any(_is_learner(el, learner_types) for el in root) or any(
        _is_learning_type(el, learner_types) for el in root.iter("vType")
    )


def rewrite_learners(root: ET.Element, learner_types: set[str], base: Path | None = None):
    """A route or additional file's root in which every learner departs at rest on the
    depot and every learning vType follows IDM and has its depot twin (:func:`depot_twin`,
    defined next to it, outside any vTypeDistribution, so SUMO has it as soon as the vType).

    A new root element holding the input's elements, which are changed in place (learning
    vTypes, ``file`` attributes): give it a freshly parsed tree.

    Args:
        base: the original file's folder: relative ``file`` attributes are resolved
            against it (the copy lives elsewhere).
    """
    out = ET.Element(root.tag, dict(root.attrib))
    out.text, out.tail = root.text, root.tail
    for el in root:
        if base is not None:
            for sub in el.iter():
                f = sub.get("file")
                if f and not Path(f).is_absolute():
                    sub.set("file", str((base / f).resolve()))
        # learning vTypes, also inside a vTypeDistribution
        twins = []
        for vt in [v for v in el.iter("vType") if _is_learning_type(v, learner_types)]:
            for k, v in LEARNING_TYPE:
                vt.set(k, v)
            for child in [c for c in vt if c.tag.startswith("carFollowing-")]:
                vt.remove(child)
            if not any(p.get("key") == TRIPINFO_PARAM for p in vt.iter("param")):
                ET.SubElement(vt, "param", {"key": TRIPINFO_PARAM, "value": "false"})
            twins.append(depot_twin(vt))
        if _is_learner(el, learner_types):
            attrs = {k: v for k, v in el.attrib.items() if k not in ROUTING_ATTRS}
            tag = "vehicle" if el.tag == "trip" else el.tag
            new = ET.SubElement(out, tag, {**attrs, **dict(DEPARTURE)})
            new.text, new.tail = el.text, el.tail
            for child in el:
                if child.tag not in ROUTING_CHILDREN:
                    new.append(_plain_stay(child))
        else:
            out.append(el)
        out.extend(twins)
    return out


def _plain_stay(el: ET.Element) -> ET.Element:
    """A learner's child element, its ``bridge.stay`` param in plain seconds (the backend
    reads it from SUMO as a number; the scenario accepts SUMO's clock format too)."""
    value = el.get("value", "")
    if el.tag == "param" and el.get("key") == STAY_PARAM and ":" in value:
        try:
            el.set("value", repr(seconds(value)))
        except ValueError:
            pass  # refused at load (bridge.sumo.learners)
    return el


def sumo_options(scenario, folder: Path) -> list[str]:
    """Write the depot's files into ``folder``; SUMO's options that load them with the
    scenario (they replace the sumocfg's net, route and additional file lists).

    Args:
        scenario: a :class:`bridge.sumo.scenario.Scenario`.
        folder: an existing folder that lives as long as the SUMO run (SUMO reads route
            files as the simulation goes).
    """
    if EDGE_ID in scenario.net_edges:
        raise ConfigError(
            f"net-file {scenario.net_file}: has an edge '{EDGE_ID}', the id the "
            "bridge keeps for its depot; rename it"
        )
    folder = Path(folder)
    net = folder / "bridge.depot.net.xml"
    net.write_text(
        net_xml(
            dict(scenario.net_location),
            scenario.net_boundary,
            scenario.polygon_m,
            scenario.net_attributes,
        )
    )
    route = folder / "bridge.depot.add.xml"
    route.write_text(ROUTE_XML)
    types = set(scenario.learner_type_ids)

    def copied(paths, kind):
        files = []
        for k, path in enumerate(paths):
            if path in scenario.learner_files:
                root = parse_xml(path, f"{kind} file")
                name = path.name[: -len(".gz")] if path.name.endswith(".gz") else path.name
                target = folder / f"{kind}-{k}-{name}"
                ET.ElementTree(rewrite_learners(root, types, path.parent)).write(
                    target, encoding="UTF-8", xml_declaration=True
                )
                path = target
            files.append(str(Path(path).resolve()))
        return files

    args = ["--net-file", ",".join((str(scenario.net_file.resolve()), str(net.resolve())))]
    args += [
        "--additional-files",
        ",".join([str(route.resolve())] + copied(scenario.additional_files, "add")),
    ]
    routes = copied(scenario.route_files, "routes")
    if routes:
        args += ["--route-files", ",".join(routes)]
    return args


def _esc(text: str) -> str:
    return text.replace("&", "&amp;").replace('"', "&quot;").replace("<", "&lt;")
