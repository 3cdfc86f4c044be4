"""Floating-car data as SUMO writes it: readers for every form, and vehicle sizes.

:func:`read_fcd` reads SUMO's FCD XML (also ``.xml.gz``; streamed, never a DOM), SUMO's
tabular CSV (``;``) and Parquet, and the standalone world's ``fcd.parquet`` into one
table ``time, id, type, x, y, angle, speed``:

- vehicles, persons and containers alike (SUMO's tabular output writes persons as
  ``vehicle_*`` rows; its XML as ``<person>`` elements: both give the same rows);
- attribute subsets (``--fcd-output.attributes``): a missing ``type`` is SUMO's default
  type of the element (``DEFAULT_VEHTYPE``, ``DEFAULT_PEDTYPE``, ``DEFAULT_CONTAINERTYPE``);
  a missing position, angle or speed is refused naming what is missing;
- geo FCD (``--fcd-output.geo``: x, y are lon, lat) is converted through the net's
  projection (sumolib, pyproj) when the net is given, else refused with one line, never
  read as metres (found from the XML's header; tabular FCD does not say it is geo);
- lengths and widths per type from SUMO files (:func:`vtype_sizes`), SUMO's built-in
  types (:data:`BUILTIN_TYPES`) and vClass defaults included.

The analysis (:mod:`bridge.analysis.runs`) builds its states tables from these.
"""

from __future__ import annotations

import functools
import gzip
import json
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from bridge.core.errors import ConfigError
from bridge.core.units import PAPER_CAR_LENGTH, PAPER_CAR_WIDTH, angle_to_heading, front_to_centre
from bridge.sim.settings import PREFIX
from bridge.sumo.files import PASSENGER_LENGTH_M, PASSENGER_WIDTH_M, read_sumocfg

FCD_COLUMNS = ("time", "id", "type", "x", "y", "angle", "speed")
# SUMO's tabular names of the columns the readers keep (CSV and Parquet alike).
TABULAR = {
    "timestep_time": "time",
    "vehicle_id": "id",
    "vehicle_type": "type",
    "vehicle_x": "x",
    "vehicle_y": "y",
    "vehicle_angle": "angle",
    "vehicle_speed": "speed",
}
# The order in which SUMO writes these attributes of <vehicle> and <person> in FCD XML.
XML_ATTRS = ("id", "x", "y", "angle", "type", "speed")
XML_BODIES = ("vehicle", "person", "container")
# SUMO's type of an element whose FCD row has no type attribute
DEFAULT_TYPE = {
    "vehicle": "DEFAULT_VEHTYPE",
    "person": "DEFAULT_PEDTYPE",
    "container": "DEFAULT_CONTAINERTYPE",
}
_PASSENGER = (PASSENGER_LENGTH_M, PASSENGER_WIDTH_M)
# (length, width) in m of SUMO 1.28's vClass defaults (tests/test_fcd.py holds them to
# SUMO's): a vType without length or width gets its vClass's (default: passenger)
VCLASS_SIZES = {
    "passenger": _PASSENGER,
    "private": _PASSENGER,
    "taxi": _PASSENGER,
    "pedestrian": (0.215, 0.478),
    "bicycle": (1.6, 0.65),
    "moped": (2.1, 0.78),
    "motorcycle": (2.2, 0.9),
    "bus": (12.0, 2.5),
    "coach": (14.0, 2.6),
    "truck": (7.1, 2.4),
    "trailer": (16.5, 2.55),
    "delivery": (6.5, 2.16),
    "emergency": (6.5, 2.16),
    "evehicle": _PASSENGER,
    "tram": (22.0, 2.4),
    "rail": (135.0, 2.84),
}
# SUMO's built-in types (always defined, never in a file) and their vClass
BUILTIN_TYPES = {
    "DEFAULT_VEHTYPE": VCLASS_SIZES["passenger"],
    "DEFAULT_PEDTYPE": VCLASS_SIZES["pedestrian"],
    "DEFAULT_BIKETYPE": VCLASS_SIZES["bicycle"],
    "DEFAULT_TAXITYPE": VCLASS_SIZES["taxi"],
    "DEFAULT_RAILTYPE": VCLASS_SIZES["rail"],
}
DEFAULT_LENGTH, DEFAULT_WIDTH = PAPER_CAR_LENGTH, PAPER_CAR_WIDTH  # the standalone car


