"""Run outputs: trace and FCD tables, checkpoints, summary.

Tables stream as they go into an Arrow IPC stream ``<name>.partial.arrows`` (each batch
is flushed, and a stream cut short by a crash still reads up to its last whole batch).
On close they become ``<name>.parquet`` through a temporary file and an atomic rename,
so a ``.parquet`` is never half-written. Resuming keeps the rows before the checkpoint.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from bridge.core.units import centre_to_front, heading_to_angle

# Rows per Parquet row group when publishing a table: the most that is held in memory at
# once, so converting a run's stream costs the same memory at any length (bench.md).
ROW_GROUP = 1 << 16

TRACE_SCHEMA = pa.schema(
    [("step", pa.int64()), ("id", pa.string())]
    + [
        (c, pa.float64())
        for c in (
            "x",
            "y",
            "vx",
            "vy",
            "hx",
            "hy",
            "dest_x",
            "dest_y",
            "phi1",
            "phi2",
            "phi3",
            "phi4",
            "H",
            "H0",
            "H1",
            "H2",
        )
    ]
    + [("arrived", pa.bool_())]
)
LOSS_SCHEMA = pa.schema(
    [("step", pa.int64())] + [(c, pa.float64()) for c in ("H", "H0", "H1", "H2")]
)
FCD_SCHEMA = pa.schema(
    [
        ("timestep_time", pa.float64()),
        ("vehicle_id", pa.string()),
        ("vehicle_x", pa.float64()),
        ("vehicle_y", pa.float64()),
        ("vehicle_angle", pa.float64()),
        ("vehicle_speed", pa.float64()),
        ("vehicle_type", pa.string()),
    ]
)
#: a SUMO run's ``fcd.parquet``: the columns, order and types SUMO 1.28 writes in Parquet
#: (x, y float64, angle and speed float32; bridge/sumo/SUMO.md), less its stale lane
#: columns
SUMO_FCD_SCHEMA = pa.schema(
    [
        ("timestep_time", pa.float64()),
        ("vehicle_id", pa.string()),
        ("vehicle_x", pa.float64()),
        ("vehicle_y", pa.float64()),
        ("vehicle_angle", pa.float32()),
        ("vehicle_type", pa.string()),
        ("vehicle_speed", pa.float32()),
    ]
)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _clean(value):
    """JSON without NaN/Infinity: non-finite floats become null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


def write_json(path: Path, obj: dict) -> None:
    atomic_write_bytes(path, (json.dumps(_clean(obj), indent=2, sort_keys=True) + "\n").encode())


def stream_batches(path: Path):
    """Every whole batch of an IPC stream, one at a time, tolerating a cut-off tail.

    Returns:
        ``(schema, iterator of record batches)``, or None if the stream has no schema.
    """
    try:
        f = pa.OSFile(str(path), "rb")
    except (pa.ArrowInvalid, OSError):
        return None
    try:
        reader = pa.ipc.open_stream(f)
    except (pa.ArrowInvalid, OSError):
        f.close()
        return None

    def batches():
        with f:
            while True:
                try:
                    yield reader.read_next_batch()
                except (StopIteration, pa.ArrowInvalid, OSError):
                    return

    return reader.schema, batches()


def parquet_batches(path: Path):
    """``(schema, iterator of record batches)`` of a Parquet file, read a batch at a time."""
    f = pq.ParquetFile(path)
    return f.schema_arrow, f.iter_batches(batch_size=ROW_GROUP)


def write_parquet(path: Path, schema: pa.Schema, batches, keep=None) -> None:
    """Write record batches to ``path`` atomically, holding one row group at a time.

    Args:
        batches: iterable of record batches (cast to ``schema``).
        keep: optional ``batch -> boolean mask`` of the rows to write.
    """
    tmp = path.with_name(path.name + ".tmp")
    pending, rows = [], 0
    # dictionary pages for the strings (ids, types) only: on the float columns Parquet's
    # default tries one per column chunk and falls back, which made the file larger and
    # cost 3x the time of writing it (bench.md round 23)
    strings = [f.name for f in schema if pa.types.is_string(f.type)]
    with pq.ParquetWriter(tmp, schema, use_dictionary=strings) as writer:
        for batch in batches:
            if keep is not None:
                batch = batch.filter(keep(batch))
            if not batch.num_rows:
                continue
            pending.append(batch.cast(schema) if batch.schema != schema else batch)
            rows += batch.num_rows
            if rows >= ROW_GROUP:
                writer.write_table(pa.Table.from_batches(pending, schema=schema))
                pending, rows = [], 0
        if pending:
            writer.write_table(pa.Table.from_batches(pending, schema=schema))
    os.replace(tmp, path)


_NUMPY = {pa.int64(): np.int64, pa.float64(): np.float64, pa.float32(): np.float32}


