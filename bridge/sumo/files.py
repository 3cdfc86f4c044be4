"""SUMO's input files as the bridge reads them, as SUMO 1.28 reads them: a ``.sumocfg``
with its net, route and additional file lists (comma-separated), XML gzip'd or not with
its ``<include>`` s, times in seconds or clock format, numbers and shapes in SUMO's
syntax, SUMO's rule for the order of route files, and the SUMO defaults the bridge
relies on.

Pure parsing with ``xml.etree`` (no libsumo): every bad input is reported as a
:class:`~bridge.core.errors.ConfigError` naming the file (and element or attribute).
The scenario (:mod:`bridge.sumo.scenario`) and the analysis (:mod:`bridge.analysis.fcd`)
read SUMO's files through this one reader.
"""

from __future__ import annotations

import functools
import gzip
import math
import xml.etree.ElementTree as ET
import zlib
from dataclasses import dataclass
from pathlib import Path
from xml.parsers import expat

import numpy as np

from bridge.core.errors import ConfigError

#: SUMO 1.28's size of a passenger car (m): what a vType of vClass ``passenger`` (SUMO's
#: default vClass) gets where it gives no ``length`` or ``width`` (bridge/sumo/SUMO.md)
PASSENGER_LENGTH_M, PASSENGER_WIDTH_M = 5.0, 1.8

#: the top-level elements of a route file that SUMO sorts by departure
ROUTE_TAGS = ("vehicle", "trip", "flow", "person", "personFlow", "container", "containerFlow")
#: the elements that are (or make) vehicles
VEHICLE_TAGS = ("vehicle", "trip", "flow")
#: a sumocfg's short option names of the file lists
FILE_ALIASES = {"n": "net-file", "r": "route-files", "a": "additional-files"}
#: SUMO's default ``--seed`` (1.28: a run without one draws from this seed)
SUMO_DEFAULT_SEED = 23423
#: SUMO's default ``--route-steps`` (s): route files are read this far ahead of the clock
ROUTE_STEPS_S = 200.0
#: the first bytes of a gzip stream: SUMO reads any input file gzip'd, whatever its name
GZIP_MAGIC = b"\x1f\x8b"
#: how deep ``<include href>`` may nest (a deeper chain is taken as a loop)
MAX_INCLUDE_DEPTH = 16
#: what a route file may hold beyond its entries' order, told by its bytes (:func:`marked`):
#: a bridge param or poly type, a vType or vTypeDistribution, a poly, an include, an entity
#: or character reference that could spell one, or a NUL (UTF-16 or UTF-32 text, which
#: these bytes would not match)
MARKS = (
    b"bridge.", b"<vType", b"vTypeDistribution", b"<poly", b"<include", b"&#", b"<!ENTITY",
    b"\x00",
)  # fmt: skip
#: the characters XML writes as entity references in an attribute value
ESCAPED = frozenset("<>&\"'")


@dataclass(frozen=True)
class SumoConfig:
    """A ``.sumocfg``'s options, its file lists resolved against its folder.

    Attributes:
        path: the ``.sumocfg``.
        values: option name -> value text (short aliases mapped to the long names).
        net_files, route_files, additional_files: the files it names, in order.
    """

    path: Path
    values: dict[str, str]
    net_files: tuple[Path, ...]
    route_files: tuple[Path, ...]
    additional_files: tuple[Path, ...]

    def number(self, key: str, default, positive: bool = False) -> float:
        """Time option ``key`` (begin, end, step-length, route-steps) in seconds, plain or
        clock format (:func:`seconds`); ``default`` when not given.

        Raises:
            ConfigError: not a time, not finite, or (``positive``) not > 0.
        """
        if key not in self.values:
            return default
        text = self.values[key]
        try:
            v = seconds(text)
        except ValueError:
            raise ConfigError(f"sumocfg {self.path}: {key} {text!r} is not a number") from None
        if not math.isfinite(v) or (positive and v <= 0):
            raise ConfigError(f"sumocfg {self.path}: {key} must be a finite positive number")
        return v

    def flag(self, key: str) -> bool:
        """Boolean option ``key`` as SUMO reads one (``true``/``false``, ``yes``/``no``,
        ``on``/``off``, ``1``/``0``, ``x``/``-``; case aside); False when not given.

        Raises:
            ConfigError: another value.
        """
        text = self.values.get(key, "false").strip().lower()
        if text in ("true", "yes", "on", "1", "x"):
            return True
        if text in ("false", "no", "off", "0", "-"):
            return False
        raise ConfigError(f"sumocfg {self.path}: {key} {self.values[key]!r} is not a boolean")

    def scale(self) -> float:
        """The ``<scale>`` option (SUMO's demand factor, :func:`scale_value`), 1 when not
        given."""
        return scale_value(self.values.get("scale", "1"), f"sumocfg {self.path}")

    def seed(self) -> int | None:
        """The ``<seed>`` option, or None when not given.

        Raises:
            ConfigError: not an integer >= 0.
        """
        if "seed" not in self.values:
            return None
        text = self.values["seed"]
        try:
            seed = int(text)
        except ValueError:
            raise ConfigError(f"sumocfg {self.path}: seed {text!r} is not an integer") from None
        if seed < 0:
            raise ConfigError(f"sumocfg {self.path}: seed must be >= 0, got {seed}")
        return seed