# -- readers ----------------------------------------------------------------------------


def _fcd_format(path: Path) -> str:
    name = path.name.lower()
    for suffix, kind in (
        (".xml", "xml"),
        (".xml.gz", "xml"),
        (".csv", "csv"),
        (".csv.gz", "csv"),
        (".parquet", "parquet"),
    ):
        if name.endswith(suffix):
            return kind
    raise ConfigError(f"unknown FCD format of {path} (expected .xml, .xml.gz, .csv or .parquet)")


_XML_ROW = re.compile(
    r'<timestep\s[^>]*?time="([^"]*)"'
    r'|<(vehicle|person|container)\s+id="([^"]*)"[^>]*?\sx="([^"]*)"[^>]*?\sy="([^"]*)"'
    r'[^>]*?\sangle="([^"]*)"[^>]*?\stype="([^"]*)"[^>]*?\sspeed="([^"]*)"'
)
# any attribute set (--fcd-output.attributes), one element at a time: the slow path
_XML_ELEMENT = re.compile(r'<timestep\s[^>]*?time="([^"]*)"|<(vehicle|person|container)\s([^>]*)>')
_XML_ATTR = re.compile(r'([\w.:-]+)="([^"]*)"')
_GEO = re.compile(r'<fcd-output\.geo\s+value="(?:true|1|yes|on)"', re.I)
XML_CHUNK = 1 << 24  # characters scanned per regex pass
HEADER_CHARS = 1 << 16  # where SUMO writes its configuration comment
BLOCK_ROWS = 1 << 18  # rows per batch of tabular FCD read by iter_fcd


def _chunks(path: Path):
    """The file's text in chunks that end at a line end (SUMO: one element per line)."""
    from sumolib.miscutils import openz

    tail = ""
    with openz(str(path)) as f:
        while True:
            block = f.read(XML_CHUNK)
            text = tail + block
            cut = text.rfind("\n") + 1 if block else len(text)
            text, tail = text[:cut], text[cut:]
            if text:
                yield text
            if not block:
                return


def _is_geo(path: Path) -> bool:
    """Whether SUMO wrote this XML FCD with ``--fcd-output.geo`` (from its header)."""
    from sumolib.miscutils import openz

    with openz(str(path)) as f:
        head = f.read(HEADER_CHARS)
    return bool(_GEO.search(head))


@functools.lru_cache(maxsize=2)
def _read_net(net: str):
    """sumolib's net (read once for all the blocks of a streamed FCD)."""
    import sumolib

    try:
        return sumolib.net.readNet(net)
    except Exception as e:  # sumolib raises whatever its parser meets
        raise ConfigError(f"cannot read net {net}: {type(e).__name__}: {e}") from None


def lonlat_to_net(df: pd.DataFrame, net, path: Path) -> pd.DataFrame:
    """x, y of geo FCD (lon, lat in degrees) -> the net's coordinates (m), through the
    net's projection (sumolib; needs pyproj)."""
    n = _read_net(str(net))
    if not n.hasGeoProj():
        raise ConfigError(
            f"FCD {path} holds lon/lat, and net {net} has no geo-projection to convert them with"
        )
    try:
        x, y = n.convertLonLat2XY(df["x"].to_numpy(np.float64), df["y"].to_numpy(np.float64))
    except RuntimeError as e:  # pyproj missing
        raise ConfigError(f"cannot convert FCD {path} from lon/lat: {e}") from None
    return df.assign(x=np.asarray(x, np.float64), y=np.asarray(y, np.float64))


