"""bridge.experiments.spec: keys read off the flags, every bad spec refused before a trial
starts."""

from __future__ import annotations

import itertools
import tomllib

import numpy as np
import pandas as pd
import pytest

from bridge.cli import main
from bridge.core.errors import ConfigError
from bridge.core.variants import get_variant
from bridge.experiments import flags
from bridge.experiments import spec as S
from bridge.experiments.catalogue import full_grid
from bridge.experiments.reproduce import plan
from bridge.experiments.search import pareto_front

GOOD = """
[grid]
seeds = 2
inputs = ["raw", "log1p"]
lambda1 = [1e6, 3e7]
[base]
n = 4
steps = 20
"""


def test_grid_expands_to_the_cartesian_product(tmp_path, spec_file):
    spec = S.load_spec(spec_file(GOOD))
    trials = S.expand(spec)
    assert len(trials) == 8 and len({t.name for t in trials}) == 8
    got = {(t.keys["lambda1"], t.keys["inputs"], t.keys["seed"]) for t in trials}
    assert got == set(itertools.product([1e6, 3e7], ["raw", "log1p"], [0, 1]))
    t = trials[0]
    # resolved: every bridge kinematic flag, defaults filled in (the results columns)
    assert t.resolved["eta"] == 0.5 and t.resolved["steps"] == 20 and t.resolved["n"] == 4
    assert set(t.resolved) == set(S.kinematic_keys())
    assert t.kind == "kinematic" and t.name.startswith("seed-0_inputs-raw_lambda1-1e+06-")


def test_keys_are_the_kinematic_flags_with_underscores():
    keys = S.kinematic_keys()
    for k in (
        "lambda1",
        "trace_every",
        "grad_clip",
        "arrival_radius",
        "seed",
        "steps",
        "checkpoint_every",
        "preset",
        "recurrence",
    ):
        assert k in keys
    for k in ("out", "resume", "quiet"):  # set by the sweep itself
        assert k not in keys


def test_a_new_kinematic_flag_is_a_sweep_key_without_edits_here(monkeypatch):
    """A flag added to `bridge kinematic` becomes a spec key by itself."""
    original = flags.add_model_flags

    def with_knob(p, defaults):
        original(p, defaults)
        p.add_argument("--brand-new-knob", default="off", choices=("off", "on"), help="knob")

    monkeypatch.setattr(flags, "add_model_flags", with_knob)
    flags.command_parser.cache_clear()
    try:
        assert "brand_new_knob" in S.kinematic_keys()
        assert S.resolve_kinematic({"brand_new_knob": "on"})["brand_new_knob"] == "on"
        with pytest.raises(ConfigError, match="brand_new_knob = 'nope' is not one of off, on"):
            S.resolve_kinematic({"brand_new_knob": "nope"})
    finally:
        monkeypatch.undo()
        flags.command_parser.cache_clear()
    assert "brand_new_knob" not in S.kinematic_keys()


def test_policy_and_variant_are_sweep_keys():
    assert {"policy", "variant"} <= set(S.kinematic_keys())
    assert S.resolve_kinematic({"policy": "orca"})["policy"] == "orca"
    with pytest.raises(ConfigError, match="policy"):
        S.resolve_kinematic({"policy": "nope"})


def test_flags_round_trip():
    actions = S.kinematic_keys()
    for keys in full_grid().values():
        assert S.flags_to_keys(S.keys_to_flags(keys, actions)) == keys
    assert S.flags_to_keys(["--lambda1", "3e7", "--grad-clip", "1"]) == {
        "lambda1": 3e7,
        "grad_clip": 1.0,
    }
    # floats travel by repr: bit-exact through the command line
    x = 0.1 + 0.2
    assert S.flags_to_keys(S.keys_to_flags({"eta": x}, actions))["eta"] == x


def test_a_set_key_that_is_no_flag_travels_as_set_and_is_checked():
    actions = S.kinematic_keys()
    keys = {"variant": "stabilised", "person_lambda1": 2.5e7, "walls": True}
    argv = S.keys_to_flags(keys, actions)
    assert argv == ["--variant", "stabilised", "--set", "person_lambda1=25000000.0"] + [
        "--set",
        "walls=true",
    ]
    resolved = S.resolve_kinematic(keys)
    assert resolved["person_lambda1"] == 2.5e7 and resolved["walls"] is True
    with pytest.raises(ConfigError, match="person_lambda1"):
        S.resolve_kinematic({"person_lambda1": -1.0})
    with pytest.raises(ConfigError, match="unknown key 'stay'"):  # a scenario's key only
        S.resolve_kinematic({"stay": 3.0})


