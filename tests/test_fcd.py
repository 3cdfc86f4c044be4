"""FCD as SUMO writes it: every form of the same run gives the same rows, persons
included; attribute subsets, geo FCD and SUMO's built-in types."""

import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from bridge.analysis import fcd
from bridge.analysis import runs as A
from bridge.cli import main
from bridge.core.errors import ConfigError
from bridge.core.units import PAPER_CAR_LENGTH, PAPER_CAR_WIDTH
from bridge.experiments.analyse import analyse_command
from bridge.sumo import files

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def town(tmp_path_factory) -> Path:
    """A 3 x 3 grid with sidewalks, 20 cars and 15 pedestrians (randomTrips), 40 s."""
    import sumo

    d = tmp_path_factory.mktemp("town")
    subprocess.run(
        [
            str(BIN / "netgenerate"),
            "--grid",
            "--grid.number",
            "3",
            "--grid.length",
            "80",
            "--sidewalks.guess",
            "-o",
            str(d / "net.xml"),
        ],
        check=True,
        capture_output=True,
    )
    tool = Path(sumo.SUMO_HOME) / "tools" / "randomTrips.py"
    for name, extra in (
        ("cars", ["--period", "1", "--seed", "4"]),
        ("peds", ["--period", "1.3", "--seed", "5", "--pedestrians", "--prefix", "p"]),
    ):
        subprocess.run(
            [
                sys.executable,
                str(tool),
                "-n",
                str(d / "net.xml"),
                "-o",
                str(d / f"{name}.rou.xml"),
                "--end",
                "20",
                *extra,
            ],
            check=True,
            capture_output=True,
            cwd=d,
        )  # (its routes.rou.xml)
    (d / "town.sumocfg").write_text(
        '<configuration><input><net-file value="net.xml"/><route-files value="cars.rou.xml,'
        'peds.rou.xml"/></input><time><end value="40"/></time>'
        '<report><no-warnings value="true"/></report></configuration>'
    )
    return d


def sumo_fcd(town: Path, name: str, *options: str) -> Path:
    out = town / name
    if not out.exists():
        subprocess.run(
            [
                str(BIN / "sumo"),
                "-c",
                str(town / "town.sumocfg"),
                "--fcd-output",
                str(out),
                *options,
            ],
            check=True,
            capture_output=True,
        )
    return out


def test_persons_are_the_same_rows_in_xml_csv_and_parquet(town):
    frames = {k: fcd.read_fcd(sumo_fcd(town, f"fcd.{k}")) for k in ("xml", "csv", "parquet")}
    key = ["time", "id"]
    ref = frames["parquet"].sort_values(key, kind="stable").reset_index(drop=True)
    persons = ref["type"] == "DEFAULT_PEDTYPE"
    assert persons.sum() > 100 and (~persons).sum() > 100
    for kind in ("xml", "csv"):
        df = frames[kind].sort_values(key, kind="stable").reset_index(drop=True)
        assert len(df) == len(ref), kind
        assert (df[["time", "id", "type"]] == ref[["time", "id", "type"]]).all().all(), kind
        # XML and CSV round to SUMO's 2 decimals, Parquet keeps full precision
        assert np.abs(df[["x", "y"]].to_numpy() - ref[["x", "y"]].to_numpy()).max() <= 0.0051
    # the XML's persons come from <person> elements, as many as SUMO wrote
    text = sumo_fcd(town, "fcd.xml").read_text()
    assert persons.sum() == text.count("<person ")


def test_an_attribute_subset_without_type_falls_back_to_sumos_default_types(town):
    full = fcd.read_fcd(sumo_fcd(town, "fcd.xml"))
    sub = fcd.read_fcd(sumo_fcd(town, "sub.xml", "--fcd-output.attributes", "x,y,angle,speed"))
    assert len(sub) == len(full)
    assert (sub["type"] == full["type"]).all()  # randomTrips leaves SUMO's default types
    assert set(sub["type"]) == {"DEFAULT_VEHTYPE", "DEFAULT_PEDTYPE"}
    assert np.array_equal(sub[["x", "y", "angle", "speed"]], full[["x", "y", "angle", "speed"]])
    csv = fcd.read_fcd(sumo_fcd(town, "sub.csv", "--fcd-output.attributes", "x,y,angle,speed"))
    assert len(csv) == len(full) and set(csv["type"]) == {"DEFAULT_VEHTYPE"}


