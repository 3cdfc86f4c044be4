"""The ``straight`` policy: heads at its destination at cruising speed, no avoidance."""

from __future__ import annotations

from dataclasses import dataclass

from bridge.core.config import RunConfig
from bridge.policies.base import PolicyInput, PolicyOutput, baseline_output, towards


@dataclass(frozen=True)
class StraightPolicy:
    """Heads at its destination at ``speed``, no avoidance (the floor every avoider must
    beat)."""

    eps: float
    speed: float
    name: str = "straight"
    checked: tuple[str, ...] = ("v_next", "r_next")

    @classmethod
    def from_config(cls, name: str, config: RunConfig, params: dict) -> StraightPolicy:
        return cls(config.model.eps, params["straight.speed"])

    def step(self, inp: PolicyInput) -> PolicyOutput:
        return baseline_output(inp, towards(inp.r, inp.dest, self.speed, self.eps), self.eps)
