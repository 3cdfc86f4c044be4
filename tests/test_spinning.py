"""Saturated learners said as the run goes (bridge.sim.spinning): once each, at the first
trace row that shows one, kept through a checkpoint."""

from __future__ import annotations

import json
import math

import numpy as np

from bridge.cli import main
from bridge.sim.spinning import Spinning

TOP = 1.0 / (1.0 + math.exp(-math.sqrt(2.0)))  # sigma(sqrt 2): the top speed at v_max 1


def test_each_saturated_learner_is_said_once_and_baselines_never():
    said = []
    sp = Spinning(1.0, warn=said.append)
    ids = np.array(["a", "b", "c"])
    v = np.array([[TOP, 0.0], [0.3, 0.4], [0.0, TOP]])
    loss = np.array([[1.0] * 4, [1.0] * 4, [math.nan] * 4])  # c: a baseline (no loss)
    sp.see(4, ids, v, loss)
    sp.see(6, ids, v, loss)
    v2 = np.array([[TOP, 0.0], [0.0, -TOP], [0.0, TOP]])
    sp.see(8, ids, v2, loss)
    assert sp.events == [{"id": "a", "step": 4}, {"id": "b", "step": 8}]
    assert len(said) == 2 and said[0].startswith("step 4: learner a's network outputs")
    again = Spinning(1.0, sp.events, warn=said.append)  # a resumed run: none said again
    again.see(10, ids, v2, loss)
    assert again.events == sp.events and len(said) == 2


def _run(args, out):
    return main(
        ["kinematic", "--n", "4", "--size", "3000", "--seed", "2", *args, "--out", str(out)]
    )


def test_a_run_says_its_spinning_learner_at_its_first_trace_row_and_keeps_it(
    tmp_path, monkeypatch, capsys
):
    """Output biases of 1e3 for learner "1" (saturated from its first move): with a trace
    row every 3 steps it is said at step 3, once, and a resumed run keeps the entry and
    says nothing again."""
    from bridge.sim.coupling import Coupling

    original = Coupling.__init__

    def planted(self, *a, **k):
        original(self, *a, **k)
        if k.get("state") is None:  # the fresh run only; the resume brings its own W, b
            self.population.b[self.population.slots_of(["1"])[0], 24:] = 1e3

    monkeypatch.setattr(Coupling, "__init__", planted)
    out = tmp_path / "r"
    flags = ["--trace-every", "3", "--checkpoint-every", "6", "--quiet"]
    assert _run(["--steps", "6", *flags], out) == 0
    err = capsys.readouterr().err
    assert err.count("network outputs are saturated") == 1 and "step 3: learner 1's" in err
    s = json.loads((out / "summary.json").read_text())
    assert s["saturations"] == [{"id": "1", "step": 3}] and s["saturated_at_end"] == ["1"]
    resume = ["kinematic", "--resume", str(out / "checkpoint-6.npz"), "--steps", "12"]
    assert main([*resume, "--quiet"]) == 0
    assert "saturated" not in capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text())
    assert s["saturations"] == [{"id": "1", "step": 3}] and s["steps_done"] == 12