def test_a_missing_position_names_what_is_missing(town):
    path = sumo_fcd(town, "noy.xml", "--fcd-output.attributes", "x,angle,speed")
    with pytest.raises(ConfigError, match=r"noy\.xml: <vehicle id='[^']+'> at time 0 has no y"):
        fcd.read_fcd(path)
    path = sumo_fcd(town, "noy.csv", "--fcd-output.attributes", "x,angle,speed")
    with pytest.raises(ConfigError, match=r"noy\.csv lacks the columns vehicle_y"):
        fcd.read_fcd(path)


def test_geo_fcd_is_refused_without_a_net_or_projection(town):
    path = sumo_fcd(town, "geo.xml", "--fcd-output.geo")
    with pytest.raises(ConfigError, match=r"geo\.xml holds lon/lat, not metres .*give the net"):
        fcd.read_fcd(path)
    assert main(["analyse", str(path), "--out", str(town / "geo-analysis")]) == 2
    # netgenerate's grid has no projection: nothing to convert with
    with pytest.raises(ConfigError, match=r"net .*net\.xml has no geo-projection"):
        fcd.read_fcd(path, net=town / "net.xml")


def test_geo_fcd_goes_through_the_nets_projection(tmp_path):
    """A UTM-projected net (nodes given in lon/lat): the geo FCD converted by read_fcd
    equals the same run's plain FCD (SUMO's own conversion) within the rounding of the
    written digits (10 geo decimals: ~1e-5 m; plain: 2 decimals)."""
    (tmp_path / "n.nod.xml").write_text(
        '<nodes><node id="a" x="13.400" y="52.500"/><node id="b" x="13.404" y="52.5005"/></nodes>'
    )
    (tmp_path / "e.edg.xml").write_text(
        '<edges><edge id="ab" from="a" to="b" numLanes="1" speed="13.9"/></edges>'
    )
    (tmp_path / "r.rou.xml").write_text(
        '<routes><vehicle id="v" depart="0"><route edges="ab"/></vehicle>'
        '<person id="p" depart="0"><walk edges="ab"/></person></routes>'
    )
    net = tmp_path / "geo.net.xml"
    subprocess.run(
        [
            str(BIN / "netconvert"),
            "-n",
            "n.nod.xml",
            "-e",
            "e.edg.xml",
            "--proj.utm",
            "-o",
            str(net),
        ],
        cwd=tmp_path,
        check=True,
        capture_output=True,
    )
    for name, extra in (
        ("plain.xml", []),
        ("geo.xml", ["--fcd-output.geo", "--precision.geo", "10"]),
    ):
        subprocess.run(
            [
                str(BIN / "sumo"),
                "-n",
                str(net),
                "-r",
                str(tmp_path / "r.rou.xml"),
                "--end",
                "20",
                "--fcd-output",
                str(tmp_path / name),
                *extra,
            ],
            check=True,
            capture_output=True,
        )
    plain = fcd.read_fcd(tmp_path / "plain.xml")
    geo = fcd.read_fcd(tmp_path / "geo.xml", net=net)
    assert len(geo) == len(plain) > 20 and set(geo["id"]) == {"v", "p"}
    assert (geo[["time", "id", "type"]] == plain[["time", "id", "type"]]).all().all()
    assert np.abs(geo[["x", "y"]].to_numpy() - plain[["x", "y"]].to_numpy()).max() < 0.006
    assert np.abs(plain[["x", "y"]].to_numpy()).max() > 100  # metres, not degrees