def test_random_samples_are_seeded_and_in_range(tmp_path, spec_file):
    text = """
[base]
steps = 5
[random]
samples = 20
seed = 4
[random.space]
lambda1 = {low = 1e5, high = 1e8, log = true}
eta = {low = 0.1, high = 0.9}
n = {low = 2, high = 5}
inputs = {choices = ["raw", "log1p"]}
"""
    spec = S.load_spec(spec_file(text))
    a, b = S.random_points(spec), S.random_points(spec)
    assert a == b and len(a) == 20
    lam = np.array([p["lambda1"] for p in a])
    assert lam.min() >= 1e5 and lam.max() <= 1e8
    assert np.log10(lam).std() > 0.5  # log-uniform: spread over decades, not near 1e8
    assert all(isinstance(p["n"], int) and 2 <= p["n"] <= 5 for p in a)
    assert {p["inputs"] for p in a} == {"raw", "log1p"}
    other = S.random_points(
        S.parse_spec({**_toml(text), "random": {**_toml(text)["random"], "seed": 5}})
    )
    assert other != a


def _toml(text):
    return tomllib.loads(text)


def test_sumo_trial_keys_are_the_scenario_keys(tmp_path, spec_file):
    spec = S.load_spec(
        spec_file("""
[base]
scenario = "scenarios/polygon.sumocfg"
steps = 10
[grid]
lambda1 = [1e6, 3e7]
""")
    )
    trials = S.expand(spec)
    assert [t.kind for t in trials] == ["sumo", "sumo"]
    assert trials[1].resolved["lambda1"] == 3e7 and trials[1].resolved["steps"] == 10
    assert trials[0].resolved["n"] == 50  # the scenario's learners


def test_a_sumo_trial_s_variant_and_policy_are_columns_and_the_table_s_rows(spec_file):
    """A variant or policy axis of SUMO trials had no results column (only the model
    options it set), so table.md merged its values into one row per scenario."""
    from bridge.experiments import report

    spec = S.load_spec(
        spec_file("""
[base]
scenario = "scenarios/polygon.sumocfg"
steps = 10
[grid]
variant = ["stabilised", "lasting"]
policy = ["learned", "orca"]
""")
    )
    trials = S.expand(spec)
    got = [(t.resolved["variant"], t.resolved["policy"]) for t in trials]
    assert sorted(got) == sorted(itertools.product(["stabilised", "lasting"], ["learned", "orca"]))
    rows = pd.DataFrame([{**t.resolved, "status": "completed", "tau": 1.0} for t in trials])
    table = report.configuration_table(rows, spec.axes, ["tau"])
    assert table.count("| `stabilised` |") == 2 and table.count("| `lasting` |") == 2


def test_pareto_front_against_brute_force():
    rng = np.random.default_rng(1)
    v = rng.integers(0, 6, (40, 2)).astype(float)
    got = set(S_pareto(v, ("min", "max")))
    want = {
        i
        for i in range(len(v))
        if not any(
            v[j, 0] <= v[i, 0] and v[j, 1] >= v[i, 1] and (v[j, 0] < v[i, 0] or v[j, 1] > v[i, 1])
            for j in range(len(v))
        )
    }
    assert got == want and want


def S_pareto(v, modes):
    return pareto_front(v, modes)


