"""The documentation names only what exists.

README.md, scenarios/README.md, bridge/model/MODEL.md and the ``--help`` text of every
subcommand (``python -m bridge <cmd> --help``, the subcommands read from
``python -m bridge --help``) are scanned for repository paths and for code references, and
each one found must exist. The recognition rules, all of them:

Paths
    P1  a token that starts with ``bridge/``, ``scenarios/``, ``nets/`` or ``tests/`` (not
        inside a URL or another path), or ``.ci/run``: a file or folder of the repository;
        with ``*`` a glob that must match one. A trailing ``. , ; :`` is punctuation.
    P2  the bare names ``MODEL.md`` and ``SUMO.md``: they mean bridge/model/MODEL.md and
        bridge/sumo/SUMO.md, which must exist.
    P3  (Markdown only) the target of a link or image ``[..](target)``, relative to the
        document; URLs and ``#anchors`` aside.
    Not paths: a token with a placeholder part (a file or folder named X, NAME, FILE, CFG,
    SPEC, KEY or DIR, or followed by ``<`` or ``{``); anything under ``runs/`` or ``out/``
    (run folders, example outputs); URLs.

Code
    C1  a dotted name ``bridge.a.b...``: the longest prefix that is a module imports and the
        rest resolves by getattr (a dataclass field counts), or the name is a SUMO
        parameter key ``bridge.KEY`` (a ``--set`` key, a per-vehicle key, the driving
        polygon's type ``driving``, a policy parameter such as ``bridge.orca.radius``,
        the placeholder ``KEY``).
    C2  ``from bridge[.x] import a, b``: each of a, b resolves as C1 (``bridge[.x].a``).
    C3  (MODEL.md only) an inline-code token ``module.name[.attr]`` whose ``module`` is the
        short name of a module of the package (``kernels``, ``invariants``, ``config``,
        ...) and whose ``name`` is not a file extension: ``name`` resolves in that module.
        A short name that two modules share (``backend``) must be written in full (C1).
"""

from __future__ import annotations

import dataclasses
import functools
import glob
import importlib
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ("README.md", "scenarios/README.md", "bridge/model/MODEL.md")
#: P2: what a bare name means
BARE = {"MODEL.md": "bridge/model/MODEL.md", "SUMO.md": "bridge/sumo/SUMO.md"}
#: placeholder file or folder names (their stem, before the first dot)
PLACEHOLDERS = {"X", "NAME", "FILE", "CFG", "SPEC", "KEY", "DIR"}
#: C3: ``name`` of these is a file's extension, not code (``fcd.parquet``, ``metrics.json``)
EXTENSIONS = {"py", "md", "json", "parquet", "csv", "npz", "png", "gif", "toml", "xml", "gz"}
EXTENSIONS |= {"sumocfg", "netccfg", "arrows", "txt", "html"}

_NOT_AFTER = r"(?<![\w./:-])"  # not inside a word, another path or a URL
PATH = re.compile(_NOT_AFTER + r"(?:(?:bridge|scenarios|nets|tests)/[\w.*/-]*|\.ci/run\b)")
BARE_NAME = re.compile(_NOT_AFTER + r"(MODEL\.md|SUMO\.md)\b")
LINK = re.compile(r"\]\(([^)\s]+)\)")
DOTTED = re.compile(_NOT_AFTER + r"bridge(?:\.[A-Za-z_]\w*)+")
FROM_IMPORT = re.compile(r"\bfrom\s+(bridge(?:\.\w+)*)\s+import\s+\(?([\w \t,]+)")
INLINE_CODE = re.compile(r"`([^`\n]+)`")
SHORT = re.compile(r"(?<![\w./])([a-z_]\w*)((?:\.[A-Za-z_]\w*)+)")


def _line(text: str, at: int) -> int:
    return text.count("\n", 0, at) + 1


# -- paths ------------------------------------------------------------------------------


def _placeholder(token: str, text: str, end: int) -> bool:
    if end < len(text) and text[end] in "<{":
        return True
    return any(part.split(".")[0] in PLACEHOLDERS for part in token.split("/"))


def _exists(rel: str, base: Path = ROOT) -> bool:
    if "*" in rel:
        return bool(glob.glob(str(base / rel)))
    return (base / rel).exists()