def arrow_array(values, type: pa.DataType) -> pa.Array:
    """A column of the schemas here (int64, float64, float32, bool, string) as an Arrow array, built
    from its buffers.

    ``pa.array`` imports pandas (0.3 s) on its first call, whatever it converts, to check
    for pandas objects; built from buffers, a run never imports pandas.

    Args:
        values: ``[n]`` numbers or bools (array-like), or str for ``pa.string()``.
        type: the column's Arrow type.
    """
    if type == pa.string():
        strs = values.tolist() if isinstance(values, np.ndarray) else list(values)
        n, text = len(strs), "".join(strs)
        if text.isascii():  # as ids usually are: a character is a byte, one encode for all
            data, sizes = text.encode(), map(len, strs)
        else:
            encoded = [s.encode() for s in strs]
            data, sizes = b"".join(encoded), map(len, encoded)
        offsets = np.zeros(n + 1, np.int32)
        np.cumsum(np.fromiter(sizes, np.int32, n), out=offsets[1:])
        buffers = [None, pa.py_buffer(offsets), pa.py_buffer(data)]
        return pa.Array.from_buffers(type, n, buffers)
    if type == pa.bool_():
        bits = np.asarray(values, dtype=bool).reshape(-1)
        packed = np.packbits(bits, bitorder="little")  # Arrow's bit order
        return pa.Array.from_buffers(type, bits.size, [None, pa.py_buffer(packed)])
    a = np.ascontiguousarray(values, dtype=_NUMPY[type]).reshape(-1)
    return pa.Array.from_buffers(type, a.size, [None, pa.py_buffer(a)])


class TableSink:
    """Streams record batches of one schema to ``<dir>/<name>.parquet``.

    Args:
        directory: output folder.
        name: file stem (``trace``, ``fcd``).
        schema: the table's schema.
        keep_before: on resume, a predicate ``table -> mask`` selecting the rows of an
            earlier run (its ``.parquet`` or its partial stream) to keep.
    """

    def __init__(self, directory: Path, name: str, schema: pa.Schema, keep_before=None) -> None:
        self.final = directory / f"{name}.parquet"
        self.partial = directory / f"{name}.partial.arrows"
        self.schema = schema
        earlier, source = None, None
        if keep_before is not None:
            if self.final.exists():
                earlier = parquet_batches(self.final)
            elif self.partial.exists():
                # streamed from a copy: the new stream replaces the partial file
                source = self.partial.with_name(self.partial.name + ".earlier")
                os.replace(self.partial, source)
                earlier = stream_batches(source)
        self._file = pa.OSFile(str(self.partial), "wb")
        self._writer = pa.ipc.new_stream(self._file, schema)
        if earlier is not None:
            for batch in earlier[1]:
                kept = batch.filter(keep_before(batch))
                if kept.num_rows:
                    self._writer.write_batch(kept.cast(schema))
            self._file.flush()
        if source is not None:
            source.unlink()
        self._closed = False

    def write(self, columns: dict) -> None:
        batch = pa.record_batch(
            [arrow_array(columns[f.name], f.type) for f in self.schema], schema=self.schema
        )
        if batch.num_rows:
            self._writer.write_batch(batch)
            self._file.flush()

    def _end(self) -> bool:
        """Close the stream's file, once; False when it was closed already."""
        if self._closed:
            return False
        self._closed = True
        self._writer.close()
        self._file.close()
        return True

    def abandon(self) -> None:
        """Drop what this sink wrote (an earlier run's ``.parquet`` stays as it was)."""
        if self._end():
            self.partial.unlink(missing_ok=True)

    def close(self) -> None:
        """Finish the stream and publish it as Parquet atomically (idempotent)."""
        if not self._end():
            return
        got = stream_batches(self.partial)
        write_parquet(self.final, self.schema, got[1] if got else ())
        self.partial.unlink()


class _Buffer:
    """Per-frame records kept as they come and expanded into columns only when a batch is
    flushed (every ``flush_every`` frames): one vectorised pass instead of many small ones.

    Args:
        sink: where batches go.
        flush_every: frames per batch.
        expand: ``records -> columns`` (dict of arrays in the sink's schema order).
    """

    def __init__(self, sink: TableSink, flush_every: int, expand) -> None:
        self.sink, self.flush_every, self.expand = sink, flush_every, expand
        self.parts: list[tuple] = []

    def add(self, record: tuple) -> None:
        self.parts.append(record)
        if len(self.parts) >= self.flush_every:
            self.flush()

    def flush(self) -> None:
        if not self.parts:
            return
        parts, self.parts = self.parts, []
        self.sink.write(self.expand(parts))

    def close(self) -> None:
        self.flush()
        self.sink.close()

    def abandon(self) -> None:
        self.parts = []
        self.sink.abandon()


