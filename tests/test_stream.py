"""bridge analyse on a city's FCD: streamed in blocks, sizes from the scenario's vTypes,
pairs with a learner by default (hand-made FCD; expectations worked out by hand below)."""

from __future__ import annotations

import gzip
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from bridge.analysis import bodies as B
from bridge.analysis import encounters as E
from bridge.analysis import fcd as F
from bridge.analysis import runs as A
from bridge.analysis import stream as S
from bridge.cli import main
from bridge.core.errors import ConfigError
from bridge.experiments import analyse as X

FRAMES = 13  # t = 0 .. 12 s, 1 s steps
ADD = """<additional>
    <vType id="autonomous" length="5.2" width="2.8" maxSpeed="3">
        <param key="bridge.eta" value="0.5"/>
    </vType>
    <vType id="car" vClass="passenger"/>
</additional>
"""


def city_rows() -> pd.DataFrame:
    """SUMO tabular FCD (front bumpers, navigational degrees), every body at every step.

    - c1, c2 (``car``: SUMO's passenger, 5 x 1.8 m) on a junction: both centres at
      (100, 100) for t = 2..5 (c1 north, c2 east: overlapping), c2 60 m off otherwise;
    - p1, p2 (persons, 0.215 x 0.478 m) sharing a stripe: centres 0.1 m apart, always;
    - learner.0 (``autonomous``, 5.2 x 2.8 m) north at 3 m/s, centre y = 287.4 + 3t at
      x = 300; c3 south at 3 m/s, centre y = 322.7 - 3t at x = 301.
    """
    rows = []
    for t in range(FRAMES):
        c2 = (102.5, 100.0) if 2 <= t <= 5 else (102.5, 160.0)
        for vid, vtype, (x, y), angle, speed in (
            ("c1", "car", (100.0, 102.5), 0.0, 0.0),
            ("c2", "car", c2, 90.0, 0.0),
            ("p1", "DEFAULT_PEDTYPE", (200.0, 200.1075), 0.0, 0.0),
            ("p2", "DEFAULT_PEDTYPE", (200.1, 200.1075), 0.0, 0.0),
            ("learner.0", "autonomous", (300.0, 290.0 + 3 * t), 0.0, 3.0),
            ("c3", "car", (301.0, 320.2 - 3 * t), 180.0, 3.0),
        ):
            rows.append((float(t), vid, vtype, x, y, angle, speed))
    return pd.DataFrame(rows, columns=list(F.TABULAR))


@pytest.fixture
def run_dir(tmp_path) -> Path:
    """A SUMO run folder: summary.json naming its scenario, whose additional file holds
    the vTypes; fcd.parquet and fcd.csv of :func:`city_rows`."""
    d = tmp_path / "run"
    d.mkdir()
    (d / "s.add.xml").write_text(ADD)
    (d / "s.sumocfg").write_text(
        '<configuration><input><additional-files value="s.add.xml"/></input></configuration>'
    )
    summary = {"backend": "sumo", "scenario": "nowhere.sumocfg", "policy_of_type": {}}
    (d / "summary.json").write_text(json.dumps(summary))
    rows = city_rows()
    rows.to_parquet(d / "fcd.parquet")
    rows.to_csv(d / "fcd.csv", sep=";", index=False)
    return d


def options(path, **kw):
    """``bridge analyse``'s options (``pairs``, ``sumocfg``: the flags to come)."""
    base = dict(
        path=Path(path),
        out=None,
        encounters=4,
        animate=False,
        stride=10,
        vtypes=(),
        net=None,
        car_length=None,
        car_width=None,
        pairs="learners",
        sumocfg=None,
    )
    base.update(kw)
    return SimpleNamespace(**base)


# -- sizes -------------------------------------------------------------------------------


