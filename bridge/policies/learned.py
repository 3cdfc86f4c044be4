"""The ``learned`` policy: the paper's model (MODEL.md), one network per car."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bridge.core.area import Area
from bridge.core.config import RunConfig
from bridge.model import burst, kernels, learner
from bridge.model.equations import uses_kinds
from bridge.model.neighbours import NeighbourList
from bridge.policies.base import PolicyInput, PolicyOutput


@dataclass
class LearnedPolicy:
    """The paper's model: invariants, loss, one gradient step, second pass, trapezoid."""

    config: RunConfig
    name: str = "learned"
    checked: tuple[str, ...] = ("loss", "W", "b", "h", "v_next", "r_next")
    neighbours: Any = field(default=None, repr=False)
    #: what proves ``checked`` finite in one cheap pass: the compiled kernel's grad_norm
    #: certifies W (most of the state, too large to read again every step)
    quick_checked: tuple[str, ...] | None = None
    #: the compiled kernel (learner.step_arrays' numba branch), called directly on the
    #: arrays, without a StepInput and a StepOutput between
    compiled: bool = field(default=False, init=False, repr=False)
    #: ``[w, 4]`` the world's wall segments (MODEL.md section 15), or None: no walls
    walls: np.ndarray | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        m = self.config.model
        self.compiled = m.resolved_kernel == "numba"
        if self.compiled:
            self.quick_checked = ("loss", "grad_norm", "b", "h", "v_next", "r_next")
        else:
            learner.check_device(m.device)
        if m.cutoff is not None:
            self.neighbours = NeighbourList(m.cutoff, m.skin, m.eps, m.v_max)
        if self.config.world.walled:
            self.walls = np.ascontiguousarray(Area.of(self.config.world).segments)

    @classmethod
    def from_config(cls, name: str, config: RunConfig, params: dict) -> LearnedPolicy:
        return cls(config)

    @property
    def bursts(self) -> bool:
        """Whether :meth:`burst` serves: the compiled float64 step of one gradient step,
        the paper's one kind, no walls, no cut-off."""
        m = self.config.model
        return (
            self.compiled
            and m.cutoff is None
            and m.dtype == "float64"
            and m.grad_steps == 1
            and not uses_kinds(m, self.walls)
        )

    def burst(self, net, spare, lrn, books, carry, drift, steps: int, outs=None):
        """The array entry point the loop prefers where nothing but its learners and bodies
        at constant velocity move (:mod:`bridge.sim.lane`): :func:`bridge.model.burst.advance`
        of this model."""
        m = self.config.model
        return burst.advance(net, spare, lrn, m, books, carry, drift, steps, outs)

    def step(self, inp: PolicyInput) -> PolicyOutput:
        m = self.config.model
        sensed_r, sensed_v = inp.others_r.reshape(-1, 2), inp.others_v.reshape(-1, 2)
        key = None
        if self.neighbours is not None:
            key = np.concatenate((inp.ids, inp.others_ids))
        if self.compiled:
            out = kernels.step_outputs(
                inp.W,
                inp.b,
                inp.h,
                inp.r,
                inp.v,
                inp.heading,
                inp.dest,
                sensed_r,
                sensed_v,
                m,
                self.neighbours,
                key,
                inp.buffers,
                inp.others_kind,
                self.walls,
            )
        else:
            s = learner.StepInput(
                W=inp.W,
                b=inp.b,
                h=inp.h,
                r=inp.r,
                v=inp.v,
                heading=inp.heading,
                dest=inp.dest,
                sensed_r=sensed_r,
                sensed_v=sensed_v,
                sensed_kind=inp.others_kind,
                walls=self.walls,
            )
            out = learner.step_arrays(s, m, self.neighbours, key, inp.buffers)
        return PolicyOutput(
            out.r_next,
            out.v_next,
            out.heading_next,
            out.inputs,
            out.loss,
            out.W,
            out.b,
            out.h,
            out.grad_norm,
        )
