"""Obstacles in SUMO scenarios (``<poly type="bridge.obstacle">``, the buildings switch,
walls as a vType param), their refusals, and the buildings scenario end to end."""

import json
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from bridge.cli import main
from bridge.core.routing import convex
from bridge.sumo.launch import binary
from bridge.sumo.scenario import load_scenario, resolve

ROOT = Path(__file__).resolve().parents[1]
NAME = "buildings"
CFG = ROOT / "scenarios" / f"{NAME}.sumocfg"
ADD = ROOT / "scenarios" / f"{NAME}.add.xml"


def copy_scenario(tmp_path: Path) -> Path:
    """The buildings scenario with its net in a scratch tree of the same layout."""
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "nets").mkdir()
    for f in (ROOT / "scenarios").glob(f"{NAME}.*"):
        shutil.copy(f, tmp_path / "scenarios" / f.name)
    shutil.copy(ROOT / "nets" / f"{NAME}.net.xml", tmp_path / "nets")
    return tmp_path / "scenarios" / f"{NAME}.sumocfg"


def edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, (old, path)
    path.write_text(text.replace(old, new))


def points(shape: str) -> list[tuple[float, float]]:
    return [tuple(float(c) for c in p.split(",")[:2]) for p in shape.split()]


def polys(add: Path) -> dict[str, tuple[str, list]]:
    """Every ``<poly>`` of an additional file: id -> (type, points in m), by ElementTree."""
    return {
        p.get("id"): (p.get("type"), points(p.get("shape"))) for p in ET.parse(add).iter("poly")
    }


def unit_m(cfg: Path) -> float:
    """One model unit in m, from the files: the learning vType's maxSpeed x step-length."""
    step = float(ET.parse(cfg).find(".//step-length").get("value"))
    vtype = next(
        t
        for t in ET.parse(cfg.parent / f"{NAME}.add.xml").iter("vType")
        if t.find("param") is not None
    )
    return float(vtype.get("maxSpeed")) * step


def close(got, want) -> None:
    np.testing.assert_allclose(np.array(got, dtype=float), np.array(want, dtype=float), rtol=1e-12)


def open_ring(pts):
    return pts[:-1] if len(pts) > 3 and pts[0] == pts[-1] else pts


# -- obstacles in model units ----------------------------------------------------------


def test_obstacles_are_the_bridge_obstacle_polys_in_model_units(tmp_path):
    cfg = copy_scenario(tmp_path)
    # a unit other than 1 m: maxSpeed 4 m/s x 0.1 s = 0.4 m
    edit(cfg.parent / f"{NAME}.add.xml", 'maxSpeed="10"', 'maxSpeed="4"')
    m = unit_m(cfg)
    assert m == pytest.approx(0.4)
    given = polys(cfg.parent / f"{NAME}.add.xml")
    expected = [
        tuple((x / m, y / m) for x, y in open_ring(pts))
        for kind, pts in given.values()
        if kind == "bridge.obstacle"
    ]
    assert len(expected) == 2  # the kiosk and the fountain
    world = resolve(load_scenario(cfg)).config.world
    assert len(world.obstacles) == len(expected)
    for got, want in zip(world.obstacles, expected, strict=True):
        close(got, want)
    # the same frame as the driving polygon
    (plaza,) = [pts for kind, pts in given.values() if kind == "bridge.driving"]
    close(world.vertices, [(x / m, y / m) for x, y in plaza])


# -- the buildings switch --------------------------------------------------------------


def expected_buildings(add: Path):
    """Independently: every building poly (polyconvert's types) meeting the plaza, cut to
    it (shapely), as (id, area m^2, bounds)."""
    import shapely

    given = polys(add)
    (plaza,) = [shapely.Polygon(p) for kind, p in given.values() if kind == "bridge.driving"]
    out = []
    for pid, (kind, pts) in given.items():
        if kind != "building" and not kind.startswith("building."):
            continue
        cut = plaza.intersection(shapely.Polygon(pts))
        if cut.area > 0:
            out.append((pid, cut.area, cut.bounds))
    return out


