"""Scenario parsing (no SUMO started), the committed nets, and every bad input of `run`."""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from bridge.cli import main
from bridge.config import ConfigError, ModelConfig
from bridge.scenario import load_scenario, parse_overrides, resolve

ROOT = Path(__file__).resolve().parents[1]
NETCONVERT = Path(__file__).resolve().parents[1] / ".venv" / "bin" / "netconvert"


def copy_scenario(tmp_path: Path, name: str = "polygon") -> Path:
    """The scenario with its net in a scratch tree of the same layout; returns the cfg."""
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "nets").mkdir()
    for f in (ROOT / "scenarios").glob(f"{name}.*"):
        shutil.copy(f, tmp_path / "scenarios" / f.name)
    net = "crossing" if name == "crossing" else "polygon"
    shutil.copy(ROOT / "nets" / f"{net}.net.xml", tmp_path / "nets")
    return tmp_path / "scenarios" / f"{name}.sumocfg"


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
    run = resolve(scn, ["lambda1=3e7", "bridge.inputs=log1p", "grad_clip=1", "stay=5"],
                  seed=7, steps=12)  # fmt: skip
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
    assert [k for k, _, _ in parse_overrides(["eta=1", "bridge.eta=2"])] == ["eta", "eta"]


def test_any_simple_polygon(tmp_path):
    cfg = copy_scenario(tmp_path)
    edit(cfg.parent / "polygon.add.xml", 'shape="0,0 100,0 100,100 0,100"',
         'shape="0,0 100,0 100,100 50,40 0,100 0,0"')  # fmt: skip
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
        check=True, capture_output=True,
    )  # fmt: skip
    committed = (ROOT / "nets" / f"{name}.net.xml").read_text()
    assert strip_comments(out.read_text()) == strip_comments(committed)


def test_depot_is_far_from_the_driving_area():
    text = (ROOT / "nets" / "polygon.net.xml").read_text()
    assert 'netOffset="0.00,0.00"' in text  # no normalisation: coordinates as drawn
    shapes = re.findall(r'<lane [^>]*shape="([^"]+)"', text)
    ys = [float(p.split(",")[1]) for s in shapes for p in s.split()]
    assert max(ys) < -900  # 1 km south of the 100 m x 100 m area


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
        ("0,0 100,0", r"polygon\.add\.xml: poly 'driving' needs at least 3 points"),
        ("0,0 50,50 100,100", r"polygon\.add\.xml: poly 'driving' has zero area"),
        ("0,0 100,0 x,5", r"polygon\.add\.xml: poly 'driving': bad shape point 'x,5'"),
    ],
)
def test_bad_driving_polygon(tmp_path, capsys, shape, pattern):
    cfg = copy_scenario(tmp_path)
    edit(cfg.parent / "polygon.add.xml", 'shape="0,0 100,0 100,100 0,100"', f'shape="{shape}"')
    expect_usage_error(cfg, capsys, tmp_path, pattern)


def test_no_learning_type(tmp_path, capsys):
    cfg = copy_scenario(tmp_path)
    text = (cfg.parent / "polygon.add.xml").read_text()
    (cfg.parent / "polygon.add.xml").write_text(re.sub(r"<param [^>]*/>", "", text))
    expect_usage_error(cfg, capsys, tmp_path, r"polygon\.sumocfg: no learning vehicle type")


@pytest.mark.parametrize(
    "old, new, pattern",
    [
        ('key="bridge.lambda1" value="1e6"', 'key="bridge.lambda1" value="lots"',
         r"polygon\.add\.xml: vType 'autonomous' param bridge\.lambda1: cannot parse 'lots'"),
        ('key="bridge.eta" value="0.5"', 'key="bridge.eta" value="-0.5"',
         r"polygon\.add\.xml: vType 'autonomous' param bridge\.eta: eta must be > 0"),
        ('key="bridge.order" value="1"', 'key="bridge.order" value="one"',
         r"param bridge\.order: cannot parse 'one'"),
        ('key="bridge.eta"', 'key="bridge.etta"',
         r"polygon\.add\.xml: vType 'autonomous': unknown parameter bridge\.etta"),
        ('maxSpeed="0.2"', "", r"vType 'autonomous': a learning vType needs maxSpeed"),
        ('maxSpeed="0.2"', 'maxSpeed="-1"', r"vType 'autonomous': maxSpeed must be > 0"),
    ],
)  # fmt: skip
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
    expect_usage_error(cfg, capsys, tmp_path, r"cannot read checkpoint .*checkpoint-3.npz",
                       ["--resume", str(bad)])  # fmt: skip


def test_set_cannot_change_a_resumed_run(tmp_path, capsys):
    cfg = ROOT / "scenarios" / "polygon.sumocfg"
    expect_usage_error(cfg, capsys, tmp_path, r"--set cannot change a resumed run",
                       ["--resume", str(tmp_path / "checkpoint-3.npz"), "--set", "eta=1"])


@pytest.fixture(scope="module")
def sumo_checkpoint(tmp_path_factory):
    """A 4-step SUMO run of the one-car scenario and its last checkpoint."""
    out = tmp_path_factory.mktemp("sumo-ckpt") / "run"
    assert main(["run", str(ROOT / "scenarios" / "alone.sumocfg"), "--steps", "4", "--quiet",
                 "--out", str(out)]) == 0  # fmt: skip
    return out / "checkpoint-4.npz"


def test_sumo_steps_below_the_checkpoint_s_step(tmp_path, capsys, sumo_checkpoint):
    cfg = ROOT / "scenarios" / "alone.sumocfg"
    before = sorted(p.name for p in sumo_checkpoint.parent.iterdir())
    err = expect_usage_error(cfg, capsys, tmp_path, "^bridge run: error: ",
                             ["--resume", str(sumo_checkpoint), "--steps", "3"])  # fmt: skip
    assert err == "bridge run: error: --steps 3 is before the checkpoint's step 4"
    assert sorted(p.name for p in sumo_checkpoint.parent.iterdir()) == before


def test_sumo_checkpoint_of_another_scenario(tmp_path, capsys, sumo_checkpoint):
    cfg = ROOT / "scenarios" / "head-on.sumocfg"
    err = expect_usage_error(cfg, capsys, tmp_path, "^bridge run: error: ",
                             ["--resume", str(sumo_checkpoint), "--steps", "8"])  # fmt: skip
    assert err == (f"bridge run: error: checkpoint {sumo_checkpoint} is not from a run of "
                   f"{cfg} (its world differs)")  # fmt: skip
