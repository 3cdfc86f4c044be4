"""SUMO's input files as the bridge reads them: a ``.sumocfg`` with its net, route and
additional file lists, XML, numbers and shapes in SUMO's syntax, and the SUMO defaults
the bridge relies on.

Pure parsing with ``xml.etree`` (no libsumo): every bad input is reported as a
:class:`~bridge.core.errors.ConfigError` naming the file (and element or attribute).
The scenario (:mod:`bridge.sumo.scenario`) and the analysis (:mod:`bridge.analysis.fcd`)
read SUMO's files through this one reader.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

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
        """Option ``key`` as a finite number (``default`` when not given).

        Raises:
            ConfigError: not a number, not finite, or (``positive``) not > 0.
        """
        if key not in self.values:
            return default
        text = self.values[key]
        try:
            v = float(text)
        except ValueError:
            raise ConfigError(f"sumocfg {self.path}: {key} {text!r} is not a number") from None
        if not math.isfinite(v) or (positive and v <= 0):
            raise ConfigError(f"sumocfg {self.path}: {key} must be a finite positive number")
        return v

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
    """A SUMO file list (names separated by commas or spaces) -> paths; relative names
    are taken from ``base``."""
    if not text:
        return ()
    names = [s for part in text.split(",") for s in part.split()]
    return tuple((base / n) if not Path(n).is_absolute() else Path(n) for n in names)


def parse_xml(path: Path, what: str) -> ET.Element:
    """The root element of an XML file; ``what`` names the file's role in errors.

    Raises:
        ConfigError: missing, not a file, unreadable or malformed.
    """
    if not path.exists():
        raise ConfigError(f"{what} {path} does not exist")
    if not path.is_file():
        raise ConfigError(f"{what} {path} is not a file")
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as e:
        raise ConfigError(f"{what} {path} is malformed XML: {e}") from None
    except OSError as e:
        raise ConfigError(f"cannot read {what} {path}: {e.strerror}") from None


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


def departure_time(el: ET.Element) -> float | None:
    """A route file entry's departure time (s), or None for one SUMO does not sort
    (``triggered`` and the like)."""
    flow = el.tag in ("flow", "personFlow", "containerFlow")
    text = el.get("begin", "0") if flow else el.get("depart")
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def check_sorted(path: Path, root: ET.Element) -> None:
    """Refuse a route file not sorted by departure: SUMO silently drops the entries that
    depart before one above them (bridge/sumo/SUMO.md).

    Raises:
        ConfigError: naming the first entry out of order and the one it follows.
    """
    last, last_el = -math.inf, None
    for el in root:
        if el.tag not in ROUTE_TAGS:
            continue
        t = departure_time(el)
        if t is None:
            continue
        if t < last:
            raise ConfigError(
                f"route-file {path}: not sorted by departure: {el.tag} '{el.get('id')}' "
                f"(depart {t:g} s) follows {last_el.tag} '{last_el.get('id')}' (depart "
                f"{last:g} s); SUMO would silently drop it: sort the file by depart"
            )
        last, last_el = t, el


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