def _xml_fast(text: str, now: float):
    """The rows of one chunk of FCD XML with one regex (SUMO writes one element per line,
    attributes in a fixed order), converted column-wise with numpy, or None if some
    element lacks one of ``id x y angle type speed`` (an attribute subset).

    Returns:
        ``(columns time, tag, id, x, y, angle, type, speed, the last <timestep> time)``.
    """
    found = _XML_ROW.findall(text)
    bodies = sum(text.count(f"<{tag} ") for tag in XML_BODIES)
    if sum(1 for f in found if f[1]) != bodies:
        return None
    if not found:
        return {}, now
    t, tag, *attrs = (np.array(c, dtype=object) for c in zip(*found, strict=True))
    is_step = tag == ""
    # time of each row: that of the last <timestep> at or before it (of an earlier
    # chunk for the rows before this chunk's first <timestep>)
    step_times = np.append(now, t[is_step].astype(np.float64))
    when = step_times[np.cumsum(is_step)]
    body = ~is_step
    cols = {"time": when[body], "tag": tag[body]}
    cols.update({name: values[body] for name, values in zip(XML_ATTRS, attrs, strict=True)})
    return cols, float(step_times[-1])


def _xml_any(text: str, now: float, path: Path):
    """The rows of one chunk of FCD XML with any attribute subset: a Python loop per
    element (slower); a missing type is SUMO's default type of the element."""
    rows = []
    for t, tag, attrs in _XML_ELEMENT.findall(text):
        if not tag:
            now = float(t)
            continue
        a = dict(_XML_ATTR.findall(attrs))
        missing = [k for k in ("id", "x", "y", "angle", "speed") if k not in a]
        if missing:
            raise ConfigError(
                f"FCD {path}: <{tag} id={a.get('id', '?')!r}> at time {now:g} has no "
                f"{', '.join(missing)} (the analysis needs id, x, y, angle and speed; "
                "--fcd-output.attributes dropped them?)"
            )
        rows.append(
            (now, tag, a["id"], a["x"], a["y"], a["angle"], a.get("type", DEFAULT_TYPE[tag]))
            + (a["speed"],)
        )
    if not rows:
        return {}, now
    names = ("time", "tag", *XML_ATTRS)
    columns = zip(*rows, strict=True)
    return {k: np.array(c, dtype=object) for k, c in zip(names, columns, strict=True)}, now


def _xml_blocks(path: Path):
    """Stream ``<timestep time>`` with its ``<vehicle>``, ``<person>`` and ``<container>``
    elements: one DataFrame per chunk of the file (:data:`XML_CHUNK` characters).

    The same idea as sumolib's ``parse_fast_nested``, scanned chunk-wise with
    ``re.findall`` (:func:`_xml_fast`); a chunk with an element lacking an attribute is
    read element by element (:func:`_xml_any`). The file is never loaded as a DOM nor
    whole into memory. Comments (SUMO's header) hold no such elements.
    """
    now = np.nan
    for text in _chunks(path):
        fast = _xml_fast(text, now)
        cols, now = fast if fast is not None else _xml_any(text, now, path)
        if cols and len(cols["time"]):
            df = pd.DataFrame(cols)
            yield df.astype({c: np.float64 for c in ("time", "x", "y", "angle", "speed")})


def _read_fcd_xml(path: Path) -> pd.DataFrame:
    """FCD XML whole (the blocks of :func:`_xml_blocks`, joined)."""
    blocks = list(_xml_blocks(path))
    if not blocks:
        return pd.DataFrame({c: np.zeros(0, dtype=object) for c in ("tag", *FCD_COLUMNS)})
    return pd.concat(blocks, ignore_index=True)


