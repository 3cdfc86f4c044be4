"""The one ``KEY=VALUE`` grammar: ``--set`` on every command, a scenario's ``bridge.*``
params, a sweep spec's keys.

A key is one of :data:`KEYS` or a policy parameter (``orca.time_horizon``, ...); an
optional ``bridge.`` prefix is dropped, so a vType param's key and a ``--set`` key read
alike. :func:`parse_sets` splits and checks the items, :func:`convert` types one value,
naming its origin in any error. An option counts as *given* when it was written (a flag
on the command line, a ``--set`` item, a vType param), whatever its value: a variant
(:mod:`bridge.core.variants`) then refuses a given option that contradicts it.
"""

from __future__ import annotations

import dataclasses
import math

from bridge.core.config import ModelConfig
from bridge.core.errors import ConfigError, checked
from bridge.policies.registry import PARAMS, check_params

PREFIX = "bridge."


def _optional_float(text: str) -> float | None:
    return None if text.strip().lower() in ("none", "off", "") else float(text)


def _reach(text: str) -> float | str:
    """``sense``: metres, or ``all`` (every body)."""
    return "all" if text.strip().lower() == "all" else float(text)


def _switch(text: str) -> bool:
    """``walls``, ``buildings``: on or off."""
    t = text.strip().lower()
    if t not in ("on", "off", "true", "false", "1", "0"):
        raise ValueError(text)
    return t in ("on", "true", "1")


def _parser_of(annotation: str):
    if "None" in annotation:
        return _optional_float
    return {"float": float, "int": int, "str": str}[annotation.split()[0]]


#: every key the grammar knows: ``(section, parser)``. ``model`` keys are ModelConfig's
#: fields (so a new model option needs no change here), ``world`` keys go to WorldConfig,
#: ``output`` keys to OutputConfig (``on_diverge``, read by the commands from ``--set``),
#: ``policy`` and ``variant`` name a policy and a variant; ``backend`` and ``scenario`` keys
#: mean something only for a scenario. v_max is fixed at 1 by the unit convention, so it is
#: not a key.
KEYS: dict[str, tuple[str, object]] = {
    **{
        f.name: ("model", _parser_of(str(f.type)))
        for f in dataclasses.fields(ModelConfig)
        if f.name != "v_max"
    },
    "arrival_radius": ("world", float),
    "spawn_clearance": ("world", float),
    "walls": ("world", _switch),
    "route_hold": ("world", float),
    "stay": ("backend", float),
    "sense": ("backend", _reach),
    "preset": ("scenario", str),
    "buildings": ("scenario", _switch),
    "lambda_units": ("scenario", str),
    "substeps": ("scenario", str),
    "trace_substeps": ("scenario", str),
    "policy": ("policy", str),
    "variant": ("variant", str),
    "on_diverge": ("output", str),
}
#: the sections that mean something without a scenario (``bridge kinematic --set``)
STANDALONE = ("model", "world", "policy", "variant", "param", "output")


def section(key: str) -> str:
    """The section of a known key: one of :data:`KEYS`' sections, or ``param`` (a policy
    parameter)."""
    return KEYS[key][0] if key in KEYS else "param"


def is_key(key: str) -> bool:
    """A key of the grammar: one of :data:`KEYS` or a policy parameter."""
    return key in KEYS or key in PARAMS


def known() -> str:
    """The known keys, for an error message."""
    return f"{', '.join(sorted(KEYS))}, and the policy parameters of bridge kinematic --help"


def parse_sets(items, sections=None, origin: str = "--set") -> list[tuple[str, str, str]]:
    """``KEY=VALUE`` items -> ``[(key, value text, origin)]`` in their order.

    Args:
        items: the ``KEY=VALUE`` strings.
        sections: the sections this command accepts (None: all).
        origin: what the items are called in an error.

    Raises:
        ConfigError: an item without ``=``, an unknown key (a dotted one as an unknown
            policy parameter), a key of another section.
    """
    out = []
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip().removeprefix(PREFIX)
        if not sep or not key:
            raise ConfigError(f"{origin} {item!r}: expected key=value")
        if "." in key and not is_key(key):  # a policy parameter, misspelt: say which are
            check_params([(key, value)], origin)
        if not is_key(key):
            raise ConfigError(f"{origin}: unknown key {key!r} (known: {known()})")
        if sections is not None and section(key) not in sections:
            raise ConfigError(f"{origin} {key}: only a scenario's run takes it")
        out.append((key, value.strip(), f"{origin} {key}"))
    return out


def convert(key: str, text: str, origin: str):
    """One value typed by its key's parser (a policy parameter by its :class:`Param`)."""
    if key not in KEYS:
        return PARAMS[key].parse(text, origin)
    try:
        value = KEYS[key][1](text)
    except ValueError:
        raise ConfigError(f"{origin}: cannot parse {text!r}") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{origin}: {text!r} is not finite")
    return value


def typed(items) -> dict[str, tuple[object, str]]:
    """``[(key, value text, origin)]`` -> ``key -> (typed value, origin)``; a later item
    of the same key wins."""
    return {key: (convert(key, text, origin), origin) for key, text, origin in items}


def checked_section(chosen: dict, name: str, make) -> dict:
    """The values of section ``name`` among ``chosen`` (``key -> (value, origin)``), each
    checked alone by ``make(key, value)`` first, so that an error names its origin.

    Args:
        make: builds the config that validates one value, e.g.
            ``lambda k, v: ModelConfig(**{k: v})``.
    """
    values = {}
    for key, (value, origin) in chosen.items():
        if section(key) == name:
            checked(lambda k=key, v=value: make(k, v), origin)
            values[key] = value
    return values
