"""``bridge compare``: the grid, one trial = one run, the table's numbers = the runs'."""

import json
import statistics

import pandas as pd
import pytest

from bridge import compare
from bridge.cli import main
from bridge.config import ConfigError

STEPS = 150


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    out = tmp_path_factory.mktemp("cmp") / "c"
    code = main(["compare", "--policies", "stabilised,straight", "--scenarios",
                 "polygon,circle-12", "--seeds", "2", "--steps", str(STEPS), "--out", str(out),
                 "--quiet"])  # fmt: skip
    assert code == 0
    return out


def test_expand_is_the_full_grid_and_checks_names():
    t = compare.expand(["learned", "orca"], ["polygon", "head-on"], [0, 1, 2])
    assert len(t) == 12 and len(set(t)) == 12
    assert {(x.policy, x.scenario, x.seed) for x in t} == {
        (p, s, k) for p in ("learned", "orca") for s in ("polygon", "head-on") for k in range(3)
    }
    with pytest.raises(ConfigError, match="unknown policy 'rvo'.*stabilised"):
        compare.expand(["rvo"], ["polygon"], [0])
    with pytest.raises(ConfigError, match="unknown scenario 'ring'"):
        compare.expand(["orca"], ["ring"], [0])


@pytest.mark.parametrize("policy, scenario, seed, cli", [
    ("straight", "polygon", 1, ["--policy", "straight"]),
    ("stabilised", "circle-12", 0, ["--variant", "stabilised", "--preset", "circle-12"]),
])  # fmt: skip
def test_a_row_equals_the_individual_run(grid, tmp_path, policy, scenario, seed, cli):
    out = tmp_path / "one"
    assert main(["kinematic", *cli, "--seed", str(seed), "--steps", str(STEPS), "--evaluate",
                 "--quiet", "--out", str(out)]) == 0  # fmt: skip
    single = json.loads((out / "summary.json").read_text())["metrics"]
    rows = pd.read_parquet(grid / "results.parquet")
    row = rows[(rows.policy == policy) & (rows.scenario == scenario) & (rows.seed == seed)]
    assert len(row) == 1
    row = row.iloc[0]
    for key, value in single.items():
        got = row[key]
        if value is None:
            assert pd.isna(got), key
        else:
            assert got == value, key


def test_the_table_is_mean_and_sd_of_the_rows(grid):
    rows = pd.read_parquet(grid / "results.parquet")
    text = (grid / "table.md").read_text()
    sub = rows[(rows.policy == "straight") & (rows.scenario == "polygon")]
    xs = sub["collision_events_per_1000"].tolist()
    cell = f"{statistics.mean(xs):.3f} ± {statistics.stdev(xs):.3f}"
    line = next(ln for ln in text.split("### polygon")[1].splitlines()
                if ln.startswith("| straight |"))  # fmt: skip
    assert cell in line.split("|")[4]
    arr = sub["arrivals"].tolist()
    assert f"{statistics.mean(arr):.1f} ± {statistics.stdev(arr):.1f}" in line
    assert (grid / "compare.png").stat().st_size > 10_000


def test_an_existing_comparison_is_not_overwritten(grid, capsys):
    assert main(["compare", "--policies", "straight", "--scenarios", "polygon", "--seeds", "1",
                 "--steps", "2", "--out", str(grid), "--quiet"]) == 2  # fmt: skip
    assert "already holds a comparison" in capsys.readouterr().err