def _tabular_blocks(path: Path, kind: str, rows: int):
    """SUMO's tabular FCD (CSV or Parquet) in batches of ``rows`` rows (pandas chunks,
    pyarrow record batches), the kept columns only."""
    if kind == "csv":
        names = set(pd.read_csv(path, sep=";", nrows=0).columns)
    else:
        import pyarrow.parquet as pq

        pf = pq.ParquetFile(path)
        names = set(pf.schema_arrow.names)
    missing = [c for c in TABULAR if c not in names and c != "vehicle_type"]
    if missing:
        raise ConfigError(
            f"FCD {path} lacks the columns {', '.join(missing)} (the analysis "
            "needs id, x, y, angle and speed)"
        )
    cols = [c for c in TABULAR if c in names]
    if kind == "csv":
        batches = pd.read_csv(path, sep=";", usecols=cols, chunksize=rows)
    else:
        batches = (b.to_pandas() for b in pf.iter_batches(batch_size=rows, columns=cols))
    for df in batches:
        df = df.rename(columns=TABULAR)
        # SUMO writes a row with empty vehicle fields for a time step without vehicles.
        df = df[df["id"].notna()]
        if "type" not in df.columns:  # an attribute subset without type: SUMO's default
            # (persons cannot be told from vehicles in such a file)
            df = df.assign(type=DEFAULT_TYPE["vehicle"])
        yield df.astype({c: np.float64 for c in ("time", "x", "y", "angle", "speed")})


def _read_fcd_tabular(path: Path, kind: str) -> pd.DataFrame:
    """SUMO's tabular FCD whole (the batches of :func:`_tabular_blocks`, joined)."""
    blocks = list(_tabular_blocks(path, kind, BLOCK_ROWS))
    return pd.concat(blocks, ignore_index=True) if blocks else pd.DataFrame(columns=FCD_COLUMNS)


def _fcd_source(path, net):
    """``(path, format, geo)`` of an FCD file or run folder, checked.

    Raises:
        ConfigError: missing file, unknown format, geo FCD without a net.
    """
    path = Path(path)
    if path.is_dir():
        path = find_fcd(path)
    if not path.is_file():
        raise ConfigError(f"no FCD file {path}")
    kind = _fcd_format(path)
    geo = kind == "xml" and _is_geo(path)
    if geo and net is None:
        raise ConfigError(
            f"FCD {path} holds lon/lat, not metres (written with --fcd-output.geo): give the "
            "net to convert them through its projection (net=..., bridge analyse --net)"
        )
    return path, kind, geo


def _tidy(df: pd.DataFrame, geo: bool, net, path: Path) -> pd.DataFrame:
    """Rows as :func:`read_fcd` returns them: geo converted, str ids and types."""
    if geo:
        df = lonlat_to_net(df, net, path)
    df = df.assign(id=df["id"].astype(str), type=df["type"].fillna("").astype(str))
    return df.loc[:, list(FCD_COLUMNS)].reset_index(drop=True)


def iter_fcd(path, net=None, rows: int = BLOCK_ROWS):
    """Floating-car data in blocks of whole time steps, streamed (memory: one block).

    Args:
        path, net: as for :func:`read_fcd`.
        rows: rows per batch of a tabular file (an XML file is read in chunks of
            :data:`XML_CHUNK` characters); a block holds the batch's whole time steps
            (a step cut by a batch's end goes on in the next block).

    Yields:
        DataFrames as :func:`read_fcd` returns them (positions as written), in file
        order; every time step in exactly one block, blocks in time order.

    Raises:
        ConfigError: as :func:`read_fcd`; an FCD not in time order (SUMO writes it so).
    """
    path, kind, geo = _fcd_source(path, net)
    try:
        raw = _xml_blocks(path) if kind == "xml" else _tabular_blocks(path, kind, rows)
        carry, last = None, -np.inf
        for df in raw:
            if carry is not None:
                df = pd.concat([carry, df], ignore_index=True)
            t = df["time"].to_numpy()
            if len(t) == 0:
                continue
            if t[0] < last or bool(np.any(t[1:] < t[:-1])):
                raise ConfigError(f"FCD {path} is not in time order: sort its rows by time")
            k = int(np.searchsorted(t, t[-1], "left"))  # the last step may go on
            carry, last = df.iloc[k:], float(t[-1])
            if k:
                yield _tidy(df.iloc[:k], geo, net, path)
        if carry is not None and len(carry):
            yield _tidy(carry, geo, net, path)
    except ConfigError:
        raise
    except Exception as e:  # pyarrow, pandas, gzip and parse errors alike
        raise ConfigError(f"cannot read FCD {path}: {type(e).__name__}: {e}") from None


