"""Ahead-of-time build of the kernels a default run calls (numba.pycc), made at install.

setup.py calls :func:`build`, which compiles the extension ``bridge._aot`` for
:func:`bridge.core.jit.target` (x86-64-v3 on any machine that runs it). Its exports are the
same njit functions (:func:`bridge.model.kernels.step_serial`,
:func:`bridge.model.contacts.overlapping_pairs`, the loop's small kernels and the cell lists in
``_SMALL``), so nothing is written twice, and a default run (float64, one gradient step,
the serial step) compiles nothing. Anything else (float32, the torch kernel, the threaded
step, ``--grad-steps`` > 1, an install without a C compiler) compiles on first use.
:mod:`bridge.core.jit` loads the build and checks it was made from what runs now. Against
the JIT-compiled kernels the build is bit-identical (tested).
"""

from __future__ import annotations

from pathlib import Path

from bridge.core import jit, libm, units
from bridge.model import burst, contacts, kernels, metrics, neighbours

_F, _I = "f8", "i8"
_A1, _A2, _A3 = "f8[::1]", "f8[:, ::1]", "f8[:, :, ::1]"
# the step's flat arguments, in the order of kernels' structures: Net, Learners, br, bv,
# NeighbourCSR, Model (its 18 scalars), Outputs (W, b, h, then six [n, k] and grad_norm)
_MODEL = (_F,) * 8 + (_I, _I, "b1", _F, "b1", _F, _F, _F, _F, _I)
_OUTPUTS = (_A3, _A2, _A2) + (_A2,) * 5 + (_A1,)
_STEP = (_A3, _A2, _A2) + (_A2,) * 4 + (_A2, _A2) + ("i8[::1]", "i8[::1]") + _MODEL + _OUTPUTS
_CONTACTS = (
    "Tuple((i8[:, ::1], f8))(f8[:, ::1], f8[:, ::1], f8[::1], f8[::1], b1[::1], "
    "i8[::1], i8[::1], f8, b1, b1)"
)
# burst.run's flat arguments: net, spare, Learners, Model, the outputs but W, b, h, then
# Books, Carry and Drift (burst.advance's order); its result
_BURST_ARGS = (
    (_A3, _A2, _A2) * 2 + (_A2,) * 4 + _MODEL + (_A2,) * 5 + (_A1,) * 3
    + ("b1[::1]", "b1[::1]", _A2, "i8[::1]", _F, _F, "b1", _A2, _A2, _A2, _A3, "b1[::1]")
    + ("i8[:, ::1]", "i8[:, ::1]", _F) + (_A2, _A2, _A2, _I, _F) + (_I,)
)  # fmt: skip
_BURST = f"Tuple((i8, i8, i8[:, ::1], i8[:, ::1], f8))({', '.join(_BURST_ARGS)})"
# the loop's other kernels, all @njit with default flags: (module, function, signature)
_SMALL = {
    "all_finite": ("kernels", "all_finite", f"b1({_A2}, {_A1}, {_A2}, {_A2}, {_A2}, {_A2})"),
    "arrived": ("metrics", "arrived_into", f"i8({_A2}, {_A2}, f8, b1[::1])"),
    "column_means": ("metrics", "column_means_into", f"void({_A2}, {_A1})"),
    "max_diagonal": ("contacts", "_max_diagonal", f"f8({_A1}, {_A1})"),
    "tally": ("contacts", "tally_pairs", "UniTuple(i8, 4)(i8[:, ::1], i8[:, ::1], b1[::1])"),
    "tally_persons": (
        "contacts",
        "tally_persons",
        "UniTuple(i8, 2)(i8[:, ::1], i8[:, ::1], b1[::1], b1[::1])",
    ),
    "build_csr": ("neighbours", "build_csr", f"Tuple((i8[::1], i8[::1]))({_A2}, i8, f8)"),
    "atan2": ("libm", "_atan2", f"void({_A1}, {_A1}, {_A1})"),
    "exp": ("libm", "_exp", f"void({_A1}, {_A1})"),
    "sin_cos": ("libm", "_sin_cos", f"void({_A1}, {_A1}, {_A1})"),
    "model_to_sumo": (
        "units",
        "_model_to_sumo",
        f"void({_A2}, {_A2}, {_A2}, {_A1}, f8, f8, {_A2}, {_A1}, {_A1})",
    ),
    "sumo_to_model": (
        "units",
        "_sumo_to_model",
        f"void({_A2}, {_A1}, {_A1}, {_A1}, {_A1}, f8, f8, {_A2}, {_A2}, {_A2}, {_A1}, {_A1})",
    ),
}