class _Writer:
    """A table written in batches through its :class:`_Buffer` (``self._buf``)."""

    _buf: _Buffer

    def flush(self) -> None:
        """Hand the buffered rows to the stream on disk."""
        self._buf.flush()

    def close(self) -> None:
        """Flush and publish the table (an atomic rename)."""
        self._buf.close()

    def abandon(self) -> None:
        """Drop the stream: the table is not published."""
        self._buf.abandon()


TRACE_FLOATS = TRACE_SCHEMA.names[2:-1]  # x .. H2, in schema order


class TraceWriter(_Writer):
    """``trace.parquet``: one row per learning particle per recorded step (model units)."""

    def __init__(self, directory: Path, flush_every: int, every: int, resume_step=None) -> None:
        keep = None if resume_step is None else (lambda t: pc.less(t["step"], resume_step))
        self.every = every
        sink = TableSink(directory, "trace", TRACE_SCHEMA, keep)
        self._buf = _Buffer(sink, flush_every, self._columns)
        #: called as ``observe(step, ids, v, loss)`` with every row kept (or None)
        self.observe = None

    def write(self, step: int, ids, r, v, heading, dest, inputs, loss, arrived) -> None:
        """Arrays ``[n, 2]`` (r, v, heading, dest), ``[n, 4]`` (inputs, loss), ``[n]``."""
        if step % self.every:
            return
        if self.observe is not None:
            self.observe(step, ids, v, loss)
        values = np.concatenate((r, v, heading, dest, inputs, loss), axis=1)  # [n, 16]
        self._buf.add((step, np.asarray(ids, dtype=object), values, np.asarray(arrived, bool)))

    @staticmethod
    def _columns(parts: list[tuple]) -> dict:
        values = np.concatenate([p[2] for p in parts])
        cols = {
            "step": np.repeat([p[0] for p in parts], [len(p[1]) for p in parts]),
            "id": np.concatenate([p[1] for p in parts]),
        }
        cols.update({name: values[:, k] for k, name in enumerate(TRACE_FLOATS)})
        cols["arrived"] = np.concatenate([p[3] for p in parts])
        return cols


class LossWriter(_Writer):
    """``loss.parquet``: the mean loss (H, phi0, phi1, phi2) over the learning particles,
    one row per step whatever ``--trace-every`` says (the history a checkpoint no longer
    holds; :func:`bridge.analysis.runs.read_run` reads it).

    Args:
        directory: output folder.
        flush_every: rows buffered before a batch is flushed.
        resume_step: on resume, the rows of steps before it are kept.
    """

    def __init__(self, directory: Path, flush_every: int, resume_step=None) -> None:
        keep = None if resume_step is None else (lambda t: pc.less(t["step"], resume_step))
        sink = TableSink(directory, "loss", LOSS_SCHEMA, keep)
        self._buf = _Buffer(sink, flush_every, self._columns)

    def write(self, step: int, row) -> None:
        """``row``: (H, phi0, phi1, phi2) of ``step``."""
        self._buf.add((step, row))

    @staticmethod
    def _columns(parts: list[tuple]) -> dict:
        values = np.asarray([p[1] for p in parts], dtype=np.float64).reshape(-1, 4)
        cols = {"step": np.array([p[0] for p in parts], dtype=np.int64)}
        cols.update({name: values[:, k] for k, name in enumerate(LOSS_SCHEMA.names[1:])})
        return cols


class FcdWriter(_Writer):
    """``fcd.parquet`` in SUMO's tabular FCD layout: front-bumper position, navigational
    degrees. Units are those of the backend (model units for the kinematic world)."""

    def __init__(self, directory: Path, flush_every: int, every: int, resume_time=None) -> None:
        self.every = every
        keep = None
        if resume_time is not None:

            def keep(t):
                return pc.less(t["timestep_time"], resume_time)

        sink = TableSink(directory, "fcd", FCD_SCHEMA, keep)
        self._buf = _Buffer(sink, flush_every, self._columns)

    def wants(self, frame: int) -> bool:
        """Whether ``frame`` is recorded (``--trace-every``)."""
        return frame % self.every == 0

    def write(self, frame: int, time: float, ids, r, heading, speed, lengths, types) -> None:
        """Centres ``r [p, 2]``, headings ``[p, 2]``, speeds ``[p]``, lengths ``[p]``."""
        if not self.wants(frame):
            return
        f64 = np.float64
        self._buf.add(
            (
                time,
                np.asarray(ids, dtype=object),
                np.asarray(r, f64),
                np.asarray(heading, f64),
                np.asarray(speed, f64),
                np.asarray(lengths, f64),
                np.asarray(types, dtype=object),
            )
        )

    @staticmethod
    def _columns(parts: list[tuple]) -> dict:
        r, heading, speed, lengths = (np.concatenate([p[k] for p in parts]) for k in (2, 3, 4, 5))
        front = centre_to_front(r, heading, lengths)
        return {
            "timestep_time": np.repeat([p[0] for p in parts], [len(p[1]) for p in parts]).astype(
                np.float64
            ),
            "vehicle_id": np.concatenate([p[1] for p in parts]),
            "vehicle_x": front[:, 0],
            "vehicle_y": front[:, 1],
            "vehicle_angle": heading_to_angle(heading),
            "vehicle_speed": speed,
            "vehicle_type": np.concatenate([p[6] for p in parts]),
        }