def scale_value(text: str, where: str) -> float:
    """SUMO's ``--scale`` (its demand factor: every vehicle of the route files, learners
    too) from its text.

    Raises:
        ConfigError: not a number >= 0 (one line starting with ``where``).
    """
    try:
        v = float(text)
    except ValueError:
        v = -1.0
    if not v >= 0:
        raise ConfigError(f"{where}: scale {text!r} is not a number >= 0")
    return v


def read_sumocfg(path: str | Path) -> SumoConfig:
    """A ``.sumocfg``'s options and file lists (the files themselves are not read).

    Raises:
        ConfigError: the file is missing, unreadable, malformed or not a configuration.
    """
    cfg = Path(path)
    root = parse_xml(cfg, "sumocfg")
    if root.tag not in ("configuration", "sumoConfiguration"):
        raise ConfigError(f"sumocfg {cfg}: root element is <{root.tag}>, not <configuration>")
    values = {}
    for el in root.iter():  # options in sections or flat
        if el is root or "value" not in el.attrib:
            continue
        values[FILE_ALIASES.get(el.tag, el.tag)] = el.get("value")
    base = cfg.parent
    return SumoConfig(
        cfg,
        values,
        file_list(values.get("net-file"), base),
        file_list(values.get("route-files"), base),
        file_list(values.get("additional-files"), base),
    )


def file_list(text: str | None, base: Path) -> tuple[Path, ...]:
    """A SUMO file list -> paths; relative names are taken from ``base``.

    As SUMO 1.28 splits it: on commas only, each name stripped of surrounding blanks (a
    space inside a name is part of it: SUMO reads ``"a.rou.xml b.rou.xml"`` as one file).
    """
    if not text:
        return ()
    names = [part.strip() for part in text.split(",") if part.strip()]
    return tuple((base / n) if not Path(n).is_absolute() else Path(n) for n in names)


def parse_xml(path: Path, what: str) -> ET.Element:
    """The root element of an XML file, as SUMO reads it: gzip'd or not (told by its first
    bytes, not its name), each ``<include href="...">`` replaced by the included file's
    elements (its ``href`` relative to the including file); ``what`` names the file's role
    in errors.

    Raises:
        ConfigError: missing, not a file, unreadable, malformed, or a bad include.
    """
    return _parse(Path(path), what, 0)


def _parse(path: Path, what: str, depth: int) -> ET.Element:
    return _tree(read_bytes(path, what), path, what, depth)


def read_bytes(path: Path, what: str) -> bytes:
    """A file's bytes, gunzipped where its first bytes say so (``what``: its role, for
    errors as :func:`parse_xml`'s)."""
    if not path.exists():
        raise ConfigError(f"{what} {path} does not exist")
    if not path.is_file():
        raise ConfigError(f"{what} {path} is not a file")
    try:
        data = path.read_bytes()
        return gzip.decompress(data) if data[:2] == GZIP_MAGIC else data
    except (EOFError, gzip.BadGzipFile, zlib.error) as e:
        raise ConfigError(f"{what} {path} is a broken gzip file: {e}") from None
    except OSError as e:
        raise ConfigError(f"cannot read {what} {path}: {e.strerror}") from None


def _tree(data: bytes, path: Path, what: str, depth: int) -> ET.Element:
    try:
        root = ET.fromstring(data)
    except ET.ParseError as e:
        raise ConfigError(f"{what} {path} is malformed XML: {e}") from None
    _expand_includes(root, path, what, depth)
    return root


def parse_data(path: Path, data: bytes, what: str) -> ET.Element:
    """:func:`parse_xml` of a file whose bytes (:func:`read_bytes`) are read already."""
    return _tree(data, path, what, 0)


