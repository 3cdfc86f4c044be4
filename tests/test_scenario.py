"""Scenario parsing (no SUMO started), the committed nets, and every bad input of `run`."""

import gzip
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from bridge.cli import main
from bridge.core.config import ModelConfig
from bridge.core.errors import ConfigError
from bridge.sim.settings import parse_sets
from bridge.sumo.files import marked, mentions, scan_route_file
from bridge.sumo.launch import binary
from bridge.sumo.scenario import load_scenario, resolve

ROOT = Path(__file__).resolve().parents[1]
NETCONVERT = binary("netconvert")  # found as the bridge finds SUMO's executables


def copy_scenario(tmp_path: Path, name: str = "polygon") -> Path:
    """The scenario with its net in a scratch tree of the same layout; returns the cfg."""
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "nets").mkdir()
    for f in (ROOT / "scenarios").glob(f"{name}.*"):
        shutil.copy(f, tmp_path / "scenarios" / f.name)
    net = "crossing" if name == "crossing" else "polygon"
    shutil.copy(ROOT / "nets" / f"{net}.net.xml", tmp_path / "nets")
    return tmp_path / "scenarios" / f"{name}.sumocfg"


def without_regime_note(err: str) -> str:
    """stderr without the load-time warning on the learners' units (the plaza's car is 5
    units long)."""
    return "".join(
        line for line in err.splitlines(keepends=True) if "the learners' car is" not in line
    )


def edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, (old, path)
    path.write_text(text.replace(old, new))


# -- parsing ---------------------------------------------------------------------------


def test_polygon_scenario_is_the_papers_world():
    run = resolve(load_scenario(ROOT / "scenarios" / "polygon.sumocfg"))
    c = run.config
    assert c.model == ModelConfig()  # lambda = 1e6, eta = 0.5, elman, order 1
    w = c.world
    assert w.n == 50 and w.car_length == 260.0 and w.car_width == 140.0
    assert w.arrival_radius == 130.0
    assert w.vertices == ((0.0, 0.0), (5000.0, 0.0), (5000.0, 5000.0), (0.0, 5000.0))
    assert run.scale.metres == 0.02 and run.scale.seconds == 0.1
    assert c.seed == 0 and c.steps == 3000 and run.stay is None


def test_every_scenario_parses():
    for name in ("polygon", "crossing", "plaza"):
        run = resolve(load_scenario(ROOT / "scenarios" / f"{name}.sumocfg"))
        assert run.config.world.n >= 1


def test_overrides_seed_and_steps():
    scn = load_scenario(ROOT / "scenarios" / "polygon.sumocfg")
    run = resolve(
        scn, ["lambda1=3e7", "bridge.inputs=log1p", "grad_clip=1", "stay=5"], seed=7, steps=12
    )
    m = run.config.model
    assert m.lambda1 == 3e7 and m.lambda2 == 1e6 and m.inputs == "log1p" and m.grad_clip == 1.0
    assert run.config.seed == 7 and run.config.steps == 12 and run.stay == 5.0
    assert resolve(scn, ["grad_clip=none"]).config.model.grad_clip is None


@pytest.mark.parametrize(
    "item, message",
    [
        ("nonsense=1", "unknown key 'nonsense'"),
        ("v_max=2", "unknown key 'v_max'"),
        ("lambda1", "expected key=value"),
        ("lambda1=abc", "--set lambda1: cannot parse 'abc'"),
        ("lambda1=-1", "--set lambda1: lambda1 must be >= 0"),
        ("eta=0", "--set eta: eta must be > 0"),
        ("recurrence=lstm", "--set recurrence: unknown recurrence"),
        ("order=2", "--set order: order must be 0 or 1"),
        ("arrival_radius=0", "--set arrival_radius: arrival_radius must be > 0"),
        ("stay=-3", "--set stay: must be > 0"),
        ("lambda2=inf", "--set lambda2: 'inf' is not finite"),
    ],
)
def test_bad_overrides(item, message):
    scn = load_scenario(ROOT / "scenarios" / "polygon.sumocfg")
    with pytest.raises(ConfigError, match=re.escape(message)):
        resolve(scn, [item])


def test_parse_overrides_keeps_order():
    assert [k for k, _, _ in parse_sets(["eta=1", "bridge.eta=2"])] == ["eta", "eta"]


def test_any_simple_polygon(tmp_path):
    cfg = copy_scenario(tmp_path)
    edit(
        cfg.parent / "polygon.add.xml",
        'shape="0,0 100,0 100,100 0,100"',
        'shape="0,0 100,0 100,100 50,40 0,100 0,0"',
    )
    w = resolve(load_scenario(cfg)).config.world
    assert w.vertices[3] == (2500.0, 2000.0) and len(w.vertices) == 6  # closed, as SUMO writes


# -- the committed nets ----------------------------------------------------------------


def strip_comments(text: str) -> str:
    return re.sub(r"<!--.*?-->", "", text, flags=re.S).strip()


@pytest.mark.parametrize("name", ["polygon", "crossing"])
def test_committed_net_is_what_netconvert_makes(tmp_path, name):
    out = tmp_path / f"{name}.net.xml"
    subprocess.run(
        [str(NETCONVERT), "-c", str(ROOT / "nets" / f"{name}.netccfg"), "-o", str(out)],
        check=True,
        capture_output=True,
    )
    committed = (ROOT / "nets" / f"{name}.net.xml").read_text()
    assert strip_comments(out.read_text()) == strip_comments(committed)


@pytest.mark.parametrize("name", ["polygon", "crossing"])
def test_depot_and_frame_are_far_from_the_driving_area(name):
    import shapely

    text = (ROOT / "nets" / f"{name}.net.xml").read_text()
    assert 'netOffset="0.00,0.00"' in text  # no normalisation: coordinates as drawn
    lanes = re.findall(r'<lane id="(depot|frame)_0"[^>]*shape="([^"]+)"', text)
    assert {e for e, _ in lanes} == {"depot", "frame"}
    area = shapely.box(-10, -10, 120, 110)  # every scenario's driving polygon lies in it
    for _, shape in lanes:
        line = shapely.LineString([tuple(map(float, p.split(","))) for p in shape.split()])
        assert line.distance(area) > 900
    # and the net's boundary spans that area (the bridge refuses a polygon outside it)
    x0, y0, x1, y1 = map(float, re.search(r'convBoundary="([^"]+)"', text).group(1).split(","))
    assert x0 <= -10 and y0 <= -10 and x1 >= 120 and y1 >= 110


# -- bad input: one line, exit 2, no outputs -------------------------------------------


def run_cli(args, capsys):
    code = main(["run", *args])
    err = capsys.readouterr().err.strip()
    return code, err