def test_sizes_come_from_the_run_folders_scenario_without_vtypes(run_dir):
    """The vTypes of the run's scenario (the copied .sumocfg in the folder), SUMO's
    passenger default for a vType without size, the learners' own; never 260 x 140."""
    b = B.fcd_bodies(run_dir / "fcd.parquet")
    assert (b.lengths["autonomous"], b.widths["autonomous"]) == (5.2, 2.8)
    assert (b.lengths["car"], b.widths["car"]) == (5.0, 1.8)
    assert (b.lengths["DEFAULT_PEDTYPE"], b.widths["DEFAULT_PEDTYPE"]) == (0.215, 0.478)
    assert b.learners == {"autonomous"} and "DEFAULT_PEDTYPE" in b.persons
    assert (b.car_length, b.car_width) == (5.2, 2.8)  # the learners' car
    fa = S.analyse_fcd(run_dir / "fcd.parquet", b)
    # with the model's 260 x 140 car every body 100 m away would overlap the learner;
    # with its own sizes the learner touches c3 only (by hand: |dy| < 5.1 at t = 6 only)
    assert fa.metrics["collision_events"] == 1
    assert fa.collisions[["a", "b"]].values.tolist() == [["c3", "learner.0"]]
    assert fa.collisions["t_start"].tolist() == [6.0]


def test_a_named_sumocfg_gives_the_sizes_and_a_positional_one_its_fcd(run_dir, tmp_path):
    loose = tmp_path / "loose.parquet"
    city_rows().to_parquet(loose)
    b = B.fcd_bodies(loose, sumocfg=run_dir / "s.sumocfg")
    assert b.lengths["car"] == 5.0 and b.learners == {"autonomous"}
    cfg = run_dir / "s.sumocfg"
    cfg.write_text(
        '<configuration><input><additional-files value="s.add.xml"/></input>'
        '<output><fcd-output value="fcd.csv"/></output></configuration>'
    )
    # (a gzip additional file, as SUMO reads it)
    gz = run_dir / "s.add.xml.gz"
    gz.write_bytes(
        gzip.compress(ADD.replace('"car" vClass="passenger"', '"car" vClass="bus"').encode())
    )
    bus = B.fcd_bodies(loose, sumocfg=_cfg(tmp_path, "s.add.xml.gz", run_dir))
    assert (bus.lengths["car"], bus.widths["car"]) == (12.0, 2.5)  # SUMO's bus
    assert main(["analyse", str(cfg), "--out", str(tmp_path / "o")]) == 0
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert m["collision_events"] == 1 and m["learners"] == 1


def _cfg(tmp_path, add, base) -> Path:
    cfg = tmp_path / "gz.sumocfg"
    cfg.write_text(
        f'<configuration><input><additional-files value="{base / add}"/></input></configuration>'
    )
    return cfg