BAD = [
    ("[base]\nlamda1 = 1e6\n", "unknown key 'lamda1'"),
    ("[grid]\nlamda1 = [1e6]\n", "unknown key 'lamda1'"),
    ("[grid]\nlambda1 = 1e6\n", "grid: lambda1 must be a non-empty list"),
    ("[grid]\nlambda1 = []\n", "grid: lambda1 must be a non-empty list"),
    ("[grid]\nlambda1 = [1, 1]\n", "grid: lambda1 repeats a value"),
    ("[grid]\neta = [0.5, -1]\n", "trial eta=-1: eta must be > 0, got -1.0"),
    ('[base]\nlambda1 = "big"\n', "lambda1 = 'big'"),
    ('[base]\ninputs = "log2"\n', "inputs = 'log2' is not one of raw, log1p"),
    ('[base]\nrecurrence = "settle-0"\n', "recurrence = 'settle-0'"),
    ("[base]\nsteps = -3\n", "steps = -3"),
    ("[base]\nquiet = true\n", "unknown key 'quiet'"),
    ('[base]\nout = "x"\n', "unknown key 'out'"),
    ('[base]\npreset = "four-way"\n', "preset = 'four-way' is not one of"),
    ("[base]\nlambda1 = 1e6\n[grid]\nlambda1 = [1e7]\n", "grid: lambda1 is also given in base"),
    ("[grid]\nseeds = 0\n", "seeds = 0 must be >= 1"),
    ("[grids]\nlambda1 = [1]\n", "unknown section or key(s) grids"),
    ("timeout_s = -1\n", "timeout_s must be a number > 0"),
    (
        "[random]\nsamples = 3\n[random.space]\neta = {low = 0.9, high = 0.1}\n",
        "eta: low must be < high",
    ),
    (
        "[random]\nsamples = 3\n[random.space]\nlambda1 = {low = 0, high = 1e7, log = true}\n",
        "lambda1: a log range needs low > 0",
    ),
    (
        "[random]\nsamples = 3\n[random.space]\neta = {low = -0.5, high = 0.5}\n",
        "eta must be > 0, got -0.5",
    ),
    (
        '[random]\nsamples = 3\n[random.space]\ninputs = {choices = ["raw", "x"]}\n',
        "inputs = 'x' is not one of",
    ),
    (
        "[random]\nsamples = 3\n[random.space]\neta = {lo = 0.1, high = 0.5}\n",
        "eta: unknown field(s) lo",
    ),
    (
        "[random]\nsamples = 0\n[random.space]\neta = {low = 0.1, high = 0.5}\n",
        "random: samples must be an integer >= 1",
    ),
    ("[random]\n[random.space]\neta = {low = 0.1, high = 0.5}\n", "random: samples"),
    ("[random]\nsamples = 2\n", "random: needs a non-empty [random.space]"),
    (
        '[search]\nmetric = "collisions"\ntrials = 3\n'
        "[search.space]\neta = {low = 0.1, high = 1}\n",
        "metric 'collisions' is not a summary metric",
    ),
    (
        '[search]\nmetric = "tau"\nmode = "least"\ntrials = 3\n[search.space]\n'
        "eta = {low = 0.1, high = 1}\n",
        "mode must be min or max",
    ),
    (
        '[search]\nmetric = "tau"\ntrials = 0\n[search.space]\neta = {low = 0.1, high = 1}\n',
        "trials must be an integer >= 1",
    ),
    (
        '[search]\nmetric = "tau"\ntrials = 2\nconstraints = ["tau < 3"]\n[search.space]\n'
        "eta = {low = 0.1, high = 1}\n",
        "constraint 'tau < 3' is not",
    ),
    (
        '[search]\nmetric = "tau"\ntrials = 2\n[search.space]\norder = {low = 0, high = 3}\n',
        "order = 3 is not one of 0, 1",
    ),
    (
        '[search]\nmetric = "tau"\ntrials = 2\nsampler = "grid"\n[search.space]\n'
        "eta = {low = 0.1, high = 1}\n",
        "sampler must be tpe, random or nsga2",
    ),
    (
        '[search]\nmetric = "tau"\ntrials = 2\n[search.space]\neta = {low = 0.1, high = 1}\n'
        "[random]\nsamples = 2\n[random.space]\nlambda1 = {low = 1, high = 2}\n",
        "random and search exclude each other",
    ),
    ('[base]\nscenario = "scenarios/nowhere.sumocfg"\n', "nowhere.sumocfg"),
    (
        '[base]\nscenario = "scenarios/polygon.sumocfg"\nsize = 300\n',
        "unknown key 'size' for a SUMO scenario",
    ),
    ('[base]\nscenario = "scenarios/polygon.sumocfg"\nrecurrence = "x"\n', "recurrence"),
    ("[base\n", "is not valid TOML"),
]


@pytest.mark.parametrize(("text", "message"), BAD, ids=[f"bad{i}" for i in range(len(BAD))])
def test_every_bad_spec_exits_2_before_any_trial(tmp_path, capsys, text, message, spec_file):
    spec = spec_file(text)
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert message in err and err.startswith("bridge sweep: error: ")
    assert not out.exists()  # nothing started, nothing written