def marked(data: bytes) -> bool:
    """Whether a route file's bytes may hold more than its entries' order: one of
    :data:`MARKS`. A file with none defines no vType, no distribution, no poly, no bridge
    param and includes nothing."""
    return any(mark in data for mark in MARKS)


def mentions(data: bytes, names) -> bool:
    """Whether a route file's bytes may name one of ``names`` (vType or distribution ids):
    one's own UTF-8 bytes are in them, or one holds a character XML escapes and they hold
    an entity reference, or one is not ASCII and neither are they (another encoding)."""
    for name in names:
        escaped = not ESCAPED.isdisjoint(name) and b"&" in data
        other_encoding = not (name.isascii() or data.isascii())
        if name.encode() in data or escaped or other_encoding:
            return True
    return False


def checked_route(path: Path, data: bytes, root, names, begin=0.0, route_steps=ROUTE_STEPS_S):
    """A route file's tree, checked as SUMO would drop none of its entries
    (:func:`check_sorted`): ``root`` (parsed already: :func:`marked`), or parsed now if
    it :func:`mentions` one of ``names`` (the learning vTypes and the distributions holding
    one); else the file holds nothing the bridge reads but its entries' order: it is only
    scanned (:func:`scan_route_file`) and None comes back.

    Raises:
        ConfigError: as :func:`parse_xml` and :func:`check_sorted` do.
    """
    if root is None and mentions(data, names):
        root = parse_data(path, data, "route-file")
    if root is None:
        scan_route_file(path, data, begin, route_steps)
    else:
        check_sorted(path, root, begin, route_steps)
    return root


def scan_route_file(path: Path, data: bytes, begin: float = 0.0, route_steps=ROUTE_STEPS_S):
    """Check a route file SUMO would drop none of the entries of (:func:`check_order`)
    without building its tree: for a file of which the bridge reads nothing else (neither
    :func:`marked` nor :func:`mentions` a learning vType).

    A city's route files hold thousands of vehicles and persons the bridge only checks
    the order of: expat (the parser ``xml.etree`` uses, its namespace handling too) hands
    the top-level entries to :class:`DropRule` one by one. As many instructions to parse
    as the tree (a Python call per element where the tree builder makes an element), but
    nothing of the entries kept (a tree holds 8x the file's bytes) and no walks over them
    later (Bologna Acosta's load: 0.92 G instructions before, 0.81 G; bench.md round 23).

    Raises:
        ConfigError: as :func:`parse_xml` and :func:`check_sorted` do.
    """
    parser = expat.ParserCreate(namespace_separator="}")
    if route_steps > 0:  # (else the file is only checked to be well-formed)
        order, depth = DropRule(path, begin), 0

        def start(tag, attributes):
            nonlocal depth
            if depth == 1 and tag in ROUTE_TAGS:
                order.add(tag, attributes.get)
            depth += 1

        def end(tag):
            nonlocal depth
            depth -= 1

        parser.StartElementHandler, parser.EndElementHandler = start, end
    try:
        parser.Parse(data, True)
    except expat.ExpatError as e:
        raise ConfigError(f"route-file {path} is malformed XML: {e}") from None


def _expand_includes(root: ET.Element, path: Path, what: str, depth: int) -> None:
    """Replace each top-level ``<include href>`` of ``root`` by the included root's
    children, in place."""
    if not any(el.tag == "include" for el in root):
        return
    if depth >= MAX_INCLUDE_DEPTH:
        raise ConfigError(f"{what} {path}: includes nest deeper than {MAX_INCLUDE_DEPTH}")
    children = list(root)
    for el in children:
        root.remove(el)
    for el in children:
        if el.tag != "include":
            root.append(el)
            continue
        href = el.get("href")
        if not href:
            raise ConfigError(f"{what} {path}: <include> without href")
        target = Path(href) if Path(href).is_absolute() else path.parent / href
        root.extend(list(_parse(target, f"{what} {path}: included file", depth + 1)))


def float_attr(el: ET.Element, name: str, where: str, default: float | None = None) -> float:
    """Attribute ``name`` of ``el`` as a finite number (``default`` when absent).

    Raises:
        ConfigError: absent without a default, not a number, or not finite.
    """
    text = el.get(name)
    if text is None:
        if default is None:
            raise ConfigError(f"{where}: missing attribute {name}")
        return default
    try:
        v = float(text)
    except ValueError:
        raise ConfigError(f"{where}: {name}={text!r} is not a number") from None
    if not math.isfinite(v):
        raise ConfigError(f"{where}: {name}={text!r} is not finite")
    return v