def test_an_unknown_type_is_one_line_naming_it_and_the_fix(tmp_path, capsys):
    """An FCD in metres whose type no file defines gets no default size (it used to get
    the model's 260 x 140 car)."""
    path = tmp_path / "city.parquet"
    city_rows().to_parquet(path)
    assert main(["analyse", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "autonomous, car" in err[0] and "--vtypes" in err[0], err
    assert not (tmp_path / "o").exists()


# -- learners by default -----------------------------------------------------------------


def test_only_pairs_with_a_learner_by_default(run_dir, capsys):
    """By hand: the learner meets c3 head-on (within 10.4 m at t = 5, 6, 7, overlapping at
    t = 6, passing abreast between t = 5 and 6, c3 on its right: it keeps left). SUMO's
    cars overlap on the junction (t = 2..5) and the persons share a stripe (always): not
    counted by default."""
    assert X.analyse_command(options(run_dir / "fcd.parquet")) == 0
    m = json.loads((run_dir / "fcd-analysis" / "metrics.json").read_text())
    assert m["pairs"] == "learners" and m["learners"] == 1
    assert m["collision_events"] == 1 and m["vehicle_vehicle_collision_events"] == 1
    assert m["person_person_collision_events"] == 0
    assert m["encounters"] == 1 and m["overlap_pair_steps"] == 1
    assert m["car_frames"] == FRAMES and m["cars"] == 1  # the learner's frames
    # the rule test pools the learner's pass only, not c3's of the same encounter
    assert m["rule_passes"] == 1 and m["rule_cars"] == 1 and m["rule_share_left"] == 1.0
    assert (m["fcd_vehicles"], m["fcd_persons"]) == (4, 2)
    assert "not collisions in SUMO's sense" not in capsys.readouterr().out


def test_sumo_pairs_on_request_with_the_note(run_dir, capsys):
    """``--pairs all``: by hand, 3 events (learner-c3 at t = 6, c1-c2 at t = 2..5, p1-p2
    at t = 0..12) and both passes of the head-on encounter; the note says why SUMO's own
    overlaps are not collisions."""
    assert X.analyse_command(options(run_dir / "fcd.parquet", pairs="all")) == 0
    assert "not collisions in SUMO's sense" in capsys.readouterr().out
    m = json.loads((run_dir / "fcd-analysis" / "metrics.json").read_text())
    assert m["pairs"] == "all" and m["collision_events"] == 3
    assert m["vehicle_vehicle_collision_events"] == 2
    assert m["person_person_collision_events"] == 1
    assert m["overlap_pair_steps"] == 1 + 4 + FRAMES
    assert m["rule_passes"] == 2 and m["rule_cars"] == 2
    col = pd.read_csv(run_dir / "fcd-analysis" / "collisions.csv")
    assert col[["a", "b", "t_start", "t_end"]].values.tolist() == [
        ["c1", "c2", 2.0, 5.0],
        ["c3", "learner.0", 6.0, 6.0],
        ["p1", "p2", 0.0, 12.0],
    ]


def test_an_fcd_without_learners_says_how_to_pair_sumos_bodies(tmp_path, capsys):
    path = tmp_path / "plain.csv"
    rows = city_rows()
    rows[rows["vehicle_type"] != "autonomous"].to_csv(path, sep=";", index=False)
    (tmp_path / "v.add.xml").write_text(ADD)
    assert X.analyse_command(options(path, vtypes=(tmp_path / "v.add.xml",))) == 0
    assert "no learner in" in capsys.readouterr().out
    m = json.loads((tmp_path / "plain-analysis" / "metrics.json").read_text())
    assert m["collision_events"] == 0 and m["learners"] == 0


# -- streamed ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["fcd.parquet", "fcd.csv"])
def test_the_reader_yields_blocks_of_whole_steps(run_dir, name):
    blocks = list(F.iter_fcd(run_dir / name, rows=10))  # 6 bodies a step
    assert len(blocks) >= FRAMES // 2
    for b in blocks:
        assert len(b) % 6 == 0 and len(b) <= 10 + 6  # whole steps, a batch and a step
    whole = pd.concat(blocks, ignore_index=True)
    pd.testing.assert_frame_equal(whole, F.read_fcd(run_dir / name))


def test_the_xml_reader_streams_chunks(run_dir, monkeypatch):
    rows = F.read_fcd(run_dir / "fcd.parquet")
    text = ["<fcd-export>\n"]
    for t, g in rows.groupby("time"):
        text.append(f'  <timestep time="{t:.2f}">\n')
        for r in g.itertuples():
            tag = "person" if r.type == "DEFAULT_PEDTYPE" else "vehicle"
            text.append(
                f'    <{tag} id="{r.id}" x="{r.x}" y="{r.y}" angle="{r.angle}" '
                f'type="{r.type}" speed="{r.speed}"/>\n'
            )
        text.append("  </timestep>\n")
    path = run_dir / "fcd.xml"
    path.write_text("".join(text) + "</fcd-export>\n")
    monkeypatch.setattr(F, "XML_CHUNK", 600)  # a few elements a chunk
    blocks = list(F.iter_fcd(path))
    assert len(blocks) > FRAMES // 2
    pd.testing.assert_frame_equal(pd.concat(blocks, ignore_index=True), rows)


def test_pairs_are_found_block_by_block_and_equal_the_whole_files(run_dir, monkeypatch):
    """The pair finder only ever sees one block (plus nothing of the others), and the
    encounters and collisions equal those of the whole states table at once."""
    b = B.fcd_bodies(run_dir / "fcd.parquet")
    seen = []
    real = S.pair_steps

    def spy(states, *args, **kw):
        seen.append(len(states))
        return real(states, *args, **kw)

    monkeypatch.setattr(S, "pair_steps", spy)
    fa = S.analyse_fcd(run_dir / "fcd.parquet", b, pairs="all", rows=10)
    assert fa.blocks == len(seen) >= FRAMES // 2 and max(seen) <= 16
    # kept of the pairs: the encounters going on at a block's end; by hand at most the
    # persons' 13 pair-steps (of 3 + 4 + 13 in all), at the record's end
    assert fa.most_open == FRAMES
    raw = F.read_fcd(run_dir / "fcd.parquet")
    st = A.states_from_fcd(F.fcd_centres(raw, b.lengths), b.lengths, b.widths)
    ps = real(st, 2.0 * b.car_length, b.car_width)
    enc = E.encounters(ps, 0, FRAMES - 1).sort_values(["t_closest", "a", "b"], ignore_index=True)
    pd.testing.assert_frame_equal(fa.encounters, enc)
    col = E.collisions(ps)
    pd.testing.assert_frame_equal(fa.collisions, col, check_dtype=False)
    assert len(col) == 3 and len(enc) >= 3


def test_a_time_step_out_of_order_is_refused(tmp_path):
    rows = city_rows()
    path = tmp_path / "shuffled.csv"
    rows.iloc[::-1].to_csv(path, sep=";", index=False)
    with pytest.raises(ConfigError, match="not in time order"):
        list(F.iter_fcd(path))
    assert np.isfinite(F.read_fcd(path)["time"]).all()  # the whole-file reader still reads it


def test_a_passenger_written_at_its_vehicles_position_is_left_out(run_dir):
    """SUMO writes a person riding a vehicle at the vehicle's x, y (bridge/sumo/SUMO.md):
    "rider" rides c3, which meets the learner head-on. Left out, every count is the one
    without it; kept, it would be a second encounter of the learner's and, with
    ``--pairs all``, a person "colliding" with its own car at every step."""
    rows = city_rows()
    c3 = rows[rows["vehicle_id"] == "c3"].assign(vehicle_id="rider", vehicle_type="DEFAULT_PEDTYPE")
    walker = c3.assign(vehicle_id="walker", vehicle_x=c3["vehicle_x"] + 0.01)  # beside it
    both = pd.concat([rows, c3, walker]).sort_values("timestep_time", kind="stable")
    path = run_dir / "riders.parquet"
    both.to_parquet(path)
    b = B.fcd_bodies(run_dir / "fcd.parquet")
    plain, fa = S.analyse_fcd(run_dir / "fcd.parquet", b), S.analyse_fcd(path, b)
    assert fa.metrics["fcd_passengers"] == 1 and "rider" not in fa.ids and "walker" in fa.ids
    assert fa.metrics["fcd_passenger_rows"] == FRAMES  # every row of the rider's
    assert fa.metrics["fcd_persons"] == plain.metrics["fcd_persons"] + 1  # the walker
    # the walker 1 cm beside c3's front: an encounter of the learner's, and only it
    assert fa.metrics["encounters"] == plain.metrics["encounters"] + 1
    assert fa.collisions.equals(plain.collisions)
    every = S.analyse_fcd(path, b, pairs="all")
    riders = every.collisions[(every.collisions[["a", "b"]] == "rider").any(axis=1)]
    assert riders.empty
    mask = S.passengers(both.rename(columns=F.TABULAR), b.persons)
    assert both["vehicle_id"][mask].unique().tolist() == ["rider"]