class SumoFcdWriter(_Writer):
    """A SUMO run's ``fcd.parquet`` (:data:`SUMO_FCD_SCHEMA`), written by the bridge from
    what it read of SUMO: each frame's values in SUMO's frame as read (front-bumper centre
    m, navigational degrees, m/s, the vType id).

    Args:
        directory: output folder.
        flush_every: frames buffered before a batch is flushed.
        resume_time: on resume, the rows before this time (s) are kept.
    """

    def __init__(self, directory: Path, flush_every: int, resume_time=None) -> None:
        keep = None
        if resume_time is not None:

            def keep(t):
                return pc.less(t["timestep_time"], resume_time - 1e-9)

        sink = TableSink(directory, "fcd", SUMO_FCD_SCHEMA, keep)
        self._buf = _Buffer(sink, flush_every, self._columns)

    def write(self, time: float, ids: list, front, angle, speed, types: list) -> None:
        """One frame: ``ids [p]``, ``front [p, 2]`` m, ``angle [p]`` deg, ``speed [p]``
        m/s, ``types [p]`` at SUMO's ``time`` (s)."""
        self._buf.add((time, ids, front, angle, speed, types))

    @staticmethod
    def _columns(parts: list[tuple]) -> dict:
        front = np.concatenate([p[2] for p in parts]).reshape(-1, 2)
        return {
            "timestep_time": np.repeat([p[0] for p in parts], [len(p[1]) for p in parts]),
            "vehicle_id": [i for p in parts for i in p[1]],
            "vehicle_x": front[:, 0],
            "vehicle_y": front[:, 1],
            "vehicle_angle": np.concatenate([p[3] for p in parts]),
            "vehicle_type": [t for p in parts for t in p[5]],
            "vehicle_speed": np.concatenate([p[4] for p in parts]),
        }


#: the kinds of learner loss a host reports (:mod:`bridge.sumo.losses`) -> what the
#: printed summary calls the learners of each
LOSS_KINDS = {
    "collision": "SUMO teleported or removed after a collision",
    "teleport": "SUMO teleported (waited longer than --time-to-teleport)",
    "removed": "SUMO removed",
    "vanished": "that vanished from SUMO (not restored)",
    "refused": "SUMO never inserted (not restored)",
}


def loss_summary(events: list[dict]) -> dict:
    """``lost_learners`` (distinct learners with an event), ``restored_learners`` (those of
    them back in the host after their latest event) and the events, for ``summary.json``."""
    latest = {e["id"]: e for e in events}
    return {
        "lost_learners": len(latest),
        "restored_learners": sum(bool(e["restored"]) for e in latest.values()),
        "learner_losses": list(events),
    }


def loss_lines(events, shown: int = 3) -> list[tuple[str, str]]:
    """One ``(label, text)`` row per kind of event for the printed summary: how many
    events and learners, how many of those are back, and the first ``shown`` learners'
    first event (id, step, reason)."""
    rows = []
    for kind, label in LOSS_KINDS.items():
        these = [e for e in events if e["kind"] == kind]
        if not these:
            continue
        first, latest = {}, {}
        for e in these:
            first.setdefault(e["id"], e)
            latest[e["id"]] = e
        back = sum(bool(e["restored"]) for e in latest.values())
        listed = "; ".join(
            f"{e['id']} at step {e.get('step', '?')}: {e['reason']}"
            for e in list(first.values())[:shown]
        )
        more = f"; ... ({len(first)} learners)" if len(first) > shown else ""
        n = len(first)
        rows.append(
            (
                f"learners {label}",
                f"{n} ({len(these)} times, {back} back): {listed}{more}",
            )
        )
    return rows


def save_checkpoint(path: Path, arrays: dict, meta: dict) -> None:
    """``checkpoint-<step>.npz``: arrays plus a JSON ``meta`` entry, written atomically."""
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, meta=np.array(json.dumps(_clean(meta))), **arrays)
    os.replace(tmp, path)


def load_checkpoint(path: Path) -> tuple[dict, dict]:
    """Inverse of :func:`save_checkpoint`: ``(arrays, meta)``; raises OSError/ValueError."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != "meta"}
        meta = json.loads(str(z["meta"]))
    return arrays, meta