def build(target: Path) -> Path:
    """Compile the exports into the extension module file ``target`` (setup.py's step).

    Args:
        target: the extension's path, e.g. ``bridge/_aot.cpython-311-x86_64-linux-gnu.so``.

    Returns:
        ``target``.
    """
    from numba.pycc import CC

    jit.load()  # pycc compiles the njit functions' Python code: their callees must be dispatchers
    stamp = jit.digest()
    cc = CC(target.name.split(".")[0])
    cc.output_dir, cc.output_file = str(target.parent), target.name
    cc.target_cpu = jit.target()[0]  # what the JIT compiles for, so the bits agree
    cc.verbose = False

    @cc.export("digest", "i8()")
    def _digest():
        return stamp

    # fmt: off
    # The exports' flat parameters, one line per structure of kernels.step_serial, in the
    # order of _STEP: Net, Learners, the bodies, NeighbourCSR, Model's 18 scalars, Outputs.
    @cc.export("step_serial", f"void({', '.join(_STEP)})")
    def _step(W, b, h,
              r, v, hd, dest,
              br, bv,
              off, idx,
              lam1, lam2, eta, eps, v_max, floor, floor2, shift, mode, K, log_inputs, clip,
              use_list, cutoff2, speed_floor, speed_k, extent, grad_steps,
              oW, ob, oh, vn, rn, hn, inp, loss, gn):
        kernels.step_serial(
            (W, b, h), (r, v, hd, dest), br, bv, (off, idx),
            (lam1, lam2, eta, eps, v_max, floor, floor2, shift, mode, K, log_inputs, clip,
             use_list, cutoff2, speed_floor, speed_k, extent, grad_steps),
            (oW, ob, oh, vn, rn, hn, inp, loss, gn),
        )

    @cc.export("burst", _BURST)
    def _burst(W, b, h, W2, b2, h2,
               r, v, hd, dest,
               lam1, lam2, eta, eps, v_max, floor, floor2, shift, mode, K, log_inputs, clip,
               use_list, cutoff2, speed_floor, speed_k, extent, grad_steps,
               vn, rn, hn, inp, loss, gn,
               lengths, widths, learner, arrived, rows, tallies, radius, reach, every,
               br, bv, bh, velocities, person,
               pairs, live, closest,
               dr, dv, dh, dk, ddt,
               steps):
        return burst.run(
            (W, b, h), (W2, b2, h2), (r, v, hd, dest),
            (lam1, lam2, eta, eps, v_max, floor, floor2, shift, mode, K, log_inputs, clip,
             use_list, cutoff2, speed_floor, speed_k, extent, grad_steps),
            (W2, b2, h2, vn, rn, hn, inp, loss, gn),
            burst.Books(lengths, widths, learner, arrived, rows, tallies, radius, reach, every,
                        br, bv, bh, velocities, person),
            burst.Carry(pairs, live, closest), burst.Drift(dr, dv, dh, dk, ddt), steps,
            kernels.step_serial,
        )

    @cc.export("contacts", _CONTACTS)
    def overlapping_pairs(centres, headings, lengths, widths, learner, offsets, neighbours,
                          reach, every, with_learner):
        return contacts.overlapping_pairs(centres, headings, lengths, widths, learner,
                                          offsets, neighbours, reach, every, with_learner)
    # fmt: on

    modules = {m.__name__.rsplit(".", 1)[1]: m for m in (contacts, kernels, metrics, neighbours)}
    modules["units"], modules["libm"] = units, libm
    for name, (module, function, sig) in _SMALL.items():
        # (njit's default flags, as pycc's: the export compiles the same function)
        cc.export(name, sig)(getattr(modules[module], function).py_func)
    target.parent.mkdir(parents=True, exist_ok=True)
    cc.compile()
    return target
