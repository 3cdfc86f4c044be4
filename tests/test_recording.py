"""Streamed tables: publishing and resuming hold one row group at a time, lose nothing."""

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from conftest import imported_by_default_runs

import bridge.sim.recording as recording
from bridge.sim.recording import TRACE_SCHEMA, TableSink


def columns(step0: int, steps: int, n: int = 10) -> dict:
    """``steps`` frames of ``n`` rows in the trace schema, values from the step and row."""
    k = np.arange(steps * n)
    step = step0 + k // n
    cols = {"step": step, "id": np.array([str(i % n) for i in k], dtype=object)}
    for j, name in enumerate(TRACE_SCHEMA.names[2:-1]):
        cols[name] = step * 100.0 + (k % n) + j / 100
    cols["arrived"] = (k % 7) == 0
    return cols


def write(directory, batches, keep=None):
    sink = TableSink(directory, "trace", TRACE_SCHEMA, keep)
    for step0, steps in batches:
        sink.write(columns(step0, steps))
    return sink


def test_publishing_streams_row_groups_of_bounded_size(tmp_path, monkeypatch):
    monkeypatch.setattr(recording, "ROW_GROUP", 1000)
    write(tmp_path, [(s, 20) for s in range(0, 1000, 20)]).close()  # 10 000 rows
    f = pq.ParquetFile(tmp_path / "trace.parquet")
    sizes = [f.metadata.row_group(i).num_rows for i in range(f.metadata.num_row_groups)]
    assert sum(sizes) == 10_000 and max(sizes) == 1000 and len(sizes) == 10
    t = f.read()
    assert t["step"].to_pylist() == list(np.repeat(np.arange(1000), 10))
    np.testing.assert_array_equal(t["x"].to_numpy(), columns(0, 1000)["x"])
    assert not (tmp_path / "trace.partial.arrows").exists()


def test_only_the_string_columns_are_dictionary_encoded(tmp_path):
    write(tmp_path, [(0, 50)]).close()
    meta = pq.ParquetFile(tmp_path / "trace.parquet").metadata
    encoded = {
        meta.schema.column(i).name: any(
            "DICTIONARY" in e for e in meta.row_group(0).column(i).encodings
        )
        for i in range(meta.num_columns)
    }
    assert encoded == {f.name: f.type == pa.string() for f in TRACE_SCHEMA}
    assert encoded["id"]


def test_resume_keeps_the_earlier_rows_of_a_published_table(tmp_path, monkeypatch):
    monkeypatch.setattr(recording, "ROW_GROUP", 64)
    write(tmp_path, [(0, 30)]).close()
    keep = lambda t: recording.pc.less(t["step"], 12)  # noqa: E731
    write(tmp_path, [(12, 8)], keep).close()
    steps = pq.read_table(tmp_path / "trace.parquet")["step"].to_pylist()
    assert steps == list(np.repeat(np.arange(20), 10))


def test_resume_keeps_the_earlier_rows_of_a_stream_cut_short(tmp_path):
    crashed = write(tmp_path, [(0, 10), (10, 10)])
    crashed._file.close()  # a crash: the stream never finished, nothing was published
    keep = lambda t: recording.pc.less(t["step"], 15)  # noqa: E731
    write(tmp_path, [(15, 5)], keep).close()
    t = pq.read_table(tmp_path / "trace.parquet")
    assert t["step"].to_pylist() == list(np.repeat(np.arange(20), 10))
    np.testing.assert_array_equal(t["y"].to_numpy(), columns(0, 20)["y"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trace.parquet"]


@pytest.mark.parametrize(
    "values, type",
    [
        (np.array(["learner.0", "car 12", ""], dtype=object), pa.string()),
        (np.array(["é", "", "日本", "x"], dtype=object), pa.string()),  # bytes != characters
        (np.array([], dtype=object), pa.string()),
        ((np.arange(13) % 3) == 0, pa.bool_()),  # not a whole number of bytes
        (np.zeros(0, bool), pa.bool_()),
        (np.arange(-3, 9), pa.int64()),
        (np.array([0.1, -2.5e300, np.nan, np.inf]), pa.float64()),
        (np.arange(12.0).reshape(6, 2)[:, 1], pa.float64()),  # a strided view
    ],
)
def test_arrow_arrays_from_buffers_equal_pyarrows_conversion(values, type):
    got = recording.arrow_array(values, type)
    got.validate(full=True)
    want = pa.array(list(values), type=type)
    assert got.type == type and got.null_count == 0 and len(got) == len(want)
    if type == pa.float64():
        np.testing.assert_array_equal(got.to_numpy(), want.to_numpy())  # (NaN equals NaN)
    else:
        assert got.equals(want)


def test_a_run_never_imports_pandas(tmp_path):
    """pandas costs 0.3 s a process: a run, standalone (with its trace: strings and bools)
    or in SUMO, and a sweep's trial worker never import it (arrow_array, lazy imports)."""
    before = "from bridge.experiments.sweep import run_trial"  # (what a Ray worker imports first)
    assert imported_by_default_runs(tmp_path, ["pandas"], before) == [False]
    assert pq.read_table(tmp_path / "k" / "trace.parquet").num_rows == 5 * 50  # cars