def read_fcd(path, lengths=None, net=None) -> pd.DataFrame:
    """Floating-car data of any of SUMO's forms, or the standalone ``fcd.parquet``.

    Args:
        path: ``.xml``, ``.xml.gz``, ``.csv`` (``;``-separated, SUMO's tabular header),
            ``.parquet`` (SUMO's or the standalone mode's), or a run folder holding one.
        lengths: None (positions as written: SUMO's front-bumper centre) or vehicle
            lengths to convert x, y to car centres: a number for every vehicle, a
            mapping ``vType id -> length``, a run's ``summary.json`` (its
            ``world.car_length``) or a SUMO file with ``<vType length=...>``
            (see :func:`vtype_lengths`). Same units as the FCD.
        net: the ``.net.xml`` whose projection converts geo FCD (``--fcd-output.geo``:
            lon, lat) to its coordinates in m; without it geo FCD is refused (XML FCD
            says it is geo in its header; tabular FCD cannot, and is read as written).

    Returns:
        DataFrame ``time, id, type, x, y, angle, speed`` (float64 numbers, str ids),
        rows in file order (time-major). angle: navigational degrees (0 = +y, clockwise).
        (:func:`iter_fcd` streams the same rows in blocks.)

    Raises:
        ConfigError: missing or unreadable file, unknown format, a type without length.
    """
    path, kind, geo = _fcd_source(path, net)
    try:
        df = _read_fcd_xml(path) if kind == "xml" else _read_fcd_tabular(path, kind)
    except ConfigError:
        raise
    except Exception as e:  # pyarrow, pandas, gzip and parse errors alike
        raise ConfigError(f"cannot read FCD {path}: {type(e).__name__}: {e}") from None
    df = _tidy(df, geo, net, path)
    if lengths is not None:
        df = fcd_centres(df, _length_table(lengths))
    return df


def find_fcd(directory: Path) -> Path:
    """The FCD file of a run folder (the first of ``fcd.parquet``, ``fcd.xml``,
    ``fcd.xml.gz``, ``fcd.csv``).

    Raises:
        ConfigError: the folder holds none of them.
    """
    for name in ("fcd.parquet", "fcd.xml", "fcd.xml.gz", "fcd.csv"):
        if (directory / name).is_file():
            return directory / name
    raise ConfigError(f"no fcd.parquet, fcd.xml(.gz) or fcd.csv in {directory}")


def scan_vtypes(files) -> tuple[dict[str, tuple[float, float]], set[str], set[str]]:
    """``(type -> (length, width) m, person types, learner types)`` of SUMO route or
    additional files (streamed, ``.gz`` too).

    A vType without ``length`` or ``width`` gets SUMO's default of its vClass
    (:data:`VCLASS_SIZES`; no vClass: passenger); persons: vClass ``pedestrian``;
    learners: a ``bridge.*`` parameter (:data:`bridge.sim.settings.PREFIX`).

    Raises:
        ConfigError: a file is missing or malformed.
    """
    sizes, persons, learners = {}, set(), set()
    for f in files:
        try:
            with (gzip.open if str(f).endswith(".gz") else open)(f, "rb") as fh:
                for _, el in ET.iterparse(fh, events=("end",)):
                    if el.tag != "vType":
                        continue
                    vclass = el.get("vClass", "passenger")
                    base = VCLASS_SIZES.get(vclass, VCLASS_SIZES["passenger"])
                    name = el.get("id")
                    sizes[name] = (
                        float(el.get("length", base[0])),
                        float(el.get("width", base[1])),
                    )
                    if vclass == "pedestrian":
                        persons.add(name)
                    if any(p.get("key", "").startswith(PREFIX) for p in el.iter("param")):
                        learners.add(name)
                    el.clear()
        except (OSError, ET.ParseError, ValueError) as e:
            raise ConfigError(f"cannot read vTypes from {f}: {e}") from None
    return sizes, persons, learners


