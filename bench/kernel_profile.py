"""Where the ``activeset`` kernel's time goes, section by section, against a reference checkout.

Records every call of the compiled kernel (``baselines.lexls._activeset_kernel.solve``) over
``--steps`` ``fine`` and ``--paper-steps`` ``paper`` env steps of each strategy, as a user runs
them (16 people, the paper's perception errors 0.15 m / 0.05 m/s, zero action, seeded crowds,
the next seed after each episode), with this checkout's code. Then replays the recorded calls
through a copy of the kernel (this checkout's, and with ``--reference DIR`` that checkout's,
interleaved round by round) in which each section of an iteration is timed with
``clock_gettime`` (~30 ns a call, inside the compiled code): building the model's rows, the
null space, the model's step (and inside it the Cholesky path and the pivoted QR), the ratio
test, the line search, adding a blocking row, the zero-move rule, re-classifying, the
multipliers, removing a row, keeping a level. Prints ms per call and each section's share,
checks that both copies return the same ``x`` bits on every call (a speed-up that claims to keep
the results must print ``0 differ``), and the best-of-rounds call time of each copy.

The timed copy is made from the kernel's source by inserting timers at fixed anchors; a kernel
whose code moved away from those anchors is refused with the anchor that is missing.

    python bench/kernel_profile.py [--steps 900] [--paper-steps 150] [--rounds 3] [--reference DIR]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import tempfile
import time

import numpy as np

SECTIONS = ("build the model's rows", "null space", "model step", "ratio test", "line search",
            "add a blocking row", "zero-move rule", "re-classify", "multipliers",
            "remove a row", "keep a level")
HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
KERNEL = os.path.join("baselines", "lexls", "_activeset_kernel.py")

_CLOCK = '''import ctypes
_cg = ctypes.CDLL(None).clock_gettime
_cg.restype = ctypes.c_int
_cg.argtypes = [ctypes.c_int, ctypes.c_void_p]


@njit(cache=False)
def now(buf):
    _cg(1, buf.ctypes)
    return buf[0] * 1e9 + buf[1]
'''


def instrument(source: str) -> str:
    """The kernel's source with timers: ``solve`` takes a last argument ``prof`` (float array of
    30) that accumulates nanoseconds per section (0..10), model-step paths (20: Cholesky
    accepted, 21: pivoted QR, 22/23: its rows/columns summed, 24/25: ns in each path)."""
    s = source.replace("cache=True", "cache=False")

    def sub(old: str, new: str, *older: tuple[str, str]) -> None:
        """Replace the anchor ``old`` by ``new`` (or, in an older kernel, one of the ``older``
        pairs: a ``--reference`` checkout may predate the anchor's current form)."""
        nonlocal s
        for o, n in ((old, new), *older):
            if s.count(o) == 1:
                s = s.replace(o, n)
                return
        raise SystemExit(f"kernel_profile: anchor not found once in {KERNEL}: {old!r}")

    sub("from numpy.typing import NDArray\n", "from numpy.typing import NDArray\n" + _CLOCK)
    sub("                gram_tol: float, known_singular: bool) -> tuple:",
        "                gram_tol: float, known_singular: bool, prof) -> tuple:",
        ("                gram_tol: float) -> Array:", "                gram_tol: float, prof) -> Array:"))
    sub("    rows, q = B.shape\n    u = np.zeros(0)\n",
        "    rows, q = B.shape\n    u = np.zeros(0)\n    buf = np.zeros(2, np.int64)\n    t_ = now(buf)\n")
    sub("        if f_u <= f_0:\n            return u, singular\n",
        "        if f_u <= f_0:\n            prof[20] += 1\n            prof[24] += now(buf) - t_\n"
        "            return u, singular\n    prof[24] += now(buf) - t_\n    t_ = now(buf)\n",
        ("        if f_u <= f_0:\n            return u\n",
         "        if f_u <= f_0:\n            prof[20] += 1\n            prof[24] += now(buf) - t_\n"
         "            return u\n    prof[24] += now(buf) - t_\n    t_ = now(buf)\n"))
    sub("    return _qrcp_solve(B, r, rcond * mnorm), singular",
        "    prof[21] += 1\n    prof[22] += B.shape[0]\n    prof[23] += B.shape[1]\n"
        "    uu = _qrcp_solve(B, r, rcond * mnorm)\n    prof[25] += now(buf) - t_\n    return uu, singular",
        ("    return _qrcp_solve(B, r, rcond * mnorm)",
         "    prof[21] += 1\n    prof[22] += B.shape[0]\n    prof[23] += B.shape[1]\n"
         "    uu = _qrcp_solve(B, r, rcond * mnorm)\n    prof[25] += now(buf) - t_\n    return uu"))
    sub("          max_iter: int, gram_tol: float, stop_above: float) -> tuple:",
        "          max_iter: int, gram_tol: float, stop_above: float, prof) -> tuple:\n"
        "    buf = np.zeros(2, np.int64)\n    t_ = 0.0",
        ("          max_iter: int, gram_tol: float) -> tuple:",
         "          max_iter: int, gram_tol: float, prof) -> tuple:\n    buf = np.zeros(2, np.int64)\n"
         "    t_ = 0.0"))
    sub("            if rows > 0:\n                M = np.empty",
        "            t_ = now(buf)\n            if rows > 0:\n                M = np.empty")
    sub("                # the model's minimiser in the working rows' null space, p = Z u",
        "                prof[0] += now(buf) - t_; t_ = now(buf)\n"
        "                # the model's minimiser in the working rows' null space, p = Z u")
    sub("                if Z.shape[1] > 0:\n",
        "                prof[1] += now(buf) - t_; t_ = now(buf)\n"
        "                if Z.shape[1] > 0:\n")
    sub("                                              gram_tol, known)",
        "                                              gram_tol, known, prof)",
        ("Z.T @ x, rcond, np.sqrt(mn2), gram_tol)", "Z.T @ x, rcond, np.sqrt(mn2), gram_tol, prof)"))
    sub("                    pred = rr - np.dot(res, res)\n",
        "                    pred = rr - np.dot(res, res)\n                prof[2] += now(buf) - t_\n")
    sub("                pn = np.sqrt(np.dot(p, p))\n                a_hi",
        "                t_ = now(buf)\n                pn = np.sqrt(np.dot(p, p))\n                a_hi")
    sub("                sl = Al @ p\n", "                prof[3] += now(buf) - t_; t_ = now(buf)\n"
        "                sl = Al @ p\n")
    sub("                k_before = k\n", "                prof[4] += now(buf) - t_; t_ = now(buf)\n"
        "                k_before = k\n")
    sub("                xn = np.sqrt(np.dot(x, x))\n                # a step too short",
        "                prof[5] += now(buf) - t_; t_ = now(buf)\n"
        "                xn = np.sqrt(np.dot(x, x))\n                # a step too short",
        ("                xn = np.sqrt(np.dot(x, x))\n                if alpha * pn",
         "                prof[5] += now(buf) - t_; t_ = now(buf)\n"
         "                xn = np.sqrt(np.dot(x, x))\n                if alpha * pn"))
    sub("                if not stalled:\n", "                prof[6] += now(buf) - t_; t_ = now(buf)\n"
        "                if not stalled:\n")
    sub("                    continue\n            # stationary on W",
        "                    prof[7] += now(buf) - t_\n                    continue\n"
        "            # stationary on W")
    sub("            if k == 0 or rows == 0:\n                break\n            b = np.ascontiguousarray",
        "            t_ = now(buf)\n            if k == 0 or rows == 0:\n                break\n"
        "            b = np.ascontiguousarray")
    sub("            if worst < 0:\n                break\n",
        "            prof[8] += now(buf) - t_; t_ = now(buf)\n            if worst < 0:\n                break\n")
    sub("            continue\n        iters[lev] = it\n        for q in range(n):",
        "            prof[9] += now(buf) - t_\n            continue\n        iters[lev] = it\n"
        "        t_ = now(buf)\n        for q in range(n):")
    sub("    return x, OK, L, iters, widened",
        "        prof[10] += now(buf) - t_\n    return x, OK, L, iters, widened")
    return s


def replace_anchors(source: str, pairs: list[tuple[str, str]], who: str) -> str:
    """``source`` with each ``(old, new)`` of ``pairs`` replaced, in order; a prototype's copy of
    the kernel is refused (``SystemExit`` naming ``who`` and the anchor) where an ``old`` is not
    found exactly once (the kernel moved away from it)."""
    for old, new in pairs:
        if source.count(old) != 1:
            raise SystemExit(f"{who}: anchor not found once in the kernel: {old!r}")
        source = source.replace(old, new)
    return source


def module_from_source(source: str, name: str, workdir: str):
    """``source`` (a variant of the kernel) written to ``workdir/name.py`` and imported."""
    path = os.path.join(workdir, f"{name}.py")
    with open(path, "w") as f:
        f.write(source)
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(mod)
    return mod


def load_timed(checkout: str, tag: str, workdir: str):
    """The timed copy of ``checkout``'s kernel, as a module."""
    with open(os.path.join(checkout, KERNEL)) as f:
        src = instrument(f.read())
    return module_from_source(src, f"timed_kernel_{tag}", workdir)


def record(controller: str, preset: str, steps: int) -> list[tuple]:
    """The kernel's arguments on every call over ``steps`` env steps (this checkout)."""
    from _episodes import drive, user_env

    from baselines.lexls import activeset_

    kern = activeset_._compiled()
    calls: list[tuple] = []

    class Recorder:
        OK = kern.OK
        MAX_ITER = kern.MAX_ITER
        STOPPED = kern.STOPPED

        @staticmethod
        def solve(*args):
            calls.append(tuple(np.array(a) if isinstance(a, np.ndarray) else a for a in args))
            return kern.solve(*args)

    activeset_.warm_up()
    saved = activeset_._compiled
    activeset_._compiled = lambda: Recorder
    try:
        drive(user_env(controller, preset), steps)
    finally:
        activeset_._compiled = saved
    return calls


def replay(mod, calls: list[tuple]) -> tuple[float, np.ndarray, list[np.ndarray]]:
    """(wall seconds, section counters, x of each call) of one pass over ``calls``."""
    prof = np.zeros(30)
    xs = []
    t0 = time.perf_counter()
    # (a kernel older than its stop_above argument, the last, solves every level: without it)
    takes_stop = "stop_above" in mod.solve.py_func.__code__.co_varnames
    for args in calls:
        xs.append(mod.solve(*(args if takes_stop else args[:13]), prof)[0])
    return time.perf_counter() - t0, prof, xs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=900, help="fine env steps per strategy")
    parser.add_argument("--paper-steps", type=int, default=150, help="paper env steps per strategy")
    parser.add_argument("--rounds", type=int, default=3, help="replays of each copy (best of)")
    parser.add_argument("--reference", default=None, help="a checkout whose kernel to time too")
    args = parser.parse_args()
    for name in ("steps", "paper_steps", "rounds"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.reference and not os.path.isfile(os.path.join(args.reference, KERNEL)):
        parser.error(f"--reference {args.reference!r} has no {KERNEL}")
    sys.path.insert(0, ROOT)
    with tempfile.TemporaryDirectory() as workdir:
        copies = [("this", load_timed(ROOT, "this", workdir))]
        if args.reference:
            copies.append(("reference", load_timed(args.reference, "reference", workdir)))
        for controller in ("mpc_ttd", "mpc_ps"):
            for preset, steps in (("fine", args.steps), ("paper", args.paper_steps)):
                calls = record(controller, preset, steps)
                if not calls:
                    print(f"\n{controller} {preset}: no kernel call in {steps} steps")
                    continue
                for _label, mod in copies:  # compile outside the timing
                    replay(mod, calls[:1])
                best = {label: (np.inf, None, None) for label, _m in copies}
                for _round in range(args.rounds):
                    for label, mod in copies:
                        wall, prof, xs = replay(mod, calls)
                        if wall < best[label][0]:
                            best[label] = (wall, prof, xs)
                n = len(calls)
                print(f"\n{controller} {preset}: {n} kernel calls in {steps} env steps")
                for label, _m in copies:
                    wall, prof, _xs = best[label]
                    timed = prof[:11].sum() / 1e9
                    qr = int(prof[21])
                    print(f"  {label:9s} {wall / n * 1e3:7.3f} ms/call (timed sections {timed / wall * 100:.0f} %); "
                          f"model step: Cholesky {int(prof[20])} ({prof[24] / 1e6 / n:.3f} ms/call), "
                          f"pivoted QR {qr} ({prof[25] / 1e6 / n:.3f} ms/call"
                          + (f", {prof[22] / qr:.1f} x {prof[23] / qr:.1f} on average)" if qr else ")"))
                    print("            " + ", ".join(f"{name} {prof[i] / 1e6 / n:.3f} ({prof[i] / 1e9 / wall * 100:.0f} %)"
                                                      for i, name in enumerate(SECTIONS)))
                if len(copies) == 2:
                    xa, xb = best["this"][2], best["reference"][2]
                    differ = sum(not np.array_equal(a, b) for a, b in zip(xa, xb, strict=True))
                    ratio = best["reference"][0] / best["this"][0]
                    print(f"  this vs reference: {ratio:.2f}x per call; {differ} of {n} calls differ in x")


if __name__ == "__main__":
    main()
