"""One process, many SUMO runs: however a run ends, the next one starts and runs (issue 15).

libsumo keeps the vehicles moved since the last step in a process-wide map that close()
does not empty; a run closed between its moves and its next step used to crash the next
run of the same scenario with a segmentation fault. The crash itself depends on what
the freed memory holds by then; SUMO's own warning is deterministic: a run whose vehicles
have other names prints "Vehicle 'X' was removed though being controlled by TraCI" for
each stale entry. So after every ending a run of the same world with renamed vehicles
(warnings on) and then one of the same scenario must succeed. The endings are played in
a child process, so that a crash fails this test instead of taking pytest down.
"""

import subprocess
import sys
import textwrap

from test_sumo import copy_scenario, learners_xml, small_polygon, write_routes

CHILD = textwrap.dedent(
    """
    import signal, sys
    import numpy as np
    import bridge.sumo.backend as sumo_module
    from bridge.cli import main
    from bridge.sim.coupling import Coupling
    from bridge.sumo.scenario import load_scenario, resolve
    from bridge.sumo.backend import SumoBackend

    libsumo = sumo_module.libsumo
    cfg, renamed, out = sys.argv[1], sys.argv[2], sys.argv[3]
    runs = iter(range(10**6))

    def run(*extra, scenario=cfg):
        return main(["run", scenario, "--quiet", "--out", f"{out}/{next(runs)}", *extra])

    def patched(owner, name, make):
        real = getattr(owner, name)
        setattr(owner, name, make(real))
        return lambda: setattr(owner, name, real)

    def on_call(k, action):
        # a wrapper that does `action(real, args)` on its k-th call, else calls through
        def make(real):
            calls = [0]
            def wrapper(*args, **kwargs):
                calls[0] += 1
                if calls[0] == k:
                    return action(real, *args, **kwargs)
                return real(*args, **kwargs)
            return wrapper
        return make

    def boom(real, *args, **kwargs):
        raise libsumo.TraCIException("boom")

    def sumo_error():  # after the learners were moved, before SUMO steps
        undo = patched(libsumo, "simulationStep", on_call(5, boom))
        try:
            assert run("--steps", "20") == 1
        finally:
            undo()

    def ctrl_c():  # the CLI's Ctrl-C: it stops between two steps
        def interrupt(real, *args, **kwargs):
            signal.raise_signal(signal.SIGINT)
            return real(*args, **kwargs)
        undo = patched(SumoBackend, "write", on_call(3, interrupt))
        try:
            assert run("--steps", "20") == 130
        finally:
            undo()

    def notebook_interrupt():  # Ctrl-C in a notebook: mid-step, after the moves
        def interrupt(real, *args, **kwargs):
            raise KeyboardInterrupt
        s = resolve(load_scenario(cfg), seed=0)
        backend = SumoBackend(s)
        c = Coupling(backend, s.config)
        undo = patched(backend, "advance", on_call(3, interrupt))
        try:
            c.run(20)
            raise AssertionError("not interrupted")
        except KeyboardInterrupt:
            pass
        finally:
            undo()
            c.close()

    def diverged():
        def nan(real, self, *args, **kwargs):
            self.population.W[0, 3, 7] = np.nan
            return real(self, *args, **kwargs)
        # (a NaN in a learner's network: the step's outputs are not finite, whether the
        # fast lane or step() takes it)
        undo = patched(Coupling, "advance", on_call(4, nan))
        try:
            assert run("--steps", "20") == 1
        finally:
            undo()

    def completed():
        assert run("--steps", "5") == 0

    for cycle in range(3):
        for ending in (sumo_error, ctrl_c, notebook_interrupt, diverged, completed):
            ending()
            assert run("--steps", "3", "--", "--no-warnings", "false", scenario=renamed) == 0
            assert run("--steps", "3") == 0, ending.__name__
            print(cycle, ending.__name__, "then a clean run", flush=True)
    """
)


def test_every_ending_leaves_the_process_fit_for_the_next_run(tmp_path):
    cfg = small_polygon(tmp_path, n=10)
    (tmp_path / "other").mkdir()
    renamed = copy_scenario(tmp_path / "other")
    write_routes(renamed, learners_xml(10, prefix="other-"))
    p = subprocess.run(
        [sys.executable, "-c", CHILD, str(cfg), str(renamed), str(tmp_path / "runs")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    done = p.stdout.splitlines()
    assert p.returncode == 0, (p.returncode, done[-1:] or "nothing done", p.stderr[-2000:])
    assert len(done) == 15
    assert "controlled by TraCI" not in p.stderr  # no stale move reached a later run