def vtype_sizes(path) -> dict[str, tuple[float, float]]:
    """``vType id -> (length, width)`` (m) from a SUMO route or additional file (streamed).

    A vType without ``length`` or ``width`` gets SUMO's default of its vClass
    (:data:`VCLASS_SIZES`; no vClass: passenger).
    """
    return scan_vtypes([path])[0]


def vtype_lengths(path) -> dict[str, float]:
    """``vType id -> length`` (m) from a SUMO file, SUMO's built-in types included."""
    return {
        **{k: v[0] for k, v in BUILTIN_TYPES.items()},
        **{k: v[0] for k, v in vtype_sizes(path).items()},
    }


def _length_table(lengths):
    """A number or a mapping type -> length, from any accepted ``lengths`` argument."""
    if isinstance(lengths, int | float):
        return float(lengths)
    if isinstance(lengths, _TypeLengths):
        return lengths
    if isinstance(lengths, Mapping):
        return {str(k): float(v) for k, v in lengths.items()}
    p = Path(lengths)
    if p.name.endswith(".json"):
        return float(summary_world(read_summary(p))["car_length"])
    return vtype_lengths(p)


def fcd_centres(fcd: pd.DataFrame, lengths) -> pd.DataFrame:
    """Front-bumper FCD -> car centres (``bridge.core.units.front_to_centre``).

    Args:
        fcd: as from :func:`read_fcd` without ``lengths``.
        lengths: a number or a mapping ``type -> length`` (FCD units).
    """
    length = per_row(fcd, lengths, "length")
    heading = angle_to_heading(fcd["angle"].to_numpy())
    c = front_to_centre(fcd[["x", "y"]].to_numpy(), heading, length)
    out = fcd.copy()
    out["x"], out["y"] = c[:, 0], c[:, 1]
    return out


def per_row(fcd: pd.DataFrame, table, what: str) -> np.ndarray:
    """``[n]`` one value per FCD row by its type.

    Args:
        fcd: a table with a ``type`` column.
        table: a number for every row, or a mapping ``type -> value`` (one with a
            ``default`` attribute answers every type).
        what: what the values are, for the error.

    Raises:
        ConfigError: naming the types the mapping lacks.
    """
    if not isinstance(table, Mapping):
        return np.full(len(fcd), float(table))
    values = fcd["type"].map(
        lambda t: table[t] if t in table or hasattr(table, "default") else np.nan
    )
    if values.isna().any():
        missing = sorted(set(fcd["type"][values.isna()]))
        raise ConfigError(f"no {what} for vehicle type(s) {', '.join(missing)}")
    return values.to_numpy(np.float64)


def read_summary(path) -> dict:
    """A run's ``summary.json``."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ConfigError(f"cannot read summary {path}: {e}") from None


def summary_world(summary: dict) -> dict:
    """The ``config.world`` section of a run's summary."""
    try:
        return summary["config"]["world"]
    except (KeyError, TypeError):
        raise ConfigError("summary has no config.world") from None


def fcd_lengths(summary: dict):
    """Vehicle lengths in the FCD's units for a run's summary.

    Standalone runs: ``world.car_length`` (model units). SUMO runs (``backend`` sumo):
    the vType lengths of the scenario's route and additional files and SUMO's built-in
    types (metres; a type without ``length`` gets its vClass's), else ``car_length x
    scale_m`` for every vehicle.
    """
    length = float(summary_world(summary).get("car_length", DEFAULT_LENGTH))
    if summary.get("backend") != "sumo":
        return length
    scaled = length * float(summary.get("scale_m", 1.0))
    table: dict[str, float] = {}
    try:
        cfg = read_sumocfg(str(summary.get("scenario", "")))
        for path in cfg.route_files + cfg.additional_files:
            table.update(vtype_lengths(path))
    except (OSError, ValueError):  # ConfigError included: no readable scenario
        return scaled
    return _TypeLengths(table, scaled) if table else scaled


class _TypeLengths(dict):
    """``type -> length`` with a default for types the scenario files do not list."""

    def __init__(self, table: dict, default: float) -> None:
        super().__init__(table)
        self.default = default

    def __missing__(self, key):
        return self.default