def test_missing_spec_and_bad_flags(tmp_path, capsys, spec_file):
    assert main(["sweep", str(tmp_path / "none.toml")]) == 2
    assert "cannot read spec" in capsys.readouterr().err
    assert main(["sweep"]) == 2
    assert "give a SPEC.toml" in capsys.readouterr().err
    assert main(["sweep", str(spec_file(GOOD)), "--cpus", "0"]) == 2
    assert main(["sweep", str(spec_file(GOOD)), "--timeout", "-1"]) == 2


@pytest.mark.parametrize(
    "name", ["stabilisers", "random-lambda", "search", "polygon-sumo", "reproduce"]
)
def test_the_example_specs_are_valid(name):
    spec = S.load_spec(f"scenarios/sweeps/{name}.toml")
    assert spec.axes


def test_bundle_axis_sets_keys_together_and_reproduce_is_a_spec():
    """scenarios/sweeps/reproduce.toml is `bridge reproduce --full-grid --seeds 5 --steps 10000`."""
    trials = S.expand(S.load_spec("scenarios/sweeps/reproduce.toml"))
    want = plan(5, 10000, 50, full_grid())
    assert len(trials) == len(want) == 65
    got = {(t.labels["setting"], t.resolved["seed"]): t.resolved for t in trials}
    for w in want:
        assert got[(w.labels["variant"], w.resolved["seed"])] == w.resolved
    stab = [t for t in trials if t.labels["setting"] == "stabilised"][0]
    assert stab.keys["lambda1"] == stab.keys["lambda2"] == 3e7 and stab.keys["inputs"] == "log1p"


@pytest.mark.parametrize(
    ("grid", "message"),
    [
        ({"lambda1": [{"lambda2": 1.0}]}, "lambda1 is a key; a bundle axis"),
        ({"setting": [{"label": "a", "eta": 0.5}, 1.0]}, "setting mixes tables and values"),
        ({"setting": [{"label": "a", "eta": 0.5}, {"label": "a", "eta": 0.4}]}, "repeats a label"),
        ({"setting": [{"eta": -1.0}]}, "eta must be > 0"),
        ({"setting": [{"eta": 0.5}], "eta": [0.1]}, "eta is also given in grid"),
    ],
)
def test_bad_bundles(grid, message):
    with pytest.raises(ConfigError, match=message):
        S.expand(S.parse_spec({"base": {"steps": 5}, "grid": grid}))


def test_the_documented_spec_is_valid(tmp_path, spec_file):
    text = open("scenarios/README.md").read().split("## Writing a sweep spec", 1)[1]
    block = text.split("```toml\n", 1)[1].split("```", 1)[0]
    spec = S.load_spec(spec_file(block))
    assert len(S.expand(spec)) == 2 * 2 * 3 * 2 * 8  # lambda1, inputs, seeds, setting, samples


def test_the_study_specs_expand_to_the_runs_the_notes_report():
    # the study: faithful and stabilised over seeds 0-4 at 10^4 steps; nine tau settings x 3
    rule = S.expand(S.load_spec("scenarios/sweeps/study-rule.toml"))
    assert len(rule) == 10
    stab = [t.resolved for t in rule if t.resolved["variant"] == "stabilised"]
    faithful = [t.resolved for t in rule if t.resolved["variant"] is None]
    assert sorted(r["seed"] for r in stab) == sorted(r["seed"] for r in faithful) == [0, 1, 2, 3, 4]
    assert dict(get_variant("stabilised").options) == {
        "inputs": "log1p",
        "grad_clip": 1.0,
        "lambda1": 3e7,
        "lambda2": 3e7,
    }
    assert {(r["inputs"], r["lambda1"], r["n"], r["size"], r["steps"]) for r in faithful} == {
        ("raw", 1e6, 50, 5000.0, 10000)
    }
    tau = S.expand(S.load_spec("scenarios/sweeps/study-tau.toml"))
    assert len(tau) == 27 and {t.resolved["steps"] for t in tau} == {2000}


def test_the_resolved_keys_are_what_the_run_uses():
    """A variant's options and a preset's world show in the results columns."""
    got = S.resolve_kinematic({"variant": "stabilised"})
    assert (got["inputs"], got["grad_clip"], got["lambda1"], got["lambda2"]) == (
        "log1p",
        1.0,
        3e7,
        3e7,
    )
    got = S.resolve_kinematic({"preset": "circle-24"})
    assert (got["n"], got["size"]) == (24, 5000.0)
    assert S.resolve_kinematic({})["inputs"] == "raw"
