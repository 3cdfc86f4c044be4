"""Learners whose network outputs saturate, seen as the run goes.

A learner whose outputs are both at their limits moves at the top speed and turns 45 or
135 degrees a step, in place (:func:`bridge.model.network.saturated`); the faithful model
overflowed in such a car in every diverged run examined (scenarios/README.md). The loop
looks at the rows the trace keeps (so the lane's bursts and single steps see the same
rows) and says each learner once, at the first such row: a ``bridge: warning:`` line and
an entry ``{id, step}`` of ``summary.json``'s ``saturations``, kept through checkpoints.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from bridge.core import errors
from bridge.model.network import saturated


class Spinning:
    """The learners seen saturated so far, each once.

    Args:
        v_max: the run's maximum speed (model units).
        events: a checkpoint's ``saturations`` (a resumed run says none of them again).
        warn: where a first sighting is said (default: a line on stderr).
    """

    def __init__(
        self, v_max: float, events=None, warn: Callable[[str], None] | None = None
    ) -> None:
        self.v_max, self.warn = v_max, warn or errors.warn
        self.events = [dict(e) for e in events or ()]
        self._seen = {e["id"] for e in self.events}

    def see(self, step: int, ids, v, loss) -> None:
        """A trace row's learners (``ids [n]``, velocities ``v [n, 2]``, losses ``[n, 4]``;
        a body without a loss, a baseline's, never counts)."""
        hit = saturated(v, self.v_max) & np.isfinite(np.asarray(loss)[:, 0])
        for vid in np.asarray(ids)[hit].astype(str):
            if vid in self._seen:
                continue
            self._seen.add(vid)
            self.events.append({"id": vid, "step": int(step)})
            self.warn(
                f"step {step}: learner {vid}'s network outputs are saturated: it moves at "
                "the top speed and turns 45 or 135 degrees a step, in place"
            )
