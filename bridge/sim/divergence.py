"""What a run does when a particle's network overflows: stop, or restore and go on.

The loop proves each step's checked fields finite in one compiled pass
(:func:`proven_finite`). Where that fails, :class:`Divergence` finds each particle whose
checked fields are not all finite (:func:`bad_rows`) and, by the run's ``on_diverge``:

- ``stop`` (the default): raises :class:`~bridge.core.errors.ModelDiverged` naming the
  step, the first such particle and its first non-finite field;
- ``restore``: gives each such particle its initial network back (the W, b it was
  admitted with, h = 0; :class:`~bridge.model.population.Origins`) and keeps its state of
  the step's start: r, v and heading at t+eps are those at t (it skips this one move), its
  loss row is NaN and left out of the step's mean loss. Nothing non-finite reaches the
  backend. Each restore is an event ``{id, step, field, count}`` (count: that particle's
  restores so far), said once on stderr and listed in ``summary.json`` (``restores``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from bridge.core import errors
from bridge.core import jit as aot
from bridge.core.errors import ConfigError, ModelDiverged
from bridge.model.kernels import all_finite
from bridge.model.population import Origins
from bridge.policies.base import PolicyInput, PolicyOutput

CHECKED = ("loss", "W", "b", "h", "v_next", "r_next")  # what the learned model keeps finite
MODES = ("stop", "restore")
#: restore events said on stderr; later ones are in summary.json only (one line says so)
SHOWN = 50


def all_finite_fields(out: PolicyOutput, names: tuple[str, ...]) -> bool:
    """Whether the six fields ``names`` of ``out`` (``CHECKED``'s ranks; W ``[n, 26, 28]``
    or grad_norm ``[n]`` second, as a flat view) are finite, in one compiled call."""
    fields = [getattr(out, q) for q in names]
    fields[1] = fields[1].reshape(-1)
    return aot.pick("all_finite", all_finite, fields, (2, 1, 2, 2, 2, 2))(*fields)


def proven_finite(out: PolicyOutput, pol) -> bool:
    """Whether one compiled pass proves ``pol.checked`` finite.

    One pass over ``pol.quick_checked`` (or ``checked``). A quick field such as grad_norm
    may fail where every checked one is finite: a particle whose state grows towards
    divergence makes its gradient norm NaN (0 x inf) for thousands of steps while its W
    stays as it was. Then one compiled pass over ``checked`` decides; only if that fails
    too must the fields be searched (numpy, ~8x the cost of the compiled pass at N = 50).
    """
    checked = pol.checked
    quick = getattr(pol, "quick_checked", None) or checked
    if len(quick) == len(CHECKED) and all_finite_fields(out, quick):
        return True
    return quick is not checked and len(checked) == len(CHECKED) and all_finite_fields(out, checked)


def bad_rows(out: PolicyOutput, checked) -> dict[int, str]:
    """Row -> the first field of ``checked`` (in its order) not finite in that row."""
    found: dict[int, str] = {}
    for what in checked:
        a = getattr(out, what)
        for j in np.flatnonzero(~np.isfinite(a.reshape(a.shape[0], -1)).all(1)).tolist():
            found.setdefault(j, what)
    return dict(sorted(found.items()))


class Divergence:
    """A run's handling of non-finite particles (see the module docstring).

    Args:
        mode: ``stop`` or ``restore``.
        state: what :meth:`state` returned (a resume), or None.
        resuming: a resume (``restore`` then needs the checkpoint's origins).
        warn: where a restore is said (default: a ``bridge: warning:`` line on stderr).
    """

    def __init__(
        self, mode: str = "stop", state: dict | None = None, warn=None, resuming: bool = False
    ) -> None:
        self.mode = mode
        if resuming and mode == "restore" and not (state or {}).get("origins"):
            raise ConfigError(
                "this checkpoint keeps no initial networks (its run had on_diverge = stop): "
                "resume it with --on-diverge stop, or rerun from the start with restore"
            )
        state = state or {}
        self.origins = Origins(state.get("origins")) if mode == "restore" else None
        self.events: list[dict] = [dict(e) for e in state.get("events", [])]
        self._warn = warn or errors.warn

    @property
    def restoring(self) -> bool:
        return self.origins is not None

    def resolve(
        self, step: int, out: PolicyOutput, ids, checked, inp: PolicyInput | None, own=()
    ) -> tuple[PolicyOutput, np.ndarray]:
        """``out`` with every non-finite particle restored, and the rows restored.

        Args:
            step: the step's index; ids: ``[n]`` the rows' particles.
            inp: the step's input (its r, v, heading at t).
            own: arrays of ``out`` that may be written in place (the coupling's buffers);
                any other field that changes is copied first.

        Raises:
            ModelDiverged: in ``stop`` mode, or without ``inp``, for the first bad row.
        """
        bad = bad_rows(out, checked)
        if not bad:
            return out, np.zeros(0, np.int64)
        if not self.restoring or inp is None:
            j, what = next(iter(bad.items()))
            raise ModelDiverged(step, str(ids[j]), what)
        rows = np.fromiter(bad, np.int64, len(bad))
        fixed = {}
        for name in ("W", "b", "h", "r_next", "v_next", "heading_next", "loss", "grad_norm"):
            a = getattr(out, name)
            if a is not None:
                fixed[name] = a if any(a is o for o in own) else np.array(a)
        for j, what in bad.items():
            pid = str(ids[j])
            W0, b0 = self.origins.initial(pid)
            fixed["W"][j], fixed["b"][j], fixed["h"][j] = W0, b0, 0.0
            count = 1 + sum(e["id"] == pid for e in self.events)
            self.events.append({"id": pid, "step": step, "field": what, "count": count})
            self._say(self.events[-1])
        fixed["r_next"][rows], fixed["v_next"][rows] = inp.r[rows], inp.v[rows]
        fixed["heading_next"][rows], fixed["loss"][rows] = inp.heading[rows], np.nan
        if "grad_norm" in fixed:
            fixed["grad_norm"][rows] = 0.0
        return dataclasses.replace(out, **fixed), rows

    def _say(self, e: dict) -> None:
        k = len(self.events)
        if k <= SHOWN:
            self._warn(
                f"step {e['step']}: {e['field']} of particle {e['id']} is not finite; its "
                f"network is restored to its initial parameters (restore {e['count']} of it)"
            )
        if k == SHOWN:
            self._warn(f"more than {SHOWN} restores: the rest are listed in summary.json only")

    def summary(self) -> dict:
        """``summary.json``'s part: nothing in ``stop`` mode without earlier restores
        (today's summary); a stop-mode resume of a restoring run still lists them."""
        if not self.restoring and not self.events:
            return {}
        return {"on_diverge": self.mode, "restores": list(self.events)}

    def state(self) -> dict | None:
        """A checkpoint's part (None where there is nothing to keep: ``stop`` mode
        without earlier restores)."""
        if not self.restoring and not self.events:
            return None
        origins = self.origins.state() if self.origins is not None else None
        return {"origins": origins, "events": list(self.events)}


def restores_warning(summary: dict) -> str:
    """The one-line note of a run that restored networks ("" if none)."""
    events = summary.get("restores") or ()
    if not events:
        return ""
    n = len({e["id"] for e in events})
    return (
        f"{len(events)} network restore{'s' * (len(events) != 1)} to initial parameters "
        f"({n} particle{'s' * (n != 1)}); see restores in summary.json"
    )