def test_the_buildings_switch_adds_exactly_the_buildings_on_the_plaza():
    import shapely

    want = expected_buildings(ADD)
    ids = [pid for pid, _, _ in want]
    assert ids == ["hall", "shop", "library"]  # not the shed beside the plaza
    off = resolve(load_scenario(CFG)).config.world.obstacles
    on = resolve(load_scenario(CFG), ["buildings=on"]).config.world.obstacles
    assert on[: len(off)] == off
    added = on[len(off) :]
    assert len(added) == len(want)
    for got, (pid, area, bounds) in zip(added, want, strict=True):
        shape = shapely.Polygon(got)
        assert shape.is_valid, pid
        assert shape.area == pytest.approx(area, rel=1e-12), pid  # the library clipped
        assert shape.bounds == pytest.approx(bounds, rel=1e-12), pid


def test_the_buildings_switch_as_a_vtype_param_and_its_bad_value(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    param = '<param key="bridge.arrival_radius" value="2.5"/>'
    edit(
        cfg.parent / f"{NAME}.add.xml", param, param + '<param key="bridge.buildings" value="on"/>'
    )
    n = len(resolve(load_scenario(cfg)).config.world.obstacles)
    assert n == 2 + len(expected_buildings(ADD))
    assert len(resolve(load_scenario(cfg), ["buildings=off"]).config.world.obstacles) == 2
    err = expect_refusal(
        cfg,
        capsys,
        tmp_path,
        r"--set buildings: cannot parse 'maybe'",
        ["--set", "buildings=maybe"],
    )
    assert "Traceback" not in err


def test_walls_as_a_vtype_param(tmp_path):
    assert resolve(load_scenario(CFG)).config.world.walls is False
    cfg = copy_scenario(tmp_path)
    param = '<param key="bridge.arrival_radius" value="2.5"/>'
    edit(cfg.parent / f"{NAME}.add.xml", param, param + '<param key="bridge.walls" value="on"/>')
    world = resolve(load_scenario(cfg)).config.world
    assert world.walls is True and world.walled
    assert resolve(load_scenario(cfg), ["walls=off"]).config.world.walls is False


# -- refusals: one line, exit 2, no outputs ---------------------------------------------


def expect_refusal(cfg, capsys, tmp_path, pattern, extra=()):
    out = tmp_path / "out"
    code = main(["run", str(cfg), "--steps", "3", "--quiet", "--out", str(out), *extra])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert re.search(pattern, err), err
    assert not out.exists()
    return err


KIOSK = 'shape="20,15 26,15 26,21 20,21"'
WHERE = r"buildings\.add\.xml: poly 'kiosk'"


@pytest.mark.parametrize(
    "shape, pattern",
    [
        # beside the plaza (0..100 x 0..80)
        (
            "120,15 126,15 126,21 120,21",
            WHERE
            + r" is not inside the driving polygon: point 1 \(120, 15\) lies outside .*'plaza'",
        ),
        # across its edge
        (
            "95,15 106,15 106,21 95,21",
            WHERE + r" is not inside the driving polygon: point 2 \(106, 15\)",
        ),
        ("20,15 26,15", WHERE + r" is degenerate: 2 distinct points"),
        ("20,15 26,21 32,27", WHERE + r" is degenerate: its points lie on one line"),
        ("20,15 26,21 26,15 20,21", WHERE + r" is self-intersecting \(edges 1 and 3 cross"),
        ("20,15 26,15 x,21", WHERE + r": bad shape point 'x,21'"),
    ],
)
def test_a_bad_obstacle_is_refused(tmp_path, capsys, shape, pattern):
    cfg = copy_scenario(tmp_path)
    edit(cfg.parent / f"{NAME}.add.xml", KIOSK, f'shape="{shape}"')
    expect_refusal(cfg, capsys, tmp_path, pattern)


def test_an_obstacle_across_a_non_convex_plaza_with_every_point_inside(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    # a notch cut into the plaza's south edge between x = 40 and 60 up to y = 30: the
    # kiosk's corners lie inside, its edge crosses the notch
    edit(
        cfg.parent / f"{NAME}.add.xml",
        'shape="0,0 100,0 100,80 0,80"',
        'shape="0,0 40,0 50,30 60,0 100,0 100,80 0,80"',
    )
    edit(cfg.parent / f"{NAME}.add.xml", KIOSK, 'shape="30,10 70,10 70,20 30,20"')
    expect_refusal(
        cfg, capsys, tmp_path, WHERE + r" is not inside the driving polygon: its edges cross"
    )


def test_a_bad_building_is_refused_only_with_the_switch(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    edit(
        cfg.parent / f"{NAME}.add.xml",
        'shape="10,52 35,52 35,70 10,70 10,52"',
        'shape="10,52 35,70 35,52 10,70 10,52"',
    )
    assert len(resolve(load_scenario(cfg)).config.world.obstacles) == 2
    expect_refusal(
        cfg,
        capsys,
        tmp_path,
        r"buildings\.add\.xml: poly 'hall' is self-intersecting",
        ["--set", "buildings=on"],
    )


def with_layouts(cfg: Path, start_of, goals_of) -> None:
    """Give every learner of the copy a bridge.start and bridge.goals (model units)."""
    rou = cfg.parent / f"{NAME}.rou.xml"
    text = rou.read_text()
    for i in range(10):
        old = f'<vehicle id="{i}" type="plaza_car" route="service" depart="0"/>'
        new = (
            f'<vehicle id="{i}" type="plaza_car" route="service" depart="0">'
            f'<param key="bridge.start" value="{start_of(i)}"/>'
            '<param key="bridge.heading" value="0,1"/>'
            f'<param key="bridge.goals" value="{goals_of(i)}"/></vehicle>'
        )
        assert old in text
        text = text.replace(old, new)
    rou.write_text(text)


def test_starts_and_goals_clear_of_the_obstacles_are_taken(tmp_path):
    cfg = copy_scenario(tmp_path)
    with_layouts(cfg, lambda i: f"{5 + 9 * i},5", lambda i: f"{5 + 9 * i},75")
    run = resolve(load_scenario(cfg))
    assert run.initial is not None and len(run.config.world.obstacles) == 2


@pytest.mark.parametrize(
    "key, start, goals, where",
    [
        (
            "start",
            lambda i: "23,18" if i == 3 else f"{5 + 9 * i},5",
            lambda i: f"{5 + 9 * i},75",
            "kiosk",
        ),
        (
            "goals",
            lambda i: f"{5 + 9 * i},5",
            lambda i: f"{5 + 9 * i},75 72,52" if i == 7 else f"{5 + 9 * i},75",
            "fountain",
        ),
    ],
)
def test_a_start_or_goal_inside_an_obstacle_is_refused(tmp_path, capsys, key, start, goals, where):
    cfg = copy_scenario(tmp_path)
    with_layouts(cfg, start, goals)
    point = r"\(23, 18\)" if key == "start" else r"\(72, 52\)"
    vehicle = "'3'" if key == "start" else "'7'"
    pattern = (
        rf"vehicle {vehicle}.*bridge\.{key} point {point} lies inside the obstacle .*poly '{where}'"
    )
    expect_refusal(cfg, capsys, tmp_path, pattern)


def test_a_goal_inside_a_building_is_refused_with_the_switch(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    with_layouts(
        cfg, lambda i: f"{5 + 9 * i},5", lambda i: "80,75" if i == 0 else f"{5 + 9 * i},75"
    )
    resolve(load_scenario(cfg))  # the library is no obstacle without the switch
    pattern = r"bridge\.goals point \(80, 75\) lies inside the obstacle .*poly 'library'"
    expect_refusal(cfg, capsys, tmp_path, pattern, ["--set", "buildings=on"])


def test_a_refusal_through_the_command_line_exits_2(tmp_path):
    cfg = copy_scenario(tmp_path)
    edit(cfg.parent / f"{NAME}.add.xml", KIOSK, 'shape="120,15 126,15 126,21 120,21"')
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "bridge",
            "run",
            str(cfg),
            "--steps",
            "3",
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert p.returncode == 2, p.stderr
    err = p.stderr.strip()
    assert len(err.splitlines()) == 1 and "poly 'kiosk' is not inside the driving polygon" in err


# -- the scenario: its net, its persons, a run ------------------------------------------


def strip_comments(text: str) -> str:
    return re.sub(r"<!--.*?-->", "", text, flags=re.S).strip()


def test_committed_net_is_what_netconvert_makes(tmp_path):
    out = tmp_path / f"{NAME}.net.xml"
    subprocess.run(
        [str(binary("netconvert")), "-c", str(ROOT / "nets" / f"{NAME}.netccfg"), "-o", str(out)],
        check=True,
        capture_output=True,
    )
    assert strip_comments(out.read_text()) == strip_comments(
        (ROOT / "nets" / f"{NAME}.net.xml").read_text()
    )


def test_sumo_walks_its_persons_across_the_plaza_clear_of_every_obstacle(tmp_path):
    """Plain SUMO on the same files (60.2 s: the bridge's 600 steps and its two first):
    persons on the plaza, where the learners drive, at every step, a new one every 2 s,
    none ever inside an obstacle or a building."""
    import shapely

    fcd = tmp_path / "fcd.xml"
    subprocess.run(
        [str(binary("sumo")), "-c", str(CFG), "--fcd-output", str(fcd)],
        check=True,
        capture_output=True,
    )
    given = polys(ADD)
    (plaza,) = [shapely.Polygon(p) for kind, p in given.values() if kind == "bridge.driving"]
    blocks = [shapely.Polygon(p) for kind, p in given.values() if kind != "bridge.driving"]
    fewest, ids, steps = 1000, set(), 0
    for step in ET.parse(fcd).iter("timestep"):
        steps += 1
        on = 0
        for person in step.iter("person"):
            p = shapely.Point(float(person.get("x")), float(person.get("y")))
            assert not any(b.intersects(p) for b in blocks), person.attrib
            if plaza.contains(p):
                on += 1
                ids.add(person.get("id"))
        fewest = min(fewest, on)
    assert steps == 602
    assert fewest >= 8  # at least 8 persons on the plaza at every step
    assert len(ids) >= 12 + 4 * 60 // 8 - 8  # the 12 there at t = 0 and the flows'


def test_the_buildings_scenario_runs_with_its_obstacles(tmp_path):
    out = tmp_path / "run"
    assert main(["run", str(CFG), "--steps", "50", "--quiet", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "completed"
    world = s["config"]["world"]
    m = unit_m(CFG)
    want = [
        [[x / m, y / m] for x, y in open_ring(pts)]
        for kind, pts in polys(ADD).values()
        if kind == "bridge.obstacle"
    ]
    assert len(world["obstacles"]) == len(want) == 2
    for got, w in zip(world["obstacles"], want, strict=True):
        close(got, w)


def test_buildings_that_overlap_or_share_a_wall_become_one_obstacle(tmp_path):
    import shapely

    cfg = copy_scenario(tmp_path)
    hall = '<poly id="hall" type="building" color="255,230,230" fill="true" layer="-1"'
    annex = (  # overlaps the hall; the porch shares the annex's wall
        '<poly id="annex" type="building:part" shape="30,60 45,60 45,75 30,75"/>'
        '<poly id="porch" type="building" shape="45,62 50,62 50,70 45,70"/>'
    )
    edit(
        cfg.parent / f"{NAME}.add.xml", hall, annex.replace("building:part", "building.part") + hall
    )
    # (written by hand, the same overlap is refused)
    on = resolve(load_scenario(cfg), ["buildings=on"]).config.world.obstacles
    metres = unit_m(cfg)
    shapes = [shapely.Polygon([(x * metres, y * metres) for x, y in o]) for o in on]
    plaza = shapely.Polygon(polys(cfg.parent / f"{NAME}.add.xml")["plaza"][1])
    want = shapely.unary_union(
        [shapely.box(10, 52, 35, 70), shapely.box(30, 60, 45, 75), shapely.box(45, 62, 50, 70)]
    )
    merged = [s for s in shapes if s.intersects(shapely.Point(40, 65))]
    assert len(merged) == 1
    assert merged[0].symmetric_difference(want.intersection(plaza)).area < 1e-6
    assert len(on) == 2 + 3  # kiosk, fountain; the merged hall, the shop, the library
    assert not any(a.overlaps(b) for i, a in enumerate(shapes) for b in shapes[i + 1 :])


def test_paper_units_rescale_every_kind_s_lambda_and_every_extent():
    sets = ["lambda_units=paper", "wall_lambda1=3.75e6", "wall_extent=70", "person_lambda2=1e6"]
    run = resolve(load_scenario(CFG), sets)
    m, car = run.config.model, run.config.world.car_length
    k = car / 260.0
    assert car == pytest.approx(5.0)  # the 5 m car at 1 m per unit
    assert m.wall_lambda1 == pytest.approx(3.75e6 * k**3, rel=1e-12)
    assert m.person_lambda2 == pytest.approx(1e6 * k**3, rel=1e-12)
    assert m.wall_extent == pytest.approx(70.0 * k, rel=1e-12)
    assert m.vehicle_lambda1 is None and m.wall_lambda2 is None  # unset: still the car's
    plain = resolve(load_scenario(CFG), sets[1:]).config.model
    assert plain.wall_lambda1 == 3.75e6 and plain.wall_extent == 70.0


def test_a_run_with_walls_and_buildings_set_resumes(tmp_path):
    sets = ["--set", "walls=on", "--set", "buildings=on", "--quiet"]
    out = tmp_path / "o"
    assert (
        main(
            ["run", str(CFG), "--steps", "20", "--checkpoint-every", "10", *sets, "--out", str(out)]
        )
        == 0
    )
    resume = ["run", str(CFG), "--resume", str(out / "checkpoint-10.npz"), "--steps", "30"]
    assert main([*resume, "--quiet"]) == 0  # the saved world (walls, buildings) is resumed
    world = json.loads((out / "summary.json").read_text())["config"]["world"]
    assert world["walls"] is True and len(world["obstacles"]) == 5
    # another scenario (its polygon and car differ) still refuses the checkpoint
    assert (
        main(
            [
                "run",
                str(ROOT / "scenarios" / "polygon.sumocfg"),
                "--resume",
                str(out / "checkpoint-10.npz"),
                "--steps",
                "30",
                "--quiet",
            ]
        )
        == 2
    )


UTM32 = "+proj=utm +zone=32 +ellps=WGS84 +datum=WGS84 +units=m +no_defs"


def test_geo_shapes_are_read_through_the_net_s_projection_as_sumo_reads_them(tmp_path):
    """A user's polygons drawn on a map are lon, lat (``geo="true"``); they were refused.
    In a net with a projection (here Bologna's: UTM 32 with its netOffset) the driving
    polygon, the obstacles and the buildings given in lon, lat read back as the net
    coordinates they came from, converted to lon, lat by SUMO itself
    (``simulation.convertGeo``): within 1 mm. A net without a projection refuses them in
    one line."""
    import libsumo

    cfg = copy_scenario(tmp_path)
    net = tmp_path / "nets" / f"{NAME}.net.xml"
    edit(net, 'netOffset="0.00,0.00"', 'netOffset="-683542.41,-4928877.56"')
    edit(net, 'projParameter="!"', f'projParameter="{UTM32}"')
    plain = load_scenario(cfg)
    libsumo.start(["sumo", "-n", str(net), "--no-step-log"])
    try:
        add = cfg.parent / f"{NAME}.add.xml"
        text = add.read_text()
        for pid, (_, shape) in polys(add).items():
            lonlat = [libsumo.simulation.convertGeo(x, y) for x, y in shape]
            geo = " ".join(f"{lon!r},{lat!r}" for lon, lat in lonlat)
            old = re.search(rf'<poly id="{pid}"[^>]*?shape="[^"]*"', text, re.S).group(0)
            new = re.sub(r'shape="[^"]*"', f'geo="true" shape="{geo}"', old)
            text = text.replace(old, new)
        add.write_text(text)
    finally:
        libsumo.close()
    geo = load_scenario(cfg)
    assert np.abs(np.subtract(geo.polygon_m, plain.polygon_m)).max() < 1e-3
    for a, b in zip(geo.obstacles, plain.obstacles, strict=True):
        assert np.abs(np.subtract(a.points, b.points)).max() < 1e-3
    built = [resolve(s, ["buildings=on"]).config.world.obstacles for s in (geo, plain)]
    assert len(built[0]) == len(built[1]) > len(plain.obstacles)
    for a, b in zip(*built, strict=True):
        assert np.abs(np.subtract(a, b)).max() < 1e-3 / unit_m(cfg)  # model units
    edit(net, f'projParameter="{UTM32}"', 'projParameter="!"')
    with pytest.raises(Exception, match="a geo shape .* no geo-projection"):
        load_scenario(cfg)


@pytest.mark.parametrize(
    "ring, expected",
    [
        ([(0, 0), (1, 0), (1, 1), (0, 1)], True),  # either way round
        ([(0, 0), (0, 1), (1, 1), (1, 0)], True),
        ([(0, 0), (100, 100), (100, 0), (0, 100)], False),  # a bow-tie
        ([(0, 0), (1, 0), (2, 0), (1, 1)], False),  # a straight vertex
        ([(0, 0), (4, 0), (4, 6), (4, 5), (0, 4)], False),  # a spike back along an edge
        ([(0, 0), (2, 0), (1, 1), (2, 2), (0, 2)], False),  # a reflex corner
        # a pentagram turns the same way at every vertex, but twice round
        ([(np.cos(0.8 * np.pi * k), np.sin(0.8 * np.pi * k)) for k in range(5)], False),
    ],
)
def test_strictly_convex_rings_need_no_self_intersection_test(ring, expected):
    assert convex(np.array(ring), strict=True) is expected


def test_a_ring_let_through_as_strictly_convex_is_simple():
    """The shortcut passes no ring that shapely finds not simple (the test it skips), and
    passes the convex hulls of random points (the common case it is there for)."""
    import shapely

    rng = np.random.default_rng(7)
    passed = 0
    for _ in range(3000):
        points = rng.uniform(-1e3, 1e3, (int(rng.integers(3, 9)), 2))
        if rng.random() < 0.5:  # a convex ring, in either orientation
            hull = shapely.MultiPoint(points).convex_hull
            points = np.asarray(hull.exterior.coords)[:-1]
            points = points[::-1] if rng.random() < 0.5 else points
        ring = [tuple(p) for p in points]
        if convex(np.array(ring), strict=True):
            passed += 1
            assert shapely.LinearRing(ring).is_simple, ring
    assert passed > 1200  # nearly every hull (random rings are seldom convex)


def test_a_scenario_without_obstacles_loads_without_shapely():
    """shapely's import costs a tenth of a second of every run; a scenario whose driving
    area is convex and that has no obstacle poly needs none of it."""
    code = (
        "import sys\n"
        "from bridge.sumo.scenario import load_scenario\n"
        "load_scenario('scenarios/polygon.sumocfg')\n"
        "print('shapely' in sys.modules)\n"
    )
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["False"]
