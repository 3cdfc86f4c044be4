"""Named variants of the learned model: documented, validated sets of model options.

``--variant NAME`` (and ``compare --policies NAME``) applies one of them on top of the
defaults; giving a flag that the variant also sets, with another value, is an error. Each
variant is a plain set of :class:`~bridge.core.config.ModelConfig` fields, so a run's summary
holds its full resolved configuration as for any other run.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from bridge.core.config import ModelConfig
from bridge.core.errors import ConfigError


@dataclass(frozen=True)
class Variant:
    """A named set of model options.

    Attributes:
        name: what ``--variant`` takes.
        description: one line for ``--help``.
        options: ``((ModelConfig field, value), ...)``.
    """

    name: str
    description: str
    options: tuple[tuple[str, object], ...]

    def __post_init__(self) -> None:
        names = {f.name for f in dataclasses.fields(ModelConfig)}
        for key, _ in self.options:
            if key not in names:
                raise ConfigError(f"variant {self.name}: {key!r} is not a model option")
        ModelConfig(**dict(self.options))  # every value valid

    def apply(self, model: ModelConfig, explicit: dict | None = None) -> ModelConfig:
        """``model`` with the variant's options; ``explicit`` (option -> value the user
        gave) must not contradict them."""
        for key, value in self.options:
            if explicit and key in explicit and explicit[key] != value:
                raise ConfigError(
                    f"{key} = {explicit[key]!r} contradicts --variant "
                    f"{self.name} ({key} = {value!r})"
                )
        return dataclasses.replace(model, **dict(self.options))

    def text(self) -> str:
        opts = " ".join(
            f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in self.options
        )
        return f"{self.name} ({opts}): {self.description}"


VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        Variant(
            "stabilised",
            "the pinned stabilisers (bridge/model/MODEL.md): log1p inputs, gradient clip 1, "
            "lambda1 = lambda2 = 3e7",
            (("inputs", "log1p"), ("grad_clip", 1.0), ("lambda1", 3e7), ("lambda2", 3e7)),
        ),
        # the pick of bridge.experiments.lasting's screen, by the rule fixed there
        # (RULE): the stabilisers with no hidden state carried from step to step
        Variant(
            "lasting",
            "stabilised with recurrence settle-3 (h = 0 each step, all 754 parameters "
            "train): stays finite for 10^7 steps on the paper's world, seeds 0-2 "
            "(bridge.experiments.lasting)",
            (
                ("inputs", "log1p"),
                ("grad_clip", 1.0),
                ("lambda1", 3e7),
                ("lambda2", 3e7),
                ("recurrence", "settle-3"),
            ),
        ),
        # the pick of bridge.experiments.study_walls (round 2 of the study), by the rule
        # fixed there (RULE) over both of its stages: lasting/wall-1/8
        Variant(
            "walled",
            "lasting with a wall kind of its own: lambda 1/8 of the car's (3.75e6), "
            "extent 70 (half the car's width); the pick of the study's round 2 over every "
            "benchmark world (bridge.experiments.study_walls)",
            (
                ("inputs", "log1p"),
                ("grad_clip", 1.0),
                ("lambda1", 3e7),
                ("lambda2", 3e7),
                ("recurrence", "settle-3"),
                ("wall_lambda1", 3e7 / 8),
                ("wall_lambda2", 3e7 / 8),
                ("wall_extent", 70.0),
            ),
        ),
        # the pick of bridge.experiments.study_walls_4 (round 4 of the study), by the rule
        # fixed there (RULE): extent-70/lambda-x2/3 with the walled worlds' hold
        Variant(
            "routed",
            "walled with the car's extent 70 and 2/3 of its lambda (2e7; the wall kind's "
            "2.5e6); the pick of the study's round 4 over the walled worlds, which route "
            "with a hold of one car length (bridge.experiments.study_walls_4)",
            (
                ("inputs", "log1p"),
                ("grad_clip", 1.0),
                ("lambda1", 2e7),
                ("lambda2", 2e7),
                ("recurrence", "settle-3"),
                ("wall_lambda1", 2.5e6),
                ("wall_lambda2", 2.5e6),
                ("wall_extent", 70.0),
                ("extent", 70.0),
            ),
        ),
        # point 15 of scenarios/sweeps/study-safe-2.toml, by the rule fixed there
        # (bridge.experiments.study.select over both stages), its values as the search drew them
        Variant(
            "safe",
            "the study's pick: the fewest collisions after spawn of "
            "140 searched settings; not collision-free, fewer arrivals than ORCA",
            (
                ("speed_floor", 0.09659556110305732),
                ("extent", 214.54722575522936),
                ("lambda1", 71877202.75699088),
                ("lambda2", 3233447.022971614),
                ("eta", 0.05095195655954806),
                ("inputs", "log1p"),
                ("grad_clip", 1.136287979283468),
                ("grad_steps", 2),
            ),
        ),
    )
}


def get_variant(name: str) -> Variant:
    """The variant ``name``; ConfigError listing the known ones otherwise."""
    try:
        return VARIANTS[name]
    except KeyError:
        raise ConfigError(f"unknown variant {name!r} (known: {', '.join(VARIANTS)})") from None


def help_text() -> str:
    return "; ".join(v.text() for v in VARIANTS.values())