def missing_paths(text: str, doc: Path | None = None, bare: dict = BARE) -> list[tuple[int, str]]:
    """P1-P3: ``(line, token)`` of every path ``text`` names that does not exist.

    Args:
        doc: the Markdown file the text is from (P3's links are relative to it), or None
            (a help text: no links).
        bare: P2's meaning of the bare names.
    """
    bad = []
    for m in PATH.finditer(text):
        token = m.group(0).rstrip(".,;:")
        if not _placeholder(token, text, m.end()) and not _exists(token):
            bad.append((_line(text, m.start()), token))
    for m in BARE_NAME.finditer(text):
        if not (ROOT / bare[m.group(1)]).exists():
            bad.append((_line(text, m.start()), f"{m.group(1)} (= {bare[m.group(1)]})"))
    if doc is not None:
        for m in LINK.finditer(text):
            target = m.group(1).split("#")[0]
            if not target or "://" in target or target.startswith("mailto:"):
                continue
            if not _exists(target, doc.parent):
                bad.append((_line(text, m.start()), f"link {m.group(1)}"))
    return sorted(bad, key=lambda b: b[0])


# -- code -------------------------------------------------------------------------------


def resolves(dotted: str) -> bool:
    """C1's resolution: the longest importable prefix, then getattr (or a dataclass field)."""
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        name = ".".join(parts[:k])
        try:
            spec = importlib.util.find_spec(name)
        except ModuleNotFoundError:  # a parent is a module, not a package
            spec = None
        if spec is not None:
            obj = importlib.import_module(name)
            break
    else:
        return False
    for attr in parts[k:]:
        if hasattr(obj, attr):
            obj = getattr(obj, attr)
        elif dataclasses.is_dataclass(obj) and attr in {f.name for f in dataclasses.fields(obj)}:
            obj = None  # a field without a default: nothing further to resolve
        else:
            return False
    return True


#: C1's SUMO parameter keys that are not ``--set`` keys: a learner's own layout keys, the
#: driving polygon's type (``<poly type="bridge.driving">``) and the placeholder
OTHER_SUMO_KEYS = {"start", "heading", "goals", "on_arrival", "stay", "driving", "obstacle", "KEY"}


@functools.lru_cache(maxsize=1)
def sumo_keys() -> frozenset[str]:
    """C1's SUMO parameter keys ``bridge.<key>`` (without the prefix): the ``--set``
    grammar's keys, the policy parameters and :data:`OTHER_SUMO_KEYS`."""
    from bridge.policies.registry import PARAMS
    from bridge.sim.settings import KEYS

    return frozenset({*KEYS, *PARAMS, *OTHER_SUMO_KEYS})


@functools.lru_cache(maxsize=1)
def short_names() -> dict[str, list[str]]:
    """C3: the short name of every module of the package -> its dotted names."""
    out: dict[str, list[str]] = {}
    for path in sorted((ROOT / "bridge").rglob("*.py")):
        if path.stem.startswith("__"):
            continue
        dotted = ".".join(path.relative_to(ROOT).with_suffix("").parts)
        out.setdefault(path.stem, []).append(dotted)
    return out


def missing_code(text: str, short: bool = False) -> list[tuple[int, str]]:
    """C1-C3: ``(line, reference)`` of every code reference in ``text`` that does not
    resolve; C3 only with ``short`` (MODEL.md)."""
    bad = []
    for m in DOTTED.finditer(text):
        name = m.group(0)
        if not resolves(name) and name.removeprefix("bridge.") not in sumo_keys():
            bad.append((_line(text, m.start()), name))
    for m in FROM_IMPORT.finditer(text):
        for item in m.group(2).split(","):
            words = item.split()
            if words and not resolves(f"{m.group(1)}.{words[0]}"):
                bad.append((_line(text, m.start()), f"from {m.group(1)} import {words[0]}"))
    if short:
        modules = short_names()
        for span in INLINE_CODE.finditer(text):
            for m in SHORT.finditer(span.group(1)):
                head, rest = m.group(1), m.group(2)
                if head not in modules or rest.split(".")[1] in EXTENSIONS:
                    continue
                where = _line(text, span.start())
                if len(modules[head]) > 1:
                    bad.append((where, f"{head}{rest} (ambiguous: {', '.join(modules[head])})"))
                elif not resolves(modules[head][0] + rest):
                    bad.append((where, f"{head}{rest} (= {modules[head][0]}{rest})"))
    return sorted(bad, key=lambda b: b[0])


# -- the texts --------------------------------------------------------------------------