def parse_shape(text: str, where: str) -> tuple[tuple[float, float], ...]:
    """A SUMO ``shape`` (``"x,y x,y ..."``, each point optionally ``x,y,z``) -> ``((x,
    y), ...)``; z is dropped.

    Raises:
        ConfigError: naming the first bad point.
    """
    points = []
    for token in text.split():
        parts = token.split(",")
        try:
            if len(parts) not in (2, 3):
                raise ValueError
            x, y = float(parts[0]), float(parts[1])
        except ValueError:
            raise ConfigError(f"{where}: bad shape point {token!r}") from None
        points.append((x, y))
    return tuple(points)


#: SUMO's spellings of a true boolean (a ``<poly geo=...>``)
GEO_TRUE = ("1", "true", "yes", "on")


def typed_polys(trees, poly_type: str) -> list:
    """``[(path, element)]`` of every ``<poly type=poly_type>`` of ``trees`` (``[(path,
    root element)]``), in file order."""
    return [
        (path, el)
        for path, root in trees
        for el in root.iter("poly")
        if el.get("type") == poly_type
    ]


def poly_points(
    shape: str, geo: str, location: dict, where: str
) -> tuple[tuple[float, float], ...]:
    """A ``<poly>``'s shape in the net's coordinates (m): as given, or with ``geo`` true
    (``"lon,lat lon,lat ..."``, degrees) through the net's projection, as SUMO converts
    it: the ``<location>``'s ``projParameter`` projection (pyproj), plus its ``netOffset``.

    Args:
        shape, geo: the element's attributes; location: the net's ``<location>``
            attributes (:func:`net_location`); where: how messages name the element.

    Raises:
        ConfigError: a bad point, or a geo shape in a net without a projection.
    """
    points = parse_shape(shape, where)
    if geo.strip().lower() not in GEO_TRUE:
        return points
    proj = location.get("projParameter", "!").strip()
    if proj in ("", "!"):
        raise ConfigError(
            f"{where}: a geo shape (lon, lat), and the net has no geo-projection "
            f"(projParameter {proj!r}) to convert it with; give net coordinates"
        )
    try:
        offset = tuple(float(v) for v in location.get("netOffset", "0,0").split(","))
        x, y = _projection(proj)(*np.array(points, np.float64).reshape(-1, 2).T)
    except Exception as e:  # pyproj's CRSError, a bad netOffset
        raise ConfigError(f"{where}: cannot convert its geo shape ({e})") from None
    return tuple(zip((x + offset[0]).tolist(), (y + offset[1]).tolist(), strict=True))


@functools.cache
def _projection(proj: str):
    import pyproj

    return pyproj.Proj(proj)


def xy_list(text: str) -> tuple[tuple[float, float], ...]:
    """SUMO's point syntax ``"x,y x,y ..."`` -> finite 2-D points (at least one).

    Raises:
        ValueError: a point without exactly two numbers, a non-finite one, or none.
    """
    points = []
    for token in text.split():
        x, y = (float(c) for c in token.split(","))  # ValueError unless exactly two
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError
        points.append((x, y))
    if not points:
        raise ValueError
    return tuple(points)


def net_location(net_root: ET.Element, net: Path) -> tuple[dict[str, str], tuple]:
    """A net's ``<location>`` attributes and its ``convBoundary`` ``(xmin, ymin, xmax,
    ymax)`` (m).

    Raises:
        ConfigError: no ``<location convBoundary>``, or not four finite numbers.
    """
    loc = net_root.find("location")
    if loc is None or loc.get("convBoundary") is None:
        raise ConfigError(f"net-file {net}: no <location convBoundary=...> (not a SUMO net?)")
    try:
        boundary = tuple(float(v) for v in loc.get("convBoundary").split(","))
    except ValueError:
        boundary = ()
    if len(boundary) != 4 or not all(map(math.isfinite, boundary)):
        raise ConfigError(f"net-file {net}: bad convBoundary {loc.get('convBoundary')!r}")
    return dict(loc.attrib), boundary


def seconds(text: str) -> float:
    """A SUMO time -> seconds: plain seconds (``"90.5"``) or clock format, ``"h:m:s"`` or
    ``"d:h:m:s"`` (``"14:13:00"``, ``"1:02:03:04"``; the seconds may have decimals), as
    SUMO 1.28 reads it (``"m:s"`` it refuses).

    Raises:
        ValueError: none of these, or not finite.
    """
    text = text.strip()
    parts = text.split(":")
    if len(parts) == 1:
        v = float(text)
    elif len(parts) in (3, 4):
        sign = -1.0 if parts[0].startswith("-") else 1.0
        whole = [abs(int(p)) for p in parts[:-1]]
        factors = (86400, 3600, 60)[-len(whole) :]
        v = sign * (sum(f * w for f, w in zip(factors, whole, strict=True)) + float(parts[-1]))
    else:
        raise ValueError(text)
    if not math.isfinite(v):
        raise ValueError(text)
    return v


