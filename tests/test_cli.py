import argparse
import json
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from conftest import imported_by_default_runs

from bridge.cli import HANDLERS, build_parser, handler, main
from bridge.core.errors import ConfigError
from bridge.experiments.flags import COMMANDS, HelpFormatter, parse_command
from bridge.sim.recording import FCD_SCHEMA, TRACE_SCHEMA

SMALL = ["--n", "8", "--size", "2000", "--quiet"]


def run(args, capsys=None):
    code = main(["kinematic", *args])
    return code


def test_help_lists_subcommands_and_shows_defaults():
    out = subprocess.run(
        [sys.executable, "-m", "bridge", "--help"], capture_output=True, text=True, check=True
    ).stdout
    assert "kinematic" in out
    out = subprocess.run(
        [sys.executable, "-m", "bridge", "kinematic", "--help"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "(default: 1000000.0)" in out and "--checkpoint-every" in out


def test_outputs_and_their_schemas(tmp_path):
    out = tmp_path / "r"
    assert run([*SMALL, "--steps", "30", "--out", str(out)]) == 0
    trace = pq.read_table(out / "trace.parquet")
    assert trace.schema.equals(TRACE_SCHEMA)
    assert trace.num_rows == 30 * 8
    fcd = pq.read_table(out / "fcd.parquet")
    assert fcd.schema.equals(FCD_SCHEMA)
    assert sorted(set(fcd["timestep_time"].to_pylist())) == [float(t) for t in range(31)]
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "completed" and s["seed"] == 0 and s["config"]["world"]["n"] == 8
    assert {"tau", "arrivals", "collision_events_per_1000"} <= set(s["metrics"])
    assert s["trainable_parameters"] == 754  # elman
    z = np.load(out / "checkpoint-30.npz")
    assert z["W"].shape == (8, 26, 28) and z["b"].shape == (8, 26) and z["h"].shape == (8, 24)
    assert int(z["step"]) == 30
    assert not list(out.glob("*.partial.arrows")) and not list(out.glob("*.tmp"))


def test_spawn_clearance_flag_keeps_every_spawn_pair_that_far_apart(tmp_path):
    out = tmp_path / "r"
    assert (
        run(
            [
                "--n",
                "30",
                "--size",
                "3000",
                "--steps",
                "1",
                "--spawn-clearance",
                "400",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    s = json.loads((out / "summary.json").read_text())
    assert s["config"]["world"]["spawn_clearance"] == 400.0
    r = pd.read_parquet(out / "trace.parquet").query("step == 0")[["x", "y"]].to_numpy()
    d = np.hypot(*(r[:, None, :] - r[None, :, :]).transpose(2, 0, 1))
    assert d[np.triu_indices(len(r), 1)].min() >= 400.0


@pytest.mark.parametrize("mode, count", [("sync", 58), ("settle-2", 178)])
def test_summary_and_help_state_the_trainable_parameters(tmp_path, mode, count):
    out = tmp_path / mode
    assert run([*SMALL, "--steps", "2", "--recurrence", mode, "--out", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["trainable_parameters"] == count
    text = subprocess.run(
        [sys.executable, "-m", "bridge", "kinematic", "--help"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert f"{mode} {'at most ' if mode == 'settle-2' else ''}{count}" in " ".join(text.split())


def test_fcd_is_front_bumper_and_navigational_angle(tmp_path):
    out = tmp_path / "r"
    run([*SMALL, "--steps", "5", "--out", str(out)])
    t = pd.read_parquet(out / "trace.parquet")
    f = pd.read_parquet(out / "fcd.parquet")
    m = t.merge(f, left_on=["step", "id"], right_on=["timestep_time", "vehicle_id"])
    assert np.allclose(m.vehicle_x, m.x + 130 * m.hx) and np.allclose(m.vehicle_y, m.y + 130 * m.hy)
    ang = np.radians(m.vehicle_angle)
    assert np.allclose(np.sin(ang), m.hx) and np.allclose(np.cos(ang), m.hy)
    assert np.allclose(m.vehicle_speed, np.hypot(m.vx, m.vy))


def test_same_seed_gives_bit_identical_trace(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for d in (a, b):
        run([*SMALL, "--steps", "60", "--seed", "5", "--out", str(d)])
    run([*SMALL, "--steps", "60", "--seed", "6", "--out", str(c)])
    ta, tb = pq.read_table(a / "trace.parquet"), pq.read_table(b / "trace.parquet")
    assert ta.equals(tb)
    assert (a / "fcd.parquet").read_bytes() == (b / "fcd.parquet").read_bytes()
    assert not ta.equals(pq.read_table(c / "trace.parquet"))


@pytest.mark.parametrize("order", [0, 1])
def test_resume_is_identical_to_the_unbroken_run(tmp_path, order):
    full, part = tmp_path / "full", tmp_path / "part"
    common = [*SMALL, "--seed", "2", "--size", "1200", "--order", str(order)]
    run([*common, "--steps", "80", "--out", str(full)])
    run([*common, "--steps", "40", "--checkpoint-every", "20", "--out", str(part)])
    assert (part / "checkpoint-20.npz").exists() and (part / "checkpoint-40.npz").exists()
    assert (
        main(["kinematic", "--resume", str(part / "checkpoint-40.npz"), "--steps", "80", "--quiet"])
        == 0
    )
    assert pq.read_table(full / "trace.parquet").equals(pq.read_table(part / "trace.parquet"))
    assert pq.read_table(full / "fcd.parquet").equals(pq.read_table(part / "fcd.parquet"))
    a = np.load(full / "checkpoint-80.npz")
    b = np.load(part / "checkpoint-80.npz")
    for k in ("W", "b", "h", "r", "v", "heading", "dest"):
        assert np.array_equal(a[k], b[k]), k
    sa = json.loads((full / "summary.json").read_text())["metrics"]
    sb = json.loads((part / "summary.json").read_text())["metrics"]
    assert sa == sb


def test_a_resume_records_as_its_run_did(tmp_path):
    """``--resume`` with no output flags goes on as the checkpoint's run recorded: a trace
    and FCD every 10 steps, a checkpoint every 30 (not a row every step from the
    checkpoint on); a flag given on the resume's command line wins."""
    full, part, other = tmp_path / "full", tmp_path / "part", tmp_path / "other"
    cadence = ["--trace-every", "10", "--checkpoint-every", "30", "--keep-checkpoints", "0"]
    run([*SMALL, "--seed", "4", "--steps", "100", *cadence, "--out", str(full)])
    run([*SMALL, "--seed", "4", "--steps", "60", *cadence, "--out", str(part)])
    shutil.copytree(part, other)
    resume = ["kinematic", "--resume", str(part / "checkpoint-60.npz"), "--steps", "100"]
    assert main([*resume, "--quiet"]) == 0
    assert pq.read_table(full / "trace.parquet").equals(pq.read_table(part / "trace.parquet"))
    assert pq.read_table(full / "fcd.parquet").equals(pq.read_table(part / "fcd.parquet"))
    assert sorted(p.name for p in part.glob("checkpoint-*")) == sorted(
        p.name for p in full.glob("checkpoint-*")
    )
    again = ["kinematic", "--resume", str(other / "checkpoint-60.npz"), "--steps", "100"]
    assert main([*again, "--trace-every", "20", "--quiet"]) == 0
    steps = sorted(set(pd.read_parquet(other / "trace.parquet")["step"]))
    assert steps == [0, 10, 20, 30, 40, 50, 60, 80]


def test_divergence_stops_with_step_and_particle_and_keeps_outputs(tmp_path, capsys):
    out = tmp_path / "d"
    code = run(
        [
            "--n",
            "10",
            "--size",
            "1500",
            "--eta",
            "50",
            "--steps",
            "500",
            "--quiet",
            "--out",
            str(out),
        ]
    )
    assert code == 1
    *said, err = capsys.readouterr().err.strip().splitlines()
    assert "model diverged at step" in err and "of particle" in err  # one line, the last
    # before it, only the learners whose outputs saturated on the way (bridge.sim.spinning)
    assert all("network outputs are saturated" in line for line in said)
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "diverged"
    trace = pd.read_parquet(out / "trace.parquet")
    assert trace.step.max() == s["steps_done"] - 1
    assert np.isfinite(trace[["x", "y", "vx", "vy"]].to_numpy()).all()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--n", "-3"], "n must be a positive integer, got -3"),
        (["--lambda1", "-1"], "lambda1 must be >= 0, got -1.0"),
        (["--lambda2=-1e6"], "lambda2 must be >= 0, got -1000000.0"),
        (["--eta", "0"], "eta must be > 0, got 0.0"),
        (["--eta", "-0.5"], "eta must be > 0, got -0.5"),
        (["--recurrence", "lstm"], "unknown recurrence 'lstm' (expected elman, sync or settle-K)"),
        (["--speed-floor", "0.6"], "speed_floor must be in [0, 0.5], got 0.6"),
        (["--speed-floor", "-0.1"], "speed_floor must be >= 0, got -0.1"),
        (["--extent", "-5"], "extent must be >= 0, got -5.0"),
        (["--spawn-clearance", "-1"], "spawn_clearance must be >= 0, got -1.0"),
        (
            ["--extent", "100", "--cutoff", "500"],
            "extent cannot be combined with cutoff (the "
            "cut-off's error bound is derived for centre distances)",
        ),
        (["--grad-steps", "0"], "argument --grad-steps: expected a positive integer, got '0'"),
        (["--resume", "/nonexistent/checkpoint-10.npz"], "cannot read checkpoint"),
        (["--steps", "-1"], "argument --steps: expected an integer >= 0, got '-1'"),
        # refused when the policy is built, after the output folder was made: it goes again
        (["--device", "gpu"], "device 'gpu' cannot run torch here"),
        (["--device", "cuda:99"], "device 'cuda:99' cannot run torch here"),
    ],
)
def test_bad_flags_give_one_line_error_and_exit_2(args, message, tmp_path):
    out = tmp_path / "bad"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "bridge",
            "kinematic",
            *args,
            "--out",
            str(out),
            "--steps",
            "3",
            "--quiet",
        ]
        if "--steps" not in args
        else [sys.executable, "-m", "bridge", "kinematic", *args, "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], p.stderr
    assert "Traceback" not in p.stderr
    assert not out.exists()


def test_a_refused_run_keeps_the_user_s_own_empty_folder(tmp_path):
    out = tmp_path / "made-by-the-user"
    out.mkdir()
    assert run(["--device", "gpu", "--steps", "3", "--out", str(out)]) == 2
    assert out.is_dir() and not any(out.iterdir())


def test_unreadable_resume_file(tmp_path):
    bad = tmp_path / "checkpoint-5.npz"
    bad.write_bytes(b"not a checkpoint")
    p = subprocess.run(
        [sys.executable, "-m", "bridge", "kinematic", "--resume", str(bad)],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 2 and p.stderr.startswith("bridge kinematic: error: cannot read")
    assert len(p.stderr.strip().splitlines()) == 1


def test_refuses_to_overwrite_another_run(tmp_path):
    out = tmp_path / "r"
    assert run([*SMALL, "--steps", "2", "--out", str(out)]) == 0
    assert run([*SMALL, "--steps", "2", "--out", str(out)]) == 2


def test_interrupt_keeps_outputs_and_resumes_to_the_unbroken_run(tmp_path):
    part, full = tmp_path / "part", tmp_path / "full"
    args = ["--n", "8", "--size", "2000", "--seed", "9", "--quiet"]
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "bridge",
            "kinematic",
            *args,
            "--steps",
            "1000000",
            "--out",
            str(part),
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 120
    partial = part / "trace.partial.arrows"
    while time.time() < deadline and (not partial.exists() or partial.stat().st_size < 10_000):
        time.sleep(0.1)  # until the first batch of 200 steps is flushed
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130 and "interrupted at step" in err
    s = json.loads((part / "summary.json").read_text())
    done = s["steps_done"]
    assert s["status"] == "interrupted" and done > 0
    assert pq.read_table(part / "trace.parquet").num_rows == 8 * done
    assert not list(part.glob("*.partial.arrows"))
    total = done + 25
    assert (
        main(
            [
                "kinematic",
                "--resume",
                str(part / f"checkpoint-{done}.npz"),
                "--steps",
                str(total),
                "--quiet",
            ]
        )
        == 0
    )
    run([*args, "--steps", str(total), "--out", str(full)])
    assert pq.read_table(full / "trace.parquet").equals(pq.read_table(part / "trace.parquet"))


# -- resume errors: one line, exit 2, the checkpoint's folder untouched ------------------


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A finished 10-step run and its last checkpoint."""
    out = tmp_path_factory.mktemp("ckpt") / "run"
    assert main(["kinematic", *SMALL, "--steps", "10", "--out", str(out)]) == 0
    return out / "checkpoint-10.npz"


def listing(folder):
    return sorted((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in folder.iterdir())


def resume_error(args, capsys):
    code = main(["kinematic", *args])
    return code, capsys.readouterr().err.strip().splitlines()


def test_preset_with_resume_is_a_usage_error(checkpoint, capsys):
    before = listing(checkpoint.parent)
    code, err = resume_error(
        ["--preset", "head-on", "--resume", str(checkpoint), "--quiet"], capsys
    )
    assert code == 2
    assert err == [
        "bridge kinematic: error: --preset and --resume exclude each other "
        "(a checkpoint has its state)"
    ]
    assert listing(checkpoint.parent) == before


def test_steps_below_the_checkpoint_s_step_is_a_usage_error(checkpoint, capsys):
    before = listing(checkpoint.parent)
    code, err = resume_error(["--resume", str(checkpoint), "--steps", "9", "--quiet"], capsys)
    assert code == 2
    assert err == [
        "bridge kinematic: error: --steps 9 (the new total) is not past the checkpoint's step 10"
    ]
    assert listing(checkpoint.parent) == before


def test_an_unsupported_checkpoint_version_is_a_usage_error(checkpoint, capsys, tmp_path):
    z = np.load(checkpoint)
    arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("meta")))
    meta["version"] = 99
    future = tmp_path / "checkpoint-10.npz"
    np.savez(future, meta=np.array(json.dumps(meta)), **arrays)
    code, err = resume_error(["--resume", str(future), "--steps", "20", "--quiet"], capsys)
    assert code == 2
    assert err == [
        f"bridge kinematic: error: cannot read checkpoint {future}: "
        "unsupported checkpoint version 99"
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint-10.npz"]


# -- the command line as a new user meets it ---------------------------------------------


def parsers() -> list[argparse.ArgumentParser]:
    """``bridge``'s parser and every subcommand's."""
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return [parser, *sub.choices.values()]


def help_text(command: str) -> str:
    return subprocess.run(
        [sys.executable, "-m", "bridge", command, "--help"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout


def test_every_command_has_a_handler_imported_when_it_runs(tmp_path):
    assert list(HANDLERS) == list(COMMANDS)
    for command in HANDLERS:
        assert callable(handler(command)), command
    # a run imports its own body only: none of the analysis' or the sweeps' libraries
    heavy = ["pandas", "ray", "matplotlib", "optuna", "bridge.experiments.sweep"]
    assert imported_by_default_runs(tmp_path, heavy) == [False] * len(heavy)


def test_no_option_is_taken_by_an_abbreviation(capsys):
    assert all(not p.allow_abbrev for p in parsers())
    with pytest.raises(SystemExit) as stop:
        main(["kinematic", "--step", "100", "--quiet"])
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unrecognized arguments: --step 100" in err[0]


@pytest.mark.parametrize("command", list(COMMANDS))
def test_every_option_has_a_help_with_its_default_at_most_once(command):
    text = " ".join(help_text(command).split())
    assert "(default: None)" not in text and "(default: [])" not in text
    p = next(q for q in parsers() if q.prog == f"bridge {command}")
    formatter = HelpFormatter(p.prog)
    for action in p._actions:
        if not action.option_strings or action.dest == "help":
            continue
        assert action.help and action.help != argparse.SUPPRESS, action.dest
        shown = formatter._expand_help(action)
        written = action.help % {**vars(action), "prog": p.prog}
        # the formatter adds one default to a help that says none itself, or nothing
        assert shown == written or ("default" not in written and shown.count("default") == 1)
        assert "(default: None)" not in shown, shown


def test_analyse_says_where_its_outputs_go():
    text = " ".join(help_text("analyse").split())
    assert "default: <run>/analysis for a run folder, <name>-analysis beside an FCD file" in text


def strict_json(text: str):
    def refuse(constant):
        raise ValueError(f"{constant} is not JSON")

    return json.loads(text, parse_constant=refuse)


def test_a_run_of_no_steps_shows_and_writes_no_inf_or_nan(tmp_path, capsys):
    out = tmp_path / "zero"
    assert main(["kinematic", "--n", "8", "--size", "2000", "--steps", "0", "--out", str(out)]) == 0
    shown = capsys.readouterr().out
    assert "status: completed" in shown
    assert not re.search(r"\b(nan|inf)\b", shown, re.IGNORECASE), shown
    s = strict_json((out / "summary.json").read_text())
    assert s["steps_done"] == 0 and s["steps_per_s"] == 0


def test_evaluate_shows_the_comparison_metrics_on_screen(tmp_path, capsys):
    args = ["kinematic", "--n", "8", "--size", "2000", "--steps", "30"]
    assert main([*args, "--out", str(tmp_path / "plain")]) == 0
    assert "near-miss" not in capsys.readouterr().out
    assert main([*args, "--evaluate", "--out", str(tmp_path / "evaluated")]) == 0
    shown = capsys.readouterr().out
    for row in ("near-miss pair-steps / 1000 car-steps", "trip-time ratio", "deadlocked bodies"):
        assert row in shown, shown


# -- --set: one grammar, an option given once --------------------------------------------


def test_set_items_give_the_same_run_as_the_variant(tmp_path):
    common = ["--n", "8", "--size", "2000", "--steps", "40", "--quiet"]
    a, b = tmp_path / "set", tmp_path / "variant"
    items = ["--set", "lambda1=3e7", "--set", "lambda2=3e7"]
    items += ["--inputs", "log1p", "--grad-clip", "1"]
    assert main(["kinematic", *common, *items, "--out", str(a)]) == 0
    assert main(["kinematic", *common, "--variant", "stabilised", "--out", str(b)]) == 0
    assert pq.read_table(a / "trace.parquet").equals(pq.read_table(b / "trace.parquet"))
    ca, cb = (json.loads((d / "summary.json").read_text())["config"] for d in (a, b))
    assert ca["model"] == cb["model"]


@pytest.mark.parametrize(
    "flag, item",
    [
        (["--lambda1", "3e7"], "lambda1=3e7"),
        (["--grad-clip", "1"], "grad_clip=1"),
        (["--order", "0"], "order=0"),
        (["--recurrence", "settle-2"], "recurrence=settle-2"),
        (["--arrival-radius", "100"], "arrival_radius=100"),
        (["--spawn-clearance", "300"], "spawn_clearance=300"),
        (["--policy", "orca"], "policy=orca"),
        (["--variant", "stabilised"], "variant=stabilised"),
    ],
)
def test_every_standalone_set_key_is_its_flag(flag, item):
    by_flag, by_set = parse_command("kinematic", flag), parse_command("kinematic", ["--set", item])
    assert by_flag.config == by_set.config and by_flag.variant == by_set.variant


def test_set_takes_policy_parameters_and_model_keys_without_a_flag():
    o = parse_command(
        "kinematic", ["--policy", "orca", "--set", "orca.time_horizon=50", "--set", "skin=50"]
    )
    assert o.config.policy.params == (("orca.time_horizon", 50.0),)
    assert o.config.model.skin == 50.0


@pytest.mark.parametrize("key", ["stay", "preset", "lambda_units"])
def test_set_refuses_a_scenario_key_in_one_line(key, tmp_path, capsys):
    out = tmp_path / "x"
    assert main(["kinematic", "--set", f"{key}=1", "--quiet", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"bridge kinematic: error: --set {key}: only a scenario's run takes it"]
    assert not out.exists()


def test_a_key_given_as_a_flag_and_a_set_item_is_refused():
    with pytest.raises(ConfigError, match="--set lambda1: --lambda1 gives it too"):
        parse_command("kinematic", ["--lambda1", "3e7", "--set", "lambda1=3e7"])


def test_a_given_option_counts_whatever_its_value(tmp_path, capsys):
    """An option written with its default value is given: a variant it contradicts
    refuses it, and a scenario takes the written --steps and --seed."""
    out = tmp_path / "x"
    for given in (["--lambda1", "1e6"], ["--set", "lambda1=1e6"]):
        argv = ["kinematic", "--variant", "stabilised", *given, "--quiet", "--out", str(out)]
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [
            "bridge kinematic: error: lambda1 = 1000000.0 contradicts --variant stabilised "
            "(lambda1 = 30000000.0)"
        ]
    assert parse_command("kinematic", ["--variant", "stabilised", "--lambda1", "3e7"]).config
    cfg = ["--scenario", "scenarios/head-on.sumocfg"]
    assert parse_command("kinematic", cfg).steps is None
    written = parse_command("kinematic", [*cfg, "--steps", "10000", "--seed", "0"])
    assert (written.steps, written.seed) == (10000, 0)
    with pytest.raises(ConfigError, match="--policy cannot be combined with --scenario"):
        parse_command("kinematic", [*cfg, "--policy", "learned"])


@pytest.mark.parametrize("command", ["kinematic", "run"])
def test_a_run_keeps_the_heap_it_started_with_out_of_the_collectors_passes(
    tmp_path, monkeypatch, command
):
    import gc

    import bridge.experiments.runs as runs

    frozen, execute = [], runs.execute

    def watched(*args, **kwargs):
        frozen.append(gc.get_freeze_count())
        return execute(*args, **kwargs)

    monkeypatch.setattr(runs, "execute", watched)
    scenario = str(Path(__file__).resolve().parents[1] / "scenarios" / "polygon.sumocfg")
    target = ["--n", "4", "--size", "2000"] if command == "kinematic" else [scenario]
    assert main([command, *target, "--steps", "3", "--quiet", "--out", str(tmp_path / "o")]) == 0
    assert frozen and frozen[0] > 10_000  # (the modules' objects, frozen before the run)
    assert gc.get_freeze_count() == 0  # and thawed after it
