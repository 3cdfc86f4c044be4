"""The study's selection rule and figure (bridge.experiments.study)."""

import matplotlib.image as mpimg
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from bridge.analysis import figures
from bridge.experiments import study


def _rows(point, seeds, events, overlaps, arrivals, status="completed", **space):
    """Trials with these counts after spawn (and one spawn overlap more in every count)."""
    return [
        {
            "point": point,
            "seed": s,
            "status": st,
            "collision_events_after_spawn": e,
            "overlap_pair_steps_after_spawn": o,
            "collision_events_after_spawn_per_1000": e / 500.0,
            "collision_events": e + 1,
            "overlap_pair_steps": o + 1,
            "collision_events_per_1000": (e + 1) / 500.0,
            "arrivals": a,
            **space,
        }
        for s, e, o, a, st in zip(
            seeds,
            events,
            overlaps,
            arrivals,
            [status] * len(seeds) if isinstance(status, str) else status,
            strict=True,
        )
    ]


def _results(*groups):
    return pd.DataFrame([r for g in groups for r in g])


SEEDS = [100, 101, 102]


def test_select_takes_the_clean_point_with_most_arrivals_over_a_busier_or_faster_one():
    res = _results(
        _rows(0, SEEDS, [0, 0, 0], [0, 0, 0], [50, 60, 70], extent=1.0),  # clean, mean 60
        _rows(1, SEEDS, [0, 1, 0], [0, 3, 0], [90, 90, 90], extent=2.0),  # one seed collides
        _rows(2, SEEDS, [0, 0, 0], [0, 0, 0], [80, 80, 20], extent=3.0),  # clean, mean 60
        _rows(3, SEEDS, [0, 0, 0], [0, 0, 1], [99, 99, 99], extent=4.0),  # an overlap, no event
        _rows(
            4,
            SEEDS,
            [0, 0, 0],
            [0, 0, 0],
            [95, 95, 95],
            ["completed", "diverged", "completed"],
            extent=5.0,
        ),
        _rows(5, SEEDS, [0, 0, 0], [0, 0, 0], [61, 62, 60], extent=6.0),  # clean, mean 61
    )
    assert study.select(res, ("extent",)) == (5, {"extent": 6.0})
    # tie on arrivals between the clean points 0 and 2: the earlier point
    assert study.select(res[res["point"].isin([0, 1, 2])], ("extent",))[0] == 0
    # counting the spawn overlaps too no point is clean: the fewest events, most arrivals
    # (1 per seed everywhere but points 1 and 4: point 3's one overlap no longer matters)
    assert study.select(res, ("extent",), study.ALL_EVENTS)[0] == 3
    assert study.select(res[res["point"] != 3], ("extent",), study.ALL_EVENTS)[0] == 5


def test_select_without_a_clean_point_takes_the_fewest_events_then_most_arrivals():
    res = _results(
        _rows(0, SEEDS, [5, 5, 5], [9, 9, 9], [90, 90, 90], extent=1.0),
        _rows(1, SEEDS, [1, 0, 2], [4, 0, 4], [10, 10, 10], extent=2.0),
        _rows(2, SEEDS, [0, 3, 0], [0, 5, 0], [40, 40, 40], extent=3.0),
    )
    assert study.select(res, ("extent",))[0] == 2  # 1 event per seed, as point 1, more arrivals
    with pytest.raises(ValueError, match="no search point has every trial completed"):
        study.select(_results(_rows(0, [1], [0], [0], [1], "failed")))


def test_pareto_figure_plots_each_point_at_its_means_and_each_policy_at_its_mean(
    tmp_path, monkeypatch
):
    search = _results(
        _rows(0, SEEDS, [0, 0, 0], [0, 0, 0], [50, 60, 70]),
        _rows(1, SEEDS, [3, 6, 9], [5, 5, 5], [90, 91, 92]),
        _rows(2, SEEDS, [0, 0, 0], [0, 0, 0], [1, 2, 3], ["completed", "diverged", "completed"]),
    )
    evaluation = pd.DataFrame(
        [
            {
                "scenario": "polygon",
                "policy": "orca",
                "seed": s,
                "collision_events_after_spawn_per_1000": 0.0,
                "arrivals": 80 + s,
            }
            for s in range(10)
        ]
        + [
            {
                "scenario": "circle-12",
                "policy": "orca",
                "seed": 0,
                "collision_events_after_spawn_per_1000": 5.0,
                "arrivals": 1,
            }
        ]
    )
    captured, save = {}, figures.save

    def keep(fig, path):
        captured["ax"] = fig.axes[0]
        return save(fig, path)

    monkeypatch.setattr(figures, "save", keep)
    path = study.pareto_figure(search, evaluation, tmp_path / "p.png", chosen=0)
    ax = captured["ax"]
    dots = [c.get_offsets() for c in ax.collections if len(c.get_offsets())]
    flat = np.concatenate(dots)
    assert [0.0, 60.0] in flat.tolist()  # point 0 at its means
    assert [6.0 / 500.0, 91.0] in np.round(flat, 12).tolist()  # point 1
    assert [0.0, 2.0] in flat.tolist()  # point 2, hollow (a seed diverged)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "orca (seeds 0-9)" in labels and "chosen point 0 (safe)" in labels
    (orca,) = [c for c in ax.containers if c.get_label() == "orca (seeds 0-9)"]
    assert np.allclose(orca.lines[0].get_xydata(), [[0.0, 84.5]])  # polygon rows only
    assert mpimg.imread(path).shape[:2] == (500, 700)
    plt.close("all")


def test_searches_load_with_the_k_th_stage_numbered_from_1000_k(tmp_path):
    for k, points in enumerate(([0, 1], [0, 5])):
        (tmp_path / f"s{k}").mkdir()
        pd.DataFrame({"point": points, "x": [k, k]}).to_parquet(
            tmp_path / f"s{k}" / "results.parquet"
        )
    got = study.load_searches([tmp_path / "s0", tmp_path / "s1"])
    assert got["point"].tolist() == [0, 1, 1000, 1005] and got["x"].tolist() == [0, 0, 1, 1]


def test_the_search_summary_counts_points_and_names_the_pick(tmp_path):
    """Two stages: stage 1 has one clean point (0 events, 0 overlaps on every seed);
    stage 2 a busier one. The rule picks the clean point (point 1 of stage 1), which is
    not `safe`; the counts are the table's."""
    space = {k: 0.5 for k in study.SPACE} | {"inputs": "log1p", "grad_steps": 1}
    s1 = _results(
        _rows(0, SEEDS, [3, 0, 1], [5, 0, 2], [60, 60, 60], **space),
        _rows(1, SEEDS, [0, 0, 0], [0, 0, 0], [50, 51, 52], **space),
    )
    s2 = _results(_rows(0, SEEDS, [9, 9, 9], [9, 9, 9], [70, 70, 70], **space))
    for k, r in enumerate((s1, s2)):
        (tmp_path / str(k)).mkdir()
        r.to_parquet(tmp_path / str(k) / "results.parquet")
    text = study.search_summary([tmp_path / "0", tmp_path / "1"])
    assert "| 3 | 9 | 3 | 1 | 4 | 1 | no |" in text  # 4 clean runs: point 1's three, one more
    assert "| 101 | 0 | 51 | completed |" in text