def time_ms(t: float) -> int:
    """Seconds -> SUMO's integer milliseconds (``string2time`` rounds half up)."""
    return math.floor(t * 1000 + 0.5)


def departure_time(tag: str, get, begin: float = 0.0) -> float | None:
    """A route file entry's departure time (s): a vehicle's, trip's, person's or
    container's ``depart``, a flow's ``begin`` (``begin``, the simulation's, when absent);
    None for one with no time (``triggered``, ``now``, ``begin`` and the like).

    Args:
        tag: the entry's element name; get: its attributes' ``get``.
    """
    flow = tag in ("flow", "personFlow", "containerFlow")
    text = get("begin") if flow else get("depart")
    if text is None:
        return begin if flow else None
    try:
        return seconds(text)
    except ValueError:
        return None


def check_sorted(
    path: Path, root: ET.Element, begin: float = 0.0, route_steps: float = ROUTE_STEPS_S
) -> None:
    """Refuse a route file of which SUMO 1.28 would drop an entry (bridge/sumo/SUMO.md,
    measured with the ``sumo`` binary, tests/test_city.py): :func:`check_order` of its
    root's children."""
    entries = ((el.tag, el.get) for el in root if el.tag in ROUTE_TAGS)
    check_order(path, entries, begin, route_steps)


def check_order(path: Path, entries, begin: float = 0.0, route_steps=ROUTE_STEPS_S) -> None:
    """Refuse a route file of which SUMO 1.28 would drop an entry.

    SUMO's rule, per route file, in file order: every vehicle, trip, flow, person,
    personFlow, container and containerFlow with a departure time (its ``depart``; a
    flow's ``begin``) earlier, in integer ms, than the last one *kept* before it is
    dropped with the warning "Route file should be sorted by departure time, ignoring
    ...". An entry with a ``line`` (public transport) is checked but does not move that
    mark, so bus lines may come in any order after the rest; entries without a time
    (``triggered``) are neither. With ``--route-steps`` <= 0 SUMO reads the whole file at
    once and drops nothing; additional files are read at once too and are not checked.
    SUMO drops an entry only once its clock reaches it; a file is refused whatever the
    run's end.

    Args:
        entries: the file's top-level entries of :data:`ROUTE_TAGS` in file order, each
            ``(tag, get)``: its element name and its attributes' ``get``.
        begin: the simulation's begin (s): a flow's ``begin`` default.
        route_steps: the run's ``--route-steps`` (s).

    Raises:
        ConfigError: naming the first entry SUMO drops and the entry it follows.
    """
    if route_steps <= 0:
        return
    rule = DropRule(path, begin)
    for tag, get in entries:
        rule.add(tag, get)


class DropRule:
    """:func:`check_order`'s rule applied entry by entry, in file order (a streamed file
    keeps nothing of its entries).

    Args:
        path: the route file (named in the refusal).
        begin: the simulation's begin (s): a flow's ``begin`` default.
    """

    def __init__(self, path: Path, begin: float = 0.0) -> None:
        self.path, self.begin = path, begin
        self.last: tuple | None = None  # (t s, t ms, tag, id) of the last entry kept

    def add(self, tag: str, get) -> None:
        """The next entry: ``tag`` its element name, ``get`` its attributes' ``get``.

        Raises:
            ConfigError: SUMO drops it.
        """
        t = departure_time(tag, get, self.begin)
        if t is None:
            return
        ms, last = time_ms(t), self.last
        if last is not None and ms < last[1]:
            raise ConfigError(
                f"route-file {self.path}: not sorted by departure: {tag} '{get('id')}' "
                f"(depart {t:g} s) follows {last[2]} '{last[3]}' (depart {last[0]:g} s); "
                "SUMO would drop it: sort the file by depart (entries with a line, public "
                "transport, may come in any order)"
            )
        if not get("line"):
            self.last = (t, ms, tag, get("id"))


def vehicles(trees, type_ids: set[str]):
    """``(path, element)`` of every top-level vehicle, trip and flow of the given types.

    Args:
        trees: ``[(path, root element)]`` of the route (and additional) files.
        type_ids: vType (or vTypeDistribution) ids.
    """
    for path, root in trees:
        for el in root:
            if el.tag in VEHICLE_TAGS and el.get("type") in type_ids:
                yield path, el