def _bridge(*args: str) -> str:
    env = {**os.environ, "COLUMNS": "10000"}  # argparse wraps at the terminal's width
    done = subprocess.run(
        [sys.executable, "-m", "bridge", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=300,
    )
    assert done.returncode == 0, f"bridge {' '.join(args)}: exit {done.returncode}\n{done.stderr}"
    return done.stdout


def subcommands(top_help: str) -> list[str]:
    """The subcommands of ``python -m bridge --help`` (its ``{a,b,...}``)."""
    m = re.search(r"\{([\w,-]+)\}", top_help)
    assert m, f"no subcommands in:\n{top_help}"
    return m.group(1).split(",")


def _report(what: str, bad: list[tuple[int, str]]) -> str:
    return f"{what} names what does not exist:\n" + "\n".join(
        f"  line {line}: {token}" for line, token in bad
    )


def _check_doc(rel: str) -> list[str]:
    path = ROOT / rel
    assert path.exists(), f"{rel} is missing"
    text = path.read_text(encoding="utf-8")
    problems = []
    if bad := missing_paths(text, path):
        problems.append(_report(f"{rel} (paths)", bad))
    if bad := missing_code(text, short=rel.endswith("MODEL.md")):
        problems.append(_report(f"{rel} (code)", bad))
    return problems


@pytest.mark.parametrize("rel", DOCS)
def test_the_documents_name_only_what_exists(rel):
    problems = _check_doc(rel)
    assert not problems, "\n".join(problems)


def test_every_help_text_names_only_what_exists():
    top = _bridge("--help")
    commands = subcommands(top)
    assert "kinematic" in commands and "run" in commands
    problems = []
    for cmd, text in [("bridge --help", top)] + [
        (f"bridge {c} --help", _bridge(c, "--help")) for c in commands
    ]:
        if bad := missing_paths(text) + missing_code(text):
            problems.append(_report(cmd, bad))
    assert not problems, "\n".join(problems)


def test_the_bare_names_mean_files_that_exist():
    """README, docstrings and help texts say MODEL.md and SUMO.md: both must be there."""
    absent = [f"{name} -> {rel}" for name, rel in BARE.items() if not (ROOT / rel).exists()]
    assert not absent, "missing: " + ", ".join(absent)


# -- the checks can fail ----------------------------------------------------------------

PLANTED = """
A stale path bridge/policy.py and `bridge/kernels.py`, a glob scenarios/sweeps/nothing-*.toml,
a bad link [fig](figures/no-such-figure.png) and the bare SUMO.md.
Fine: tests/test_docs.py, bridge/model/, .ci/run, scenarios/X.sumocfg, scenarios/NAME.sumocfg,
runs/<folder>, out/fcd.xml.gz, https://example.org/bridge/nothing.py, [up](../README.md#x).
Code: `bridge.kernels.step_serial`, bridge.core.config.NoSuchConfig, `kernels.no_such_thing`,
`backend.Backend`; fine: bridge.core.config.ModelConfig.speed_floor, bridge.start,
bridge.orca.radius, bridge.driving, bridge.KEY, `config.ModelConfig`, `fcd.parquet`.
from bridge import no_such_name, ModelConfig
"""


def test_the_checks_report_a_planted_path_and_reference(tmp_path):
    doc = tmp_path / "scenarios" / "README.md"  # P3 resolves from the document's folder
    doc.parent.mkdir()
    (tmp_path / "README.md").write_text("")
    paths = [t for _, t in missing_paths(PLANTED, doc, {**BARE, "SUMO.md": "no/SUMO.md"})]
    assert paths == [
        "bridge/policy.py",
        "bridge/kernels.py",
        "scenarios/sweeps/nothing-*.toml",
        "SUMO.md (= no/SUMO.md)",
        "link figures/no-such-figure.png",
    ]
    code = [t for _, t in missing_code(PLANTED, short=True)]
    assert code == [
        "bridge.kernels.step_serial",
        "bridge.core.config.NoSuchConfig",
        "kernels.no_such_thing (= bridge.model.kernels.no_such_thing)",
        "backend.Backend (ambiguous: bridge.sim.backend, bridge.sumo.backend)",
        "from bridge import no_such_name",
    ]
    # a planted line in a copy of the README is reported with its line number
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    before = missing_paths(readme, ROOT / "README.md")
    planted = readme + "\nSee `bridge/no_such_module.py`.\n"
    after = missing_paths(planted, ROOT / "README.md")
    assert after == before + [(planted.count("\n"), "bridge/no_such_module.py")]


def test_subcommands_are_read_from_the_top_level_usage():
    usage = "usage: bridge [-h] {kinematic,run,analyse} ...\n"
    assert subcommands(usage) == ["kinematic", "run", "analyse"]