def test_builtin_types_and_vclass_defaults_have_sumos_sizes(tmp_path):
    """Against SUMO itself (in a subprocess: libsumo holds one simulation per process)."""
    net = tmp_path / "n.net.xml"
    subprocess.run(
        [str(BIN / "netgenerate"), "--grid", "--grid.number", "2", "-o", str(net)],
        check=True,
        capture_output=True,
    )
    types = tmp_path / "t.add.xml"
    types.write_text(
        "<additional>"
        + "".join(f'<vType id="vc_{c}" vClass="{c}"/>' for c in fcd.VCLASS_SIZES)
        + "</additional>"
    )
    names = sorted(fcd.BUILTIN_TYPES) + [f"vc_{c}" for c in fcd.VCLASS_SIZES]
    code = (
        "import json, sys, libsumo\n"
        f"libsumo.start(['sumo', '-n', {str(net)!r}, '-a', {str(types)!r}, '--no-step-log'])\n"
        "t = {k: (libsumo.vehicletype.getLength(k), libsumo.vehicletype.getWidth(k))"
        f" for k in {names!r}}}\n"
        "libsumo.close()\n"
        "print(json.dumps(t))\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    got = {k: tuple(v) for k, v in json.loads(p.stdout.strip().splitlines()[-1]).items()}
    assert {k: got[k] for k in fcd.BUILTIN_TYPES} == fcd.BUILTIN_TYPES
    assert {c: got[f"vc_{c}"] for c in fcd.VCLASS_SIZES} == fcd.VCLASS_SIZES
    assert fcd.vtype_sizes(types) == {f"vc_{c}": v for c, v in fcd.VCLASS_SIZES.items()}


def test_vtype_sizes_use_the_vclass_defaults(tmp_path):
    f = tmp_path / "t.add.xml"
    f.write_text(
        '<additional><vType id="b" vClass="bus"/><vType id="w" vClass="pedestrian" '
        'length="0.3"/><vType id="c" length="4.2" width="1.7"/></additional>'
    )
    assert fcd.vtype_sizes(f) == {"b": (12.0, 2.5), "w": (0.3, 0.478), "c": (4.2, 1.7)}
    assert fcd.vtype_lengths(f)["DEFAULT_PEDTYPE"] == 0.215


def test_analyse_reads_plain_sumo_fcd_in_metres_with_each_types_size(town, capsys):
    """Ordinary traffic: with the types' own sizes (cars 5 x 1.8 m, pedestrians 0.215 x
    0.478 m) far fewer 'collisions' than with the model's 260 x 140 car applied to metres.
    Without a learner in it, nothing is paired by default: SUMO's pairs on request."""
    path = sumo_fcd(town, "fcd.parquet")
    assert main(["analyse", str(path), "--out", str(town / "a1")]) == 0
    assert "no learner in" in capsys.readouterr().out
    mine = json.loads((town / "a1" / "metrics.json").read_text())
    assert mine["learners"] == 0 and mine["collision_events"] == mine["encounters"] == 0
    opts = SimpleNamespace(
        path=path, out=town / "a0", encounters=4, animate=False, stride=10, vtypes=(),
        net=None, car_length=None, car_width=None, pairs="all", sumocfg=None,
    )  # fmt: skip
    assert analyse_command(opts) == 0
    own = json.loads((town / "a0" / "metrics.json").read_text())
    assert (
        main(
            [
                "analyse",
                str(path),
                "--out",
                str(town / "a2"),
                "--car-length",
                "260",
                "--car-width",
                "140",
            ]
        )
        == 0
    )
    model = json.loads((town / "a2" / "metrics.json").read_text())
    assert model["collision_events"] > 10 * max(own["collision_events"], 1)
    # the states the command analysed: centres from each type's own length
    raw = fcd.read_fcd(path)
    lengths, widths = ({t: fcd.BUILTIN_TYPES[t][k] for t in set(raw["type"])} for k in (0, 1))
    st = A.states_from_fcd(fcd.fcd_centres(raw, lengths), lengths, widths)
    ped = st["id"].str.startswith("p")
    assert (st.loc[ped, "length"] == 0.215).all() and (st.loc[~ped, "length"] == 5.0).all()
    assert A.analyse(st).metrics["collision_events"] == own["collision_events"]
    # bodies and events by kind (persons: SUMO's DEFAULT_PEDTYPE here)
    assert own["fcd_persons"] == raw.loc[raw["type"] == "DEFAULT_PEDTYPE", "id"].nunique() > 5
    assert own["fcd_vehicles"] == raw.loc[raw["type"] == "DEFAULT_VEHTYPE", "id"].nunique() > 5
    kinds = ("vehicle_vehicle", "vehicle_person", "person_person")
    assert sum(own[f"{k}_collision_events"] for k in kinds) == own["collision_events"]
    assert "persons in the FCD" in capsys.readouterr().out


def test_the_default_sizes_are_the_single_definitions():
    """SUMO's passenger car (held to SUMO's own above) is the one of bridge.sumo.files, the
    standalone car the paper's of bridge.core.units."""
    car = (files.PASSENGER_LENGTH_M, files.PASSENGER_WIDTH_M)
    assert fcd.VCLASS_SIZES["passenger"] == fcd.BUILTIN_TYPES["DEFAULT_VEHTYPE"] == car
    assert (fcd.DEFAULT_LENGTH, fcd.DEFAULT_WIDTH) == (PAPER_CAR_LENGTH, PAPER_CAR_WIDTH)