def expect_usage_error(cfg, capsys, tmp_path, pattern, extra=()):
    """Run `bridge run CFG` with ``extra``; the one-line error (matching ``pattern``)."""
    out = tmp_path / "out"
    code, err = run_cli([str(cfg), "--steps", "3", "--quiet", "--out", str(out), *extra], capsys)
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert re.search(pattern, err), err
    assert not out.exists()  # no partial outputs
    return err


def test_missing_sumocfg(tmp_path, capsys):
    pattern = r"sumocfg .*nope\.sumocfg does not exist"
    expect_usage_error(tmp_path / "nope.sumocfg", capsys, tmp_path, pattern)


def test_malformed_sumocfg(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    cfg.write_text("<configuration><input>")
    expect_usage_error(cfg, capsys, tmp_path, r"polygon\.sumocfg is malformed XML")


def test_sumocfg_without_net(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    edit(cfg, '<net-file value="../nets/polygon.net.xml"/>', "")
    expect_usage_error(cfg, capsys, tmp_path, r"polygon\.sumocfg: needs exactly one net-file")


def test_missing_net(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    (tmp_path / "nets" / "polygon.net.xml").unlink()
    expect_usage_error(cfg, capsys, tmp_path, r"net-file .*polygon\.net\.xml does not exist")


def test_malformed_net(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    (tmp_path / "nets" / "polygon.net.xml").write_text("<net><edge></net>")
    expect_usage_error(cfg, capsys, tmp_path, r"net-file .*polygon\.net\.xml is malformed XML")


def test_missing_route_file(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    (cfg.parent / "polygon.rou.xml").unlink()
    expect_usage_error(cfg, capsys, tmp_path, r"route-file .*polygon\.rou\.xml does not exist")


def test_malformed_route_file(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    (cfg.parent / "polygon.rou.xml").write_text("<routes><vehicle id='0'>")
    expect_usage_error(cfg, capsys, tmp_path, r"route-file .*polygon\.rou\.xml is malformed XML")


def test_malformed_additional_file(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    (cfg.parent / "polygon.add.xml").write_text("<additional><poly")
    expect_usage_error(cfg, capsys, tmp_path, r"additional-file .*polygon\.add\.xml is malformed")


def test_no_driving_polygon(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    edit(cfg.parent / "polygon.add.xml", 'type="bridge.driving"', 'type="decoration"')
    expect_usage_error(cfg, capsys, tmp_path, r"polygon\.sumocfg: no driving polygon")


@pytest.mark.parametrize(
    "shape, pattern",
    [
        ("0,0 100,0", r"polygon\.add\.xml: poly 'driving' is degenerate: 2 distinct points"),
        ("0,0 100,0 100,0 0,0", r"poly 'driving' is degenerate: 2 distinct points"),
        ("0,0 50,50 100,100", r"poly 'driving' is degenerate: its points lie on one line"),
        # a symmetric bow-tie has zero signed area but is self-intersecting, and says so
        ("0,0 100,100 100,0 0,100", r"poly 'driving' is self-intersecting \(edges 1 and 3 cross"),
        ("0,0 100,0 0,100 100,90", r"poly 'driving' is self-intersecting \(edges 2 and 4 cross"),
        # 5 km off the net (its boundary: -5000..5000 x -1000..1100)
        (
            "0,5000 100,5000 100,5100 0,5100",
            r"poly 'driving': point 1 \(0, 5000\) lies outside the net's boundary \(-5000, -1000\)",
        ),
        ("0,0 100,0 x,5", r"polygon\.add\.xml: poly 'driving': bad shape point 'x,5'"),
    ],
)
def test_bad_driving_polygon(tmp_path, capsys, shape, pattern):
    cfg = copy_scenario(tmp_path)
    edit(cfg.parent / "polygon.add.xml", 'shape="0,0 100,0 100,100 0,100"', f'shape="{shape}"')
    expect_usage_error(cfg, capsys, tmp_path, pattern)


@pytest.mark.parametrize(
    "extra, name, fix",
    [
        (["--step-length", "0.5"], "step-length", "set it in the sumocfg"),
        (["--step-length=0.5"], "step-length", "set it in the sumocfg"),
        (["-b", "10"], "begin", "set it in the sumocfg"),
        (["--end", "30"], "end", "use --steps"),
        (["--seed", "7"], "seed", "use --seed"),
        (["--no-warnings", "--random"], "random", "use --seed"),
        (["-a", "other.add.xml"], "additional-files", "name them in the sumocfg"),
        (["--net-file", "x.net.xml"], "net-file", "name it in the sumocfg"),
    ],
)
def test_sumo_options_the_sumocfg_decides_are_refused_after_the_separator(
    tmp_path, capsys, extra, name, fix
):
    # SUMO would take them over the sumocfg the bridge read: another clock (a 0.5 s step
    # under a 1 s step's model units), seed or files than the learners'
    cfg = copy_scenario(tmp_path)
    err = expect_usage_error(
        cfg, capsys, tmp_path, rf"reads {name} from the sumocfg", ["--", *extra]
    )
    assert fix in err


def test_sumo_options_sumo_alone_decides_pass_through(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)  # (a value "-1" is no short option)
    code, err = run_cli([str(cfg), "--steps", "1", "--quiet", "--out", str(tmp_path / "ok"),
                         "--", "--time-to-teleport", "-1", "--no-warnings"], capsys)  # fmt: skip
    assert code == 0, err


def test_no_learning_type(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    text = (cfg.parent / "polygon.add.xml").read_text()
    (cfg.parent / "polygon.add.xml").write_text(re.sub(r"<param [^>]*/>", "", text))
    expect_usage_error(cfg, capsys, tmp_path, r"polygon\.sumocfg: no learning vehicle type")


@pytest.mark.parametrize(
    "old, new, pattern",
    [
        (
            'key="bridge.lambda1" value="1e6"',
            'key="bridge.lambda1" value="lots"',
            r"polygon\.add\.xml: vType 'autonomous' param bridge\.lambda1: cannot parse 'lots'",
        ),
        (
            'key="bridge.eta" value="0.5"',
            'key="bridge.eta" value="-0.5"',
            r"polygon\.add\.xml: vType 'autonomous' param bridge\.eta: eta must be > 0",
        ),
        (
            'key="bridge.order" value="1"',
            'key="bridge.order" value="one"',
            r"param bridge\.order: cannot parse 'one'",
        ),
        (
            'key="bridge.eta"',
            'key="bridge.etta"',
            r"polygon\.add\.xml: vType 'autonomous': unknown parameter bridge\.etta",
        ),
        ('maxSpeed="0.2"', "", r"vType 'autonomous': a learning vType needs maxSpeed"),
        ('maxSpeed="0.2"', 'maxSpeed="-1"', r"vType 'autonomous': maxSpeed must be > 0"),
    ],
)
def test_bad_bridge_params(tmp_path, capsys, old, new, pattern):
    cfg = copy_scenario(tmp_path)
    edit(cfg.parent / "polygon.add.xml", old, new)
    expect_usage_error(cfg, capsys, tmp_path, pattern)


def test_set_of_an_unknown_key(tmp_path, capsys):
    cfg = ROOT / "scenarios" / "polygon.sumocfg"
    expect_usage_error(cfg, capsys, tmp_path, r"--set: unknown key 'bogus'", ["--set", "bogus=1"])


def test_unreadable_sumo_checkpoint(tmp_path, capsys):
    cfg = ROOT / "scenarios" / "polygon.sumocfg"
    bad = tmp_path / "checkpoint-3.npz"
    bad.write_bytes(b"not a checkpoint")
    expect_usage_error(
        cfg, capsys, tmp_path, r"cannot read checkpoint .*checkpoint-3.npz", ["--resume", str(bad)]
    )


def test_set_cannot_change_a_resumed_run(tmp_path, capsys):
    cfg = ROOT / "scenarios" / "polygon.sumocfg"
    expect_usage_error(
        cfg,
        capsys,
        tmp_path,
        r"--set cannot change a resumed run",
        ["--resume", str(tmp_path / "checkpoint-3.npz"), "--set", "eta=1"],
    )


# -- checks at load (issue 12): each one line, exit 2, before SUMO starts ----------------


def test_an_unsorted_route_file_names_the_file_and_the_first_entry_out_of_order(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    edit(
        cfg.parent / "polygon.rou.xml",
        '<vehicle id="7" type="autonomous" route="depot" depart="0"',
        '<vehicle id="7" type="autonomous" route="depot" depart="30"',
    )
    pattern = (
        r"route-file .*polygon\.rou\.xml: not sorted by departure: vehicle '8' "
        r"\(depart 0 s\) follows vehicle '7' \(depart 30 s\)"
    )
    expect_usage_error(cfg, capsys, tmp_path, pattern)


def test_an_unsorted_flow_among_vehicles_is_found(tmp_path, capsys):
    cfg = copy_scenario(tmp_path, "plaza")
    text = (cfg.parent / "plaza.rou.xml").read_text()
    # a car of SUMO's default type departing at 10 s after the flow that begins at 20 s
    text = text.replace(
        "</routes>", '    <vehicle id="late" route="depot" depart="10"/>\n</routes>'
    )
    (cfg.parent / "plaza.rou.xml").write_text(text)
    expect_usage_error(
        cfg,
        capsys,
        tmp_path,
        r"vehicle 'late' \(depart 10 s\) follows flow 'visitor' \(depart 20 s\)",
    )


def test_a_learning_vtype_with_no_vehicles(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    text = (cfg.parent / "polygon.add.xml").read_text()
    second = re.search(r"<vType id=\"autonomous\".*?</vType>", text, re.S).group(0)
    text = text.replace(
        "</additional>", second.replace('id="autonomous"', 'id="idle"') + "\n</additional>"
    )
    (cfg.parent / "polygon.add.xml").write_text(text)
    expect_usage_error(
        cfg, capsys, tmp_path, r"polygon\.add\.xml: learning vType 'idle' has no vehicles"
    )


@pytest.mark.parametrize(
    "param, pattern",
    [
        (
            '<param key="bridge.stay" value="abc"/>',
            r"plaza\.rou\.xml: flow 'visitor': bridge\.stay='abc' must be a number of seconds > 0",
        ),
        ('<param key="bridge.stay" value="-5"/>', r"flow 'visitor': bridge\.stay='-5' must be"),
        ('<param key="bridge.stay" value="inf"/>', r"flow 'visitor': bridge\.stay='inf' must be"),
        (
            '<param key="bridge.lambda1" value="5"/>',
            r"flow 'visitor': unknown per-vehicle parameter bridge\.lambda1",
        ),
    ],
)
def test_bad_per_flow_bridge_values_are_refused_at_load(tmp_path, capsys, param, pattern):
    cfg = copy_scenario(tmp_path, "plaza")
    edit(cfg.parent / "plaza.rou.xml", '<param key="bridge.stay" value="60"/>', param)
    expect_usage_error(cfg, capsys, tmp_path, pattern)


def test_a_bridge_param_on_a_vehicle_that_does_not_learn(tmp_path, capsys):
    cfg = copy_scenario(tmp_path, "crossing")
    edit(
        cfg.parent / "crossing.rou.xml",
        '<vehicle id="car_east.0" type="car" route="eastward" '
        'depart="0" departPos="10" departSpeed="max"/>',
        '<vehicle id="car_east.0" type="car" '
        'route="eastward" depart="0" departPos="10" departSpeed="max"><param key="bridge.stay" '
        'value="5"/></vehicle>',
    )
    expect_usage_error(
        cfg,
        capsys,
        tmp_path,
        r"vehicle 'car_east\.0': bridge\.stay on a vehicle that does not learn",
    )


def test_lambda_in_the_papers_units_is_rescaled_by_the_car_length(tmp_path):
    """plaza: a 5 m car, 1 m per unit; the paper's 3e7 for its 260-unit car is
    3e7 x (5/260)^3 = 213.36 here (computed by hand, not by the code under test)."""
    scn = load_scenario(ROOT / "scenarios" / "plaza.sumocfg")
    run = resolve(scn, ["lambda_units=paper", "lambda1=3e7", "lambda2=1e6"])
    assert run.config.model.lambda1 == pytest.approx(213.3591260810196, rel=1e-12)
    assert run.config.model.lambda2 == pytest.approx(7.11197086936732, rel=1e-12)
    lambda_notes = [w for w in run.warnings if "passing distance" in w]
    assert run.lambdas["given"] == [3e7, 1e6] and lambda_notes == []
    same = resolve(scn, ["lambda1=3e7"])  # model units: taken as given, and warned about
    assert same.config.model.lambda1 == 3e7 and same.lambdas is None
    lambda_notes = [w for w in same.warnings if "passing distance" in w]
    assert (
        len(lambda_notes) == 1
        and "lambda1 = 3e+07 gives a passing distance" in (lambda_notes[0])
        and "--set lambda_units=paper" in lambda_notes[0]
    )
    with pytest.raises(ConfigError, match=r"--set lambda_units: 'metric' is not one of"):
        resolve(scn, ["lambda_units=metric"])


def test_the_paper_scenario_draws_no_lambda_warning():
    run = resolve(load_scenario(ROOT / "scenarios" / "polygon.sumocfg"))
    assert run.warnings == ()  # lambda 1e6: passing distance 100 against a 260-unit car


def test_a_vehicle_of_a_distribution_holding_the_learning_vtype(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    text = (cfg.parent / "polygon.add.xml").read_text()
    text = text.replace(
        "</additional>", '<vTypeDistribution id="mix" vTypes="autonomous"/>\n</additional>'
    )
    (cfg.parent / "polygon.add.xml").write_text(text)
    edit(
        cfg.parent / "polygon.rou.xml",
        '<vehicle id="7" type="autonomous"',
        '<vehicle id="7" type="mix"',
    )
    expect_usage_error(
        cfg,
        capsys,
        tmp_path,
        r"polygon\.rou\.xml: vehicle '7' has type 'mix', "
        r"a vTypeDistribution holding the learning vType 'autonomous'",
    )


def write_routes(path: Path, body: str) -> Path:
    path.write_text(f'<routes>\n<route id="r" edges="depot"/>\n{body}\n</routes>\n')
    return path


def test_a_route_file_s_bytes_say_whether_it_holds_more_than_its_entries(tmp_path):
    routes = write_routes(
        tmp_path / "city.rou.xml",
        '<vehicle id="a" type="car" route="r" depart="0"><stop lane="x" duration="5"/>'
        '</vehicle>\n<person id="p" depart="1"><walk edges="depot"/></person>\n'
        '<flow id="f" type="bus" route="r" begin="2" number="3"/>',
    )
    data = routes.read_bytes()
    assert not marked(data) and scan_route_file(routes, data) is None
    assert mentions(data, {"car"}) and mentions(data, {"bus", "x"}) and not mentions(data, {"tram"})
    assert mentions(data.replace(b"car", b"c&amp;r"), {"c&r"})  # (as XML writes it)
    assert mentions("<routes>é</routes>".encode("latin-1"), {"é"})  # (another encoding)
    assert marked(data.decode().encode("utf-16"))  # (no byte test reads UTF-16)
    # (a mark: the file is kept as a tree, as before)
    edit(routes, "<stop", '<param key="bridge.stay" value="5"/><stop')
    assert marked(routes.read_bytes())


def test_the_scan_keeps_nothing_of_a_files_entries(tmp_path):
    import tracemalloc

    routes = write_routes(
        tmp_path / "big.rou.xml",
        "\n".join(
            f'<vehicle id="v{k}" type="car" route="r" depart="{k}"><stop lane="x" duration="5"/>'
            "</vehicle>"
            for k in range(20_000)
        ),
    )
    tracemalloc.start()
    try:
        data = routes.read_bytes()
        scan_route_file(routes, data)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert not marked(data)
    # the file's bytes and expat's buffer (a tree of it holds 8x the file)
    assert peak < 2 * routes.stat().st_size


def test_learners_in_a_plain_route_file_are_found(tmp_path):
    cfg = copy_scenario(tmp_path)  # (its routes hold no vType: they are scanned first)
    routes = cfg.parent / "polygon.rou.xml"
    assert not marked(routes.read_bytes())
    extra = write_routes(
        cfg.parent / "city.rou.xml",
        "\n".join(f'<vehicle id="c{k}" type="car" route="r" depart="{k}"/>' for k in range(5))
        + '\n<vehicle id="late" type="autonomous" route="depot" depart="9" departPos="free"/>',
    )
    edit(cfg, "polygon.rou.xml", f"polygon.rou.xml,{extra.name}")
    scn = load_scenario(cfg)
    assert scn.n_learners == 51 and {routes, extra} < scn.learner_files  # (and the vType's)
    assert [e.id for e in scn.entries][-1] == "late"


def test_a_route_file_naming_learners_is_parsed_once_and_not_scanned(tmp_path, monkeypatch):
    import bridge.sumo.files as files

    scanned = []
    monkeypatch.setattr(files, "scan_route_file", lambda path, *a: scanned.append(path))
    cfg = copy_scenario(tmp_path)
    extra = write_routes(cfg.parent / "city.rou.xml", '<vehicle id="c" route="r" depart="0"/>')
    edit(cfg, "polygon.rou.xml", f"polygon.rou.xml,{extra.name}")
    assert load_scenario(cfg).n_learners == 50 and scanned == [extra]


def test_a_learning_vtype_in_a_utf16_route_file_is_found(tmp_path):
    cfg = copy_scenario(tmp_path)
    add = cfg.parent / "polygon.add.xml"
    vtype = re.search(r"<vType .*?</vType>", add.read_text(), re.S).group(0)
    add.write_text(re.sub(r"<vType .*?</vType>", "", add.read_text(), flags=re.S))
    routes = cfg.parent / "polygon.rou.xml"
    text = routes.read_text().replace('encoding="UTF-8"', 'encoding="UTF-16"')
    routes.write_bytes(text.replace("<routes>", "<routes>\n" + vtype, 1).encode("utf-16"))
    assert load_scenario(cfg).n_learners == 50


@pytest.mark.parametrize(
    "param",
    [
        '<param key="&#98;ridge.stay" value="5"/>',  # (a character reference spells it)
        '<param key="&b;ge.stay" value="5"/>',  # (an entity does)
    ],
)
def test_a_spelled_out_bridge_param_in_a_plain_route_file_is_still_read(tmp_path, param):
    cfg = copy_scenario(tmp_path)
    routes = write_routes(
        cfg.parent / "city.rou.xml", f'<vehicle id="car0" route="r" depart="0">{param}</vehicle>'
    )
    if "&b;" in param:
        text = routes.read_text()
        routes.write_text('<!DOCTYPE routes [<!ENTITY b "brid">]>\n' + text)
    edit(cfg, "polygon.rou.xml", f"polygon.rou.xml,{routes.name}")
    with pytest.raises(ConfigError, match=r"vehicle 'car0': bridge\.stay on a vehicle that"):
        load_scenario(cfg)


@pytest.fixture(scope="module")
def sumo_checkpoint(tmp_path_factory):
    """A 4-step SUMO run of the one-car scenario and its last checkpoint."""
    out = tmp_path_factory.mktemp("sumo-ckpt") / "run"
    assert (
        main(
            [
                "run",
                str(ROOT / "scenarios" / "alone.sumocfg"),
                "--steps",
                "4",
                "--quiet",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    return out / "checkpoint-4.npz"


def test_sumo_steps_below_the_checkpoint_s_step(tmp_path, capsys, sumo_checkpoint):
    cfg = ROOT / "scenarios" / "alone.sumocfg"
    before = sorted(p.name for p in sumo_checkpoint.parent.iterdir())
    err = expect_usage_error(
        cfg,
        capsys,
        tmp_path,
        "^bridge run: error: ",
        ["--resume", str(sumo_checkpoint), "--steps", "3"],
    )
    assert err == "bridge run: error: --steps 3 (the new total) is not past the checkpoint's step 4"
    assert sorted(p.name for p in sumo_checkpoint.parent.iterdir()) == before


def test_sumo_checkpoint_of_another_scenario(tmp_path, capsys, sumo_checkpoint):
    cfg = ROOT / "scenarios" / "head-on.sumocfg"
    err = expect_usage_error(
        cfg,
        capsys,
        tmp_path,
        "^bridge run: error: ",
        ["--resume", str(sumo_checkpoint), "--steps", "8"],
    )
    assert err == (
        f"bridge run: error: checkpoint {sumo_checkpoint} is not from a run of "
        f"{cfg} (its world differs)"
    )


# -- per-vehicle layouts (bridge.start, heading, goals, on_arrival) ---------------------

HEAD_ON_START = '<param key="bridge.start" value="1900.0,2500.0"/>'


def copy_head_on(tmp_path: Path) -> Path:
    """The head-on scenario: two vehicles, each with its own layout."""
    return copy_scenario(tmp_path, "head-on")


@pytest.mark.parametrize(
    "old, new, pattern",
    [
        (
            HEAD_ON_START,
            '<param key="bridge.start" value="abc"/>',
            r"head-on\.rou\.xml: vehicle '0': bridge\.start='abc' must be one point x,y",
        ),
        (
            HEAD_ON_START,
            '<param key="bridge.start" value="1,2 3,4"/>',
            r"vehicle '0': bridge\.start='1,2 3,4' must be one point",
        ),
        (
            HEAD_ON_START,
            '<param key="bridge.start" value="nan,2"/>',
            r"vehicle '0': bridge\.start='nan,2' must be one point",
        ),
        (
            '<param key="bridge.heading" value="1.0,0.0"/>',
            '<param key="bridge.heading" value="0,0"/>',
            r"vehicle '0': bridge\.heading='0,0' must be a non-zero direction",
        ),
        (
            '<param key="bridge.goals" value="4000.0,2500.0"/>',
            '<param key="bridge.goals" value=""/>',
            r"vehicle '0': bridge\.goals='' must be one or more points",
        ),
        (
            '<param key="bridge.goals" value="4000.0,2500.0"/>',
            '<param key="bridge.goals" value="4000,2500 1,2,3"/>',
            r"vehicle '0': bridge\.goals='4000,2500 1,2,3' must be one or more points",
        ),
        (
            '<param key="bridge.on_arrival" value="redraw"/>',
            '<param key="bridge.on_arrival" value="park"/>',
            r"vehicle '0': bridge\.on_arrival='park' must be one of redraw, next, stop, leave",
        ),
        (
            '<param key="bridge.heading" value="1.0,0.0"/>',
            "",
            r"vehicle '0': bridge\.start needs bridge\.heading too",
        ),
        (
            HEAD_ON_START + "\n        " + '<param key="bridge.heading" value="1.0,0.0"/>\n'
            '        <param key="bridge.goals" value="4000.0,2500.0"/>\n'
            '        <param key="bridge.on_arrival" value="redraw"/>',
            "",
            r"vehicle '0': has no bridge\.start while .*vehicle '1' has one",
        ),
        (
            HEAD_ON_START,
            '<param key="bridge.start" value="6000,2500"/>',
            r"vehicle '0': bridge\.start point \(6000, 2500\) lies outside .*head-on\.add\.xml: "
            r"poly 'driving' \(model units: the polygon is \(0, 0\) - \(5000, 5000\)\)",
        ),
        (
            '<param key="bridge.goals" value="4000.0,2500.0"/>',
            '<param key="bridge.goals" value="4000,2500 2500,-1"/>',
            r"vehicle '0': bridge\.goals point \(2500, -1\) lies outside",
        ),
    ],
)
def test_bad_per_vehicle_layouts_are_refused_at_load(tmp_path, capsys, old, new, pattern):
    cfg = copy_head_on(tmp_path)
    rou = cfg.parent / "head-on.rou.xml"
    text = rou.read_text()
    assert old in text, old
    rou.write_text(text.replace(old, new, 1))  # vehicle 0's only
    expect_usage_error(cfg, capsys, tmp_path, pattern)


FLOW_LAYOUT = (
    '<param key="bridge.start" value="2500,2500"/><param key="bridge.heading" '
    'value="1,0"/><param key="bridge.goals" value="4000,2500"/>'
)


def head_on_with_a_flow(tmp_path: Path, layout: str = FLOW_LAYOUT) -> Path:
    """head-on's two vehicles and a flow of three more learners with ``layout``."""
    cfg = copy_head_on(tmp_path)
    edit(
        cfg.parent / "head-on.rou.xml",
        "</routes>",
        '<flow id="f" type="autonomous" route="depot" begin="1" end="4" period="1" '
        f'departSpeed="0" departPos="free">{layout}</flow>\n</routes>',
    )
    return cfg


@pytest.mark.parametrize(
    "old, new, pattern",
    [
        (
            'value="2500,2500"',
            'value="2500"',
            r"head-on\.rou\.xml: flow 'f': bridge\.start='2500' "
            r"must be one point x,y",
        ),
        ('value="1,0"', 'value="0,0"', r"flow 'f': bridge\.heading='0,0' must be a non-zero"),
        (
            'value="4000,2500"',
            'value="4000,9000"',
            r"flow 'f': bridge\.goals point \(4000, 9000\) "
            r"lies outside",
        ),
        (
            '<param key="bridge.goals" value="4000,2500"/>',
            "",
            r"flow 'f': bridge\.start needs bridge\.goals too",
        ),
    ],
)
def test_bad_per_flow_layouts_are_refused_at_load(tmp_path, capsys, old, new, pattern):
    cfg = head_on_with_a_flow(tmp_path, FLOW_LAYOUT.replace(old, new))
    expect_usage_error(cfg, capsys, tmp_path, pattern)


def test_a_flow_s_layout_is_every_vehicle_s(tmp_path):
    run = resolve(load_scenario(head_on_with_a_flow(tmp_path)))
    lay = run.initial
    assert lay.ids == ("0", "1", "f") and lay.flows == {"f"}
    assert [lay.row(i) for i in ("0", "1", "f.0", "f.2", "f", "f.x", "g.0")] == [
        0,
        1,
        2,
        2,
        2,
        None,
        None,
    ]
    assert lay.r[2].tolist() == [2500.0, 2500.0]


def test_a_layout_and_bridge_preset_exclude_each_other(tmp_path, capsys):
    cfg = copy_head_on(tmp_path)
    expect_usage_error(
        cfg,
        capsys,
        tmp_path,
        r"vehicle '0': bridge\.start and --set preset exclude each other",
        extra=("--set", "preset=head-on"),
    )


def test_the_layout_is_the_files_values_in_file_order(tmp_path):
    cfg = copy_head_on(tmp_path)
    edit(
        cfg.parent / "head-on.rou.xml",
        '<param key="bridge.goals" value="4000.0,2500.0"/>',
        '<param key="bridge.goals" value="4000,2500 3000,3000 2500,1000"/>',
    )
    rou = cfg.parent / "head-on.rou.xml"
    rou.write_text(rou.read_text().replace('value="redraw"', 'value="next"', 1))  # vehicle 0
    run = resolve(load_scenario(cfg))
    lay = run.initial
    assert lay.r.tolist() == [[1900.0, 2500.0], [3100.0, 2500.0]]
    assert lay.heading.tolist() == [[1.0, 0.0], [-1.0, 0.0]]
    assert lay.route(0).tolist() == [[4000.0, 2500.0], [3000.0, 3000.0], [2500.0, 1000.0]]
    assert lay.route(1).tolist() == [[1000.0, 2500.0]]
    assert lay.on_arrival == ("next", "redraw")
    # stop: accepted in both backends
    edit(rou, 'value="next"', 'value="stop"')
    run = resolve(load_scenario(cfg))
    assert run.initial.on_arrival == ("stop", "redraw")


def test_kinematic_scenario_drives_the_goal_list_and_stops(tmp_path):
    """One learner alone (no other body to learn from: it drives straight at its goal
    once turned): goals in order, then parked where it arrived."""
    cfg = copy_scenario(tmp_path, "alone")
    edit(
        cfg.parent / "alone.rou.xml",
        '<param key="bridge.goals" value="3250.0,2500.0"/>',
        '<param key="bridge.goals" value="3250,2500 3250,2900"/>',
    )
    edit(cfg.parent / "alone.rou.xml", 'value="redraw"', 'value="stop"')
    out = tmp_path / "out"
    assert (
        main(["kinematic", "--scenario", str(cfg), "--steps", "4000", "--quiet", "--out", str(out)])
        == 0
    )
    import pandas as pd

    t = pd.read_parquet(out / "trace.parquet")
    goals = [tuple(g) for g in t[["dest_x", "dest_y"]].drop_duplicates().to_numpy().tolist()]
    assert goals == [(3250.0, 2500.0), (3250.0, 2900.0)]
    final = t.iloc[-1]
    # parked once within the arrival radius (130) of its last goal: no longer driven,
    # so no longer traced (the run goes on to step 4000 with it as an obstacle)
    step = final["step"] + 1
    r_next = np.array([final["x"], final["y"]]) + [final["vx"], final["vy"]]  # eps = 1
    assert np.hypot(*(r_next - [3250.0, 2900.0])) <= 130.0
    assert step < 4000
    s = json.loads((out / "summary.json").read_text())
    assert s["steps_done"] == 4000 and s["metrics"]["arrivals"] == 2
    assert s["scenario_ids"] == ["0"]


@pytest.mark.parametrize(
    "flags, pattern",
    [
        (["--lambda1", "5"], r"--lambda1 cannot be combined with --scenario"),
        (["--n", "3"], r"--n cannot be combined with --scenario"),
        (["--preset", "alone"], r"--preset cannot be combined with --scenario"),
        (["--set", "lambda1=abc"], r"--set lambda1: cannot parse 'abc'"),
    ],
)
def test_kinematic_scenario_bad_flags(tmp_path, capsys, flags, pattern):
    cfg = copy_head_on(tmp_path)
    out = tmp_path / "out"
    code = main(["kinematic", "--scenario", str(cfg), "--quiet", "--out", str(out), *flags])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and re.search(pattern, err), err
    assert not out.exists()


def test_kinematic_scenario_errors_are_the_loads(tmp_path, capsys):
    """The same checks at load as bridge run: one line, exit 2, no outputs."""
    cfg = copy_head_on(tmp_path)
    edit(cfg.parent / "head-on.rou.xml", HEAD_ON_START, '<param key="bridge.start" value="x"/>')
    out = tmp_path / "out"
    assert main(["kinematic", "--scenario", str(cfg), "--quiet", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "vehicle '0': bridge.start='x' must be" in err
    assert not out.exists()


def test_kinematic_scenario_seed_and_steps_are_the_sumocfgs_unless_given(tmp_path):
    cfg = copy_head_on(tmp_path)
    edit(cfg, '<seed value="0"/>', '<seed value="7"/>')
    edit(cfg, '<end value="200.2"/>', '<end value="1"/>')
    out = tmp_path / "a"
    assert main(["kinematic", "--scenario", str(cfg), "--quiet", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    # end 1 s at step-length 0.1: 10 SUMO steps, of which `bridge run` takes two first
    assert (s["config"]["seed"], s["steps_done"]) == (7, 8)
    out = tmp_path / "b"
    assert (
        main(
            [
                "kinematic",
                "--scenario",
                str(cfg),
                "--seed",
                "0",
                "--steps",
                "10000",
                "--quiet",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    s = json.loads((out / "summary.json").read_text())
    assert (s["config"]["seed"], s["steps_done"]) == (0, 10000)


def test_kinematic_scenario_replays_departures_flows_and_stays(tmp_path, capsys):
    """The plaza's flow enters as SUMO departs it (begin 20 s, every 5 s, ids visitor.K)
    and each visitor leaves after its bridge.stay (here 2 s = 20 steps)."""
    cfg = copy_scenario(tmp_path, "plaza")
    edit(
        cfg.parent / "plaza.rou.xml", 'key="bridge.stay" value="60"', 'key="bridge.stay" value="2"'
    )
    out = tmp_path / "out"
    assert (
        main(["kinematic", "--scenario", str(cfg), "--steps", "260", "--quiet", "--out", str(out)])
        == 0
    )
    # nothing only SUMO honours any more; the plaza's 5-unit car is far from the paper's
    assert without_regime_note(capsys.readouterr().err) == ""
    import pandas as pd

    t = pd.read_parquet(out / "trace.parquet")
    steps = t.groupby("id")["step"].agg(["min", "max", "count"])
    assert set(steps.index) == {str(i) for i in range(30)} | {"visitor.0", "visitor.1"}
    assert (steps.loc["visitor.0"].tolist(), steps.loc["visitor.1"].tolist()) == (
        [200, 220, 21],
        [250, 259, 10],
    )
    assert (steps.loc["0"].tolist()) == [0, 259, 260]


@pytest.mark.parametrize(
    "attrs, pattern",
    [
        (
            'begin="0" probability="0.1"',
            r"flow 'f': probability='0\.1' \(a random flow\) cannot "
            r"be replayed by bridge kinematic --scenario",
        ),
        ('begin="0" period="exp(0.1)"', r"flow 'f': period='exp\(0\.1\)' cannot be replayed"),
        ('begin="0" number="3"', r"flow 'f': a flow needs period, vehsPerHour or number and end"),
    ],
)
def test_kinematic_scenario_refuses_flows_it_cannot_replay(tmp_path, capsys, attrs, pattern):
    cfg = copy_scenario(tmp_path, "plaza")
    edit(
        cfg.parent / "plaza.rou.xml",
        '<flow id="visitor" type="plaza_car" route="depot" begin="20" end="200" period="5"',
        f'<flow id="f" type="plaza_car" route="depot" {attrs}',
    )
    out = tmp_path / "out"
    assert (
        main(["kinematic", "--scenario", str(cfg), "--steps", "5", "--quiet", "--out", str(out)])
        == 2
    )
    err = without_regime_note(capsys.readouterr().err).strip()
    assert len(err.splitlines()) == 1 and re.search(pattern, err), err
    assert not out.exists()


# -- input forms SUMO reads (issue 28) ----------------------------------------------------


def test_gzip_files_are_read_by_their_bytes_whatever_their_name(tmp_path, capsys):
    """SUMO reads a gzip'd file named .xml and a plain one named .gz alike (measured)."""
    cfg = copy_scenario(tmp_path)
    net = tmp_path / "nets" / "polygon.net.xml"
    net.write_bytes(gzip.compress(net.read_bytes()))  # gzip'd, still named .net.xml
    rou = cfg.parent / "polygon.rou.xml"
    rou.rename(cfg.parent / "polygon.rou.xml.gz")  # plain, named .gz
    edit(cfg, "polygon.rou.xml", "polygon.rou.xml.gz")
    scn = load_scenario(cfg)
    assert scn.n_learners == 50 and len(scn.net_edges) > 0
    (cfg.parent / "polygon.rou.xml.gz").write_bytes(gzip.compress(rou.name.encode())[:12])
    expect_usage_error(
        cfg, capsys, tmp_path, r"route-file .*polygon\.rou\.xml\.gz is a broken gzip file"
    )


def test_an_included_additional_file_is_read(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    add = cfg.parent / "polygon.add.xml"
    (cfg.parent / "inner").mkdir()
    shutil.move(add, cfg.parent / "inner" / "learners.xml")
    add.write_text('<additional>\n    <include href="inner/learners.xml"/>\n</additional>\n')
    assert load_scenario(cfg).polygon_source.endswith("poly 'driving'")
    add.write_text('<additional><include href="inner/nope.xml"/></additional>')
    expect_usage_error(
        cfg, capsys, tmp_path, r"additional-file .*polygon\.add\.xml: included file .*nope\.xml"
    )


def test_file_lists_split_on_commas_only_as_sumo_does(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    edit(cfg, 'value="polygon.rou.xml"', 'value=" polygon.rou.xml , polygon.rou.xml"')
    assert [p.name for p in load_scenario(cfg).route_files] == ["polygon.rou.xml"] * 2
    # SUMO 1.28 reads "a b" as one file name (it reports "a b" as not accessible)
    edit(cfg, 'value=" polygon.rou.xml , polygon.rou.xml"', 'value="polygon.rou.xml other.xml"')
    expect_usage_error(cfg, capsys, tmp_path, r"route-file .*polygon\.rou\.xml other\.xml does not")


def test_clock_format_times_are_seconds(tmp_path):
    cfg = copy_scenario(tmp_path, "plaza")
    edit(cfg, '<begin value="0"/>', '<begin value="0:00:01"/>')
    edit(
        cfg.parent / "plaza.rou.xml",
        '<flow id="visitor" type="plaza_car" route="depot" begin="20" end="200" period="5"',
        '<flow id="visitor" type="plaza_car" route="depot" begin="0:00:20" end="0:0:03:20" '
        'period="5"',
    )
    edit(
        cfg.parent / "plaza.rou.xml",
        'key="bridge.stay" value="60"',
        'key="bridge.stay" value="0:01:00"',
    )
    scn = load_scenario(cfg)
    assert scn.begin == 1.0
    visitor = [e for e in scn.entries if e.id == "visitor"][0]
    assert dict(visitor.attrs)["begin"] == "20.0" and dict(visitor.attrs)["end"] == "200.0"
    assert visitor.stay == 60.0


def test_the_seed_is_given_then_the_sumocfg_s_then_sumo_s_default(tmp_path):
    cfg = copy_scenario(tmp_path)
    edit(cfg, '<seed value="0"/>', '<seed value="7"/>')
    run = resolve(load_scenario(cfg))
    assert (run.config.seed, run.seed_from) == (7, "sumocfg")
    run = resolve(load_scenario(cfg), seed=3)
    assert (run.config.seed, run.seed_from) == (3, "--seed")
    edit(cfg, '<seed value="7"/>', "")
    run = resolve(load_scenario(cfg))
    assert (run.config.seed, run.seed_from) == (23423, "SUMO's default")  # sumo's own


@pytest.mark.parametrize(
    "max_speed, warned",
    [("0.2", False), ("1.99", False), ("2.01", True), ("10", True)],
)
def test_a_car_far_outside_the_papers_regime_is_warned_of(tmp_path, max_speed, warned):
    """The 5.2 m car at step-length 0.1 s: maxSpeed 0.2 m/s is the paper's 260 units
    (1/260 car length per step); 2 m/s would be 26 units (1/26, the threshold): 1.99 m/s
    (26.1 units) is not warned of, 2.01 m/s (25.9 units) is."""
    cfg = copy_scenario(tmp_path)
    edit(cfg.parent / "polygon.add.xml", 'maxSpeed="0.2"', f'maxSpeed="{max_speed}"')
    run = resolve(load_scenario(cfg))
    notes = [w for w in run.warnings if "the learners' car is" in w]
    assert bool(notes) == warned, run.warnings
    if warned:
        units = 5.2 / (float(max_speed) * 0.1)
        lengths = float(max_speed) * 0.1 / 5.2
        assert f"is {units:.3g} units long and moves up to {lengths:.3g} car lengths" in notes[0]
        assert "lower the learning vType's maxSpeed or SUMO's step-length" in notes[0]


def test_a_sumocfg_asking_for_random_gets_a_drawn_recorded_seed_that_repeats_it(tmp_path, capsys):
    """SUMO's <random> seeds SUMO from the clock whatever --seed says, so two runs of one
    seed differed and the summary named a seed that was not SUMO's. Now the bridge draws
    the seed, records it, and keeps SUMO to it: the same --seed gives the same SUMO trips
    (their speed factors drawn from SUMO's stream, vType speedDev 0.1; the trips
    unfinished at the end written too)."""
    cfg = copy_scenario(tmp_path, "crossing")
    edit(cfg, "    </random_number>", '        <random value="yes"/>\n    </random_number>')
    assert load_scenario(cfg).random is True
    drawn = resolve(load_scenario(cfg))
    assert drawn.seed_from == "drawn: the sumocfg's <random>" and 0 <= drawn.config.seed < 2**31
    assert resolve(load_scenario(cfg), seed=4).seed_from == "--seed"
    trips = []
    for k in (1, 2):
        out, info = tmp_path / f"o{k}", tmp_path / f"trips{k}.xml"
        args = [str(cfg), "--steps", "300", "--seed", "7", "--quiet", "--out", str(out)]
        sumo = ["--tripinfo-output", str(info), "--tripinfo-output.write-unfinished"]
        code, err = run_cli([*args, "--", *sumo], capsys)
        assert code == 0, err
        assert json.loads((out / "summary.json").read_text())["seed"] == 7
        trips.append(re.sub(r"<!--.*?-->", "", info.read_text(), flags=re.S))
    assert trips[0] == trips[1] and trips[0].count("<tripinfo ") > 3
    edit(cfg, '<random value="yes"/>', '<random value="sometimes"/>')
    with pytest.raises(ConfigError, match="random 'sometimes' is not a boolean"):
        load_scenario(cfg)


@pytest.mark.parametrize("where", ["sumocfg", "after --"])
def test_sumo_s_demand_scale_scales_the_learners_too_and_says_so(tmp_path, capsys, where):
    cfg = copy_scenario(tmp_path)
    extra = []
    if where == "sumocfg":
        edit(cfg, "    </processing>", '        <scale value="2"/>\n    </processing>')
        assert load_scenario(cfg).demand_scale == 2.0
    else:
        extra = ["--", "--scale", "2"]
    out = tmp_path / "o"
    code, err = run_cli([str(cfg), "--steps", "2", "--quiet", "--out", str(out), *extra], capsys)
    assert code == 0, err
    said = [line for line in err.splitlines() if "--scale 2 scales the learners too" in line]
    assert len(said) == 1, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["learners"] == 2 * 50  # the route file's 50, each inserted twice
    assert any("--scale 2" in w for w in summary["warnings"])


def test_a_bad_demand_scale_is_one_line(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    expect_usage_error(
        cfg, capsys, tmp_path, r"--scale after --: scale 'lots' is not", ["--", "--scale", "lots"]
    )
    edit(cfg, "    </processing>", '        <scale value="-1"/>\n    </processing>')
    expect_usage_error(cfg, capsys, tmp_path, r"scale '-1' is not a number >= 0")


def test_a_torch_device_this_machine_lacks_is_one_line(tmp_path, capsys):
    # refused when the learners' policy is built, with SUMO already started
    cfg = copy_scenario(tmp_path)
    pattern = r"device 'cuda:99' cannot run torch here"
    expect_usage_error(cfg, capsys, tmp_path, pattern, ["--set", "device=cuda:99"])


@pytest.mark.parametrize("where", ["sumocfg", "after --", "after -- as =1"])
def test_a_mesoscopic_sumo_is_refused_in_one_line(tmp_path, capsys, where):
    """SUMO's mesoscopic model ignores moveToXY (the learners stay on the depot, at SUMO's
    every step) and answers context subscriptions with nothing: the run completed, learners
    sensing none of SUMO's cars, which SUMO drove through them. Measured here first, so the
    refusal guards what it names; then refused however --mesosim is set."""
    import libsumo

    cfg = copy_scenario(tmp_path, "crossing")
    libsumo.start(["sumo", "-c", str(cfg), "--mesosim", "true", "--no-step-log"])
    try:
        for _ in range(300):
            libsumo.simulationStep()
        learner, car = "0", "car_east.0"
        before = libsumo.vehicle.getPosition(learner)
        libsumo.vehicle.moveToXY(learner, "", 0, 10.0, 10.0, 90.0, 2)
        libsumo.vehicle.subscribeContext(car, libsumo.CMD_GET_VEHICLE_VARIABLE, 1e4)
        libsumo.simulationStep()
        assert libsumo.vehicle.getPosition(learner) == before
        assert libsumo.vehicle.getContextSubscriptionResults(car) == {}
    finally:
        libsumo.close()
    extra = []
    if where == "sumocfg":
        edit(cfg, "    </processing>", '        <mesosim value="true"/>\n    </processing>')
    else:
        extra = ["--", "--mesosim" if where == "after --" else "--mesosim=1"]
    expect_usage_error(
        cfg, capsys, tmp_path, r"SUMO runs with mesosim on: .* stay on the depot", extra
    )


def test_a_variant_keeps_its_meaning_in_a_scenario_of_another_car(tmp_path):
    """A variant's lambdas and extents are given for the paper's 260-unit car. Applied
    to the buildings scenario (a 5-unit car, its own lambdas in its units) they were
    taken as they are: `compare --policies walled` sent every car hundreds of units off
    the plaza (0 arrivals). They are rescaled now, the scenario's own values left as
    given: walled's 3e7 and its walls' 3.75e6 and extent 70 are 3e7 x (5/260)^3 = 213.36,
    26.67 and 70 x 5/260 = 1.346 (by hand); a 260-unit car's scenario keeps them."""
    scn = load_scenario(ROOT / "scenarios" / "buildings.sumocfg")
    run = resolve(scn, ["variant=walled"])
    m = run.config.model
    assert m.lambda1 == m.lambda2 == pytest.approx(213.3591260810196, rel=1e-12)
    assert m.wall_lambda1 == pytest.approx(26.66989076012745, rel=1e-12)
    assert m.wall_extent == pytest.approx(70 * 5 / 260, rel=1e-12)
    assert m.eta == 0.5 and m.extent == 0.0  # the scenario's and the defaults, as given
    assert run.lambdas["variant"] == "walled" and "wall_extent" in run.lambdas["scaled"]
    assert not [w for w in run.warnings if "passing distance" in w]
    paper = resolve(load_scenario(ROOT / "scenarios" / "polygon.sumocfg"), ["variant=walled"])
    assert paper.config.model.lambda1 == 3e7 and paper.config.model.wall_extent == 70.0
    assert paper.lambdas is None
