"""The committed corpus of recorded MPC problems (tests/data/lexcorpus.npz, bench/record_corpus.py)."""

from __future__ import annotations

import json
import os
import sys

import numpy as np
import pytest

from baselines.lexls import LexError, LexProblem, solve
from baselines.lexls.check import certify

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "bench"))
from lexcorpus import load  # noqa: E402

CORPUS = os.path.join(os.path.dirname(__file__), "data", "lexcorpus.npz")


@pytest.fixture(scope="module")
def corpus():
    return load(CORPUS)


def test_corpus_covers_both_presets_strategies_and_perception_settings(corpus) -> None:
    configs = {(m["preset"], m["strategy"], m["errors"]) for _p, m in corpus}
    assert configs == {(p, s, e) for p in ("fine", "paper") for s in ("mpc_ps", "mpc_ttd") for e in (False, True)}
    # every kind of DAQP failure the solver work is about is in it
    failed = {(m["preset"], m["strategy"]) for _p, m in corpus if m["daqp"] != "ok"}
    assert {("fine", "mpc_ttd"), ("paper", "mpc_ps"), ("paper", "mpc_ttd")} <= failed
    assert os.path.getsize(CORPUS) < 5e6


def test_daqp_flags_are_as_recorded(corpus) -> None:
    """The recorded classification is reproducible (DAQP is deterministic on these problems)."""
    for problem, meta in corpus[::7]:
        try:
            solve(problem, backend="daqp")
            got = "ok"
        except LexError as error:
            got = "flag " + str(error).split("exit flag ", 1)[1].split(" ", 1)[0]
        assert got == meta["daqp"]


@pytest.mark.slow
def test_rescue_solves_every_fine_failure_and_the_cascade_certifies_them(corpus) -> None:
    """Every `fine` DAQP failure (exit flag 3 after a top level infeasible by a hair) is solved by
    the top-level rescue; the reference cascade's answers to them are certified optimal."""
    fine_failures = [(p, m) for p, m in corpus if m["preset"] == "fine" and m["daqp"] != "ok"]
    assert len(fine_failures) >= 8
    for problem, _meta in fine_failures:
        rescued = solve(problem, backend="daqp", rescue=True)
        assert rescued.extras["rescued"]
        assert np.all(np.isfinite(rescued.x))
        reference = solve(problem, backend="cascade")
        assert all(c.ok for c in certify(problem, reference.x))


def test_certify_flags_a_point_that_is_not_optimal(corpus) -> None:
    problem, _meta = next((p, m) for p, m in corpus if m["preset"] == "fine" and m["daqp"] == "ok")
    x = solve(problem, backend="daqp").x
    # moving off the solution makes the objectives level (the last) cost more than its optimum
    cert = certify(problem, x + 0.05)
    assert not all(c.ok for c in cert)


def test_rescue_is_off_by_default_so_committed_episodes_are_unchanged(corpus) -> None:
    from baselines.lexls import SolverError

    problem, _meta = next((p, m) for p, m in corpus if m["preset"] == "fine" and m["daqp"] != "ok")
    with pytest.raises(SolverError, match="exit flag 3"):
        solve(problem, backend="daqp")


def test_env_reports_whether_the_solver_retried_on_every_step() -> None:
    import gymnasium as gym

    import ttd_gym  # noqa: F401

    env = gym.make("ttd_gym/CrowdWalk-v0", crowd_size=16, position_error=0.15, velocity_error=0.05)
    _obs, info = env.reset(seed=3)
    seen = []
    for _ in range(40):
        _obs, _r, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        assert isinstance(info["solver_retried"], bool)
        seen.append(info["solver_retried"])
        assert info["solver_retried"] == env.unwrapped._last.extras["retried"]
        if terminated or truncated:
            break
    env.close()


def test_episode_rows_count_the_solver_retries() -> None:
    import gymnasium as gym

    import ttd_gym  # noqa: F401
    from evaluation.episode import run_episode
    from evaluation.scenarios import make_scenario

    scenario = make_scenario(16, 0.15, 0.05, 3)
    row = run_episode("mpc_ttd", scenario, env_kwargs={"max_time": 6.0})
    env = gym.make("ttd_gym/CrowdWalk-v0", controller="mpc_ttd", crowd_size=16, position_error=0.15,
                   velocity_error=0.05, max_time=6.0)
    env.reset(seed=scenario.seed)
    retried = 0
    while True:
        _o, _r, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        retried += info["solver_retried"]
        if terminated or truncated:
            break
    env.close()
    assert row["solver_retries"] == retried


def test_mpc_stops_the_solver_at_a_first_level_it_cannot_accept_and_falls_back_as_before() -> None:
    """MPC_PS with the paper's errors: where the first level (walking, collision, settling, stop)
    cannot be met to the controller's tolerance, the activeset solver stops after it (status
    "stopped") and the controller falls back, as it did when the lower levels were solved too
    (``stop_above=inf``: the same fallback on every step, the same plans followed). Its
    ``info["violations"]`` gives the first level's and NaN for the levels not solved; an episode
    row counts those steps as fallbacks, not as solver failures."""
    import gymnasium as gym

    import ttd_gym  # noqa: F401
    from evaluation.episode import run_episode
    from evaluation.scenarios import make_scenario

    runs = {}
    for stop in (None, float("inf")):
        options = {} if stop is None else {"solver_options": {"stop_above": stop}}
        env = gym.make("ttd_gym/CrowdWalk-v0", controller="mpc_ps", crowd_size=16, position_error=0.15,
                       velocity_error=0.05, max_time=8.0, controller_options=options)
        env.reset(seed=7)
        steps = []
        while True:
            _o, _r, terminated, truncated, info = env.step(np.zeros(2, np.float32))
            steps.append((info["fallback"], info["solver_status"], info["com"].copy()))
            if info["solver_status"] == "stopped":  # the first level's optimum; the rest not solved
                assert np.isfinite(info["violations"][0]) and info["violations"][0] > 0
                assert np.isnan(info["violations"][1:]).all()
            if terminated or truncated:
                break
        env.close()
        runs[stop] = steps
    stopped = [s for s in runs[None] if s[1] == "stopped"]
    assert len(stopped) >= 5 and all(fallback for fallback, _status, _com in stopped)
    assert {status for _f, status, _c in runs[float("inf")]} == {"optimal"}
    assert [f for f, _s, _c in runs[None]] == [f for f, _s, _c in runs[float("inf")]]
    np.testing.assert_allclose([c for *_, c in runs[None]], [c for *_, c in runs[float("inf")]], atol=1e-9)
    row = run_episode("mpc_ps", make_scenario(16, 0.15, 0.05, 7), env_kwargs={"max_time": 8.0})
    assert row["solver_failures"] == 0 and row["fallbacks"] > 0


@pytest.mark.slow
def test_default_backend_solves_every_problem_and_is_certified_on_every_fine_one(corpus) -> None:
    """The default (sequential) backend raises on none of the 126 problems, and its answer is
    certified optimal (every level within 1e-6 relative + 1e-8 of its optimum given the upper
    levels) on every `fine` problem, DAQP's failures included. (On `paper` it is certified on
    about half: docs/solver.md says why; that part of the goal is open.)"""
    uncertified = []
    for i, (problem, meta) in enumerate(corpus):
        sol = solve(problem)  # no exception, on any
        assert sol.backend == "sequential" and np.all(np.isfinite(sol.x))
        if meta["preset"] == "fine" and not all(c.ok for c in certify(problem, sol.x)):
            uncertified.append(i)
    assert uncertified == []


@pytest.mark.slow
def test_certificate_holds_upper_levels_to_a_few_ulps_not_1e_12(corpus) -> None:
    """A 1e-12 hold lets the certificate buy a lower level with an upper level's deterioration:
    on this `paper` MPC_PS problem the objectives' optimum drops by ~3e-5 relative between a hold
    of 1e-14 and one of 1e-12 (docs/solver.md), far beyond the 1e-6 the certificate tests."""
    from baselines.lexls.check import level_optimum

    problem, meta = corpus[80]
    assert (meta["preset"], meta["strategy"], meta["seed"], meta["step"]) == ("paper", "mpc_ps", 9000, 3)
    x = solve(problem).x
    k = len(problem) - 1
    tight = level_optimum(problem, x, k)
    loose = level_optimum(problem, x, k, band=1e-12, pin_equalities=False)
    assert loose < tight * (1 - 1e-5)
    assert problem.levels[k].cost(x) <= tight * (1 + 1e-6) + 1e-8


@pytest.mark.slow
def test_activeset_solves_every_problem_and_is_certified_on_every_fine_one(corpus) -> None:
    """The compiled active-set backend raises on none of the 126 problems and is certified on all
    64 `fine` ones (on `paper`: 20 of 62, measured in docs/solver.md, not pinned here)."""
    for problem, meta in corpus:
        sol = solve(problem, backend="activeset")
        assert sol.backend == "activeset" and np.all(np.isfinite(sol.x))
        if meta["preset"] == "fine":
            assert all(c.ok for c in certify(problem, sol.x)), meta


@pytest.mark.slow
def test_every_uncertified_paper_answer_says_why(corpus) -> None:
    """On `paper` the default (activeset) answer is certified on 20 of 62 problems; on every other
    one, ``certify`` says why: the first uncertified level is either within 1e-5 relative of its
    optimum, or ill-determined (``near_null``: the upper levels' active rows have a singular value
    between 1e-12 and 1e-5 of their largest, so that level's optimum "given the upper levels"
    depends on how tightly they are held; docs/solver.md). On `fine` no level above the last has
    such a direction (every answer there is certified, the test above)."""
    from baselines.lexls.check import near_null

    counts = {"certified": 0, "ill-determined": 0, "close": 0}
    for problem, meta in corpus:
        x = solve(problem, backend="activeset").x
        if meta["preset"] == "fine":
            assert near_null(problem, x, len(problem) - 1) == (), meta
            continue
        bad = [c for c in certify(problem, x) if not c.ok]
        if not bad:
            counts["certified"] += 1
            continue
        first = bad[0]
        assert first.reason, meta
        if "ill-determined" in first.reason:
            assert near_null(problem, x, first.level), meta
            counts["ill-determined"] += 1
        else:
            assert first.optimum is not None and first.cost <= first.optimum * (1 + 1e-5), (meta, first)
            counts["close"] += 1
    assert counts["certified"] >= 18 and counts["close"] <= 2, counts


@pytest.mark.slow
def test_activeset_method_alone_meets_every_feasible_first_level(corpus) -> None:
    """Without the merged QP (``merged_first=False``) the active-set method itself meets every
    first level that can be met (the merged QP says which: it is feasible exactly then), and
    is certified on every `fine` problem. A model step spoiled by the Gram matrix's squared
    conditioning once stopped it at cost 1.9e-4 on a `paper` MPC_PS first level of optimum 0."""
    for problem, meta in corpus:
        sol = solve(problem, backend="activeset", merged_first=False)
        assert not sol.extras["merged"]
        if meta["preset"] == "fine":
            assert all(c.ok for c in certify(problem, sol.x)), meta
        merged = solve(problem, backend="activeset")
        if merged.extras["merged"]:
            assert problem.levels[0].cost(sol.x) <= 1e-8, meta


def test_activeset_warm_start_reaches_the_same_optimum(corpus) -> None:
    """Started from a perturbed answer (what the MPC's warm start is), the backend still reaches
    a certified optimum: the start changes the path, not the answer."""
    problems = [(p, m) for p, m in corpus if m["preset"] == "fine"][::8]
    for problem, meta in problems:
        cold = solve(problem, backend="activeset")
        rng = np.random.default_rng(0)
        warm = solve(problem, backend="activeset", x0=cold.x + 0.01 * rng.standard_normal(problem.n))
        assert all(c.ok for c in certify(problem, warm.x)), meta
        np.testing.assert_allclose(warm.violation_norms, cold.violation_norms, rtol=1e-6, atol=1e-8)


def _recorded(name: str):
    """A recorded MPC problem of ``tests/data`` (its stack and the MPC's carried answer ``x0``)
    as ``(LexProblem, the npz's arrays)``; levels named as recorded, else by index."""
    data = np.load(os.path.join(os.path.dirname(__file__), "data", name))
    names = ([str(n) for n in data["names"]] if "names" in data.files
             else [f"level {i}" for i in range(len(data["bp"]))])
    problem = LexProblem.from_stacked(data["A"], data["lower"], data["upper"], data["weights"],
                                      data["bp"], names)
    return problem, data


def _warm_cycle_problem():
    """A `fine` MPC_TTD problem recorded from results/fine's scenario z24-p0.150-v0.000-k0035,
    with the MPC's carried answer as x0, on which the method with Bland's rule after 3 zero
    steps (until 2026-12-23) cycled to its iteration cap from x0."""
    return _recorded("activeset_warm_cycle.npz")


def test_activeset_solves_the_recorded_warm_cycle_from_its_warm_start() -> None:
    """With the bands' widening before Bland's rule (``BLAND_AFTER``), the recorded cycle is
    gone: from the carried answer the kernel itself succeeds, without the restart, and the
    answer is certified."""
    from baselines.lexls import activeset_, sequential_

    problem, data = _warm_cycle_problem()
    assert sequential_.merged_attempt(problem, 1e-10, sequential_.OPTIONS["widen"]) is None
    sol = solve(problem, backend="activeset", x0=data["x0"], merged_first=False)
    assert not sol.extras["restarted"]
    assert all(c.ok for c in certify(problem, sol.x))
    assert sum(sol.extras["level_iterations"]) < 1000  # the cap from x0 was 2050 a level


def test_activeset_restarts_from_zero_where_its_warm_start_fails(monkeypatch) -> None:
    """Where the kernel fails from the warm start (its iteration cap), the backend solves the
    problem once more from 0 and says so; that answer is certified, and a failure from 0 too
    raises SolverError naming the level."""
    from baselines.lexls import SolverError, activeset_

    problem, data = _warm_cycle_problem()
    real = activeset_._compiled()
    calls = []

    class CapFromWarmStart:  # the real kernel, except that it "cycles" from any start but 0
        OK, MAX_ITER, STOPPED = real.OK, real.MAX_ITER, real.STOPPED

        @staticmethod
        def solve(*args):
            calls.append(bool(np.any(args[5])))
            x, code, at, iters, widened = real.solve(*args)
            if np.any(args[5]):
                return x, real.MAX_ITER, 3, iters, widened
            return x, code, at, iters, widened

    monkeypatch.setattr(activeset_, "_compiled", lambda: CapFromWarmStart)
    sol = solve(problem, backend="activeset", x0=data["x0"], merged_first=False)
    assert calls == [True, False] and sol.extras["restarted"]
    assert all(c.ok for c in certify(problem, sol.x))

    class CapAlways(CapFromWarmStart):
        @staticmethod
        def solve(*args):
            x, _code, _at, iters, widened = real.solve(*args)
            return x, real.MAX_ITER, 3, iters, widened

    monkeypatch.setattr(activeset_, "_compiled", lambda: CapAlways)
    with pytest.raises(SolverError, match=r"iteration cap at level 3 \('collision@3'\)"):
        solve(problem, backend="activeset", x0=data["x0"], merged_first=False)


def test_activeset_rejects_bad_options_by_name(corpus) -> None:
    from baselines.lexls import ProblemError

    problem = corpus[0][0]
    with pytest.raises(ProblemError, match=r"max_iter=0 must be an int >= 1"):
        solve(problem, backend="activeset", max_iter=0)
    with pytest.raises(ProblemError, match=r"rcond=-1.0 must be a finite number >= 0"):
        solve(problem, backend="activeset", rcond=-1.0)


def test_activeset_rejects_a_bad_stop_above_by_name(corpus) -> None:
    from baselines.lexls import ProblemError

    problem = corpus[0][0]
    for bad in (-1.0, float("nan"), "1e-3", True, None):
        with pytest.raises(ProblemError, match=r"option stop_above=.* must be a number >= 0"):
            solve(problem, backend="activeset", stop_above=bad)


def test_activeset_stop_above_ends_the_solve_at_an_unmet_first_level(corpus) -> None:
    """Where the first level's optimum violates a row by more than ``stop_above`` the answer is
    that level's optimum, status "stopped", whose worst first-level violation is the full
    solve's (every optimum of a level has the same violations); elsewhere the option changes
    nothing, bit for bit. The MPC passes its acceptance tolerance (1 mm) and discards such
    answers anyway."""
    stopped = kept = 0
    for problem, meta in corpus:
        full = solve(problem, backend="activeset", merged_first=False)
        worst = float(np.abs(full.violations[0]).max(initial=0.0))
        for tol in (1e-3, worst * 0.5, worst * 2.0 + 1e-12):
            sol = solve(problem, backend="activeset", merged_first=False, stop_above=tol)
            if worst > tol * (1.0 + 1e-6) + 1e-9:
                assert sol.status == "stopped", meta
                assert sol.extras["level_iterations"][1:] == (0,) * (len(problem) - 1), meta
                # the worst violation, what the MPC's acceptance reads, to rounding; the level's
                # cost to its solve's own accuracy (on `paper` the lower levels move within the
                # rounding-size room level 0 leaves, by up to 2.2e-6 of its cost)
                assert abs(float(np.abs(sol.violations[0]).max()) - worst) <= 1e-11, meta
                assert sol.violation_norms[0] <= full.violation_norms[0] * (1 + 1e-5) + 1e-12, meta
                stopped += 1
            elif worst < tol * (1.0 - 1e-6) - 1e-9:
                assert sol.status == "optimal", meta
                assert np.array_equal(sol.x, full.x), meta
                kept += 1
    assert stopped >= 40 and kept >= 100, (stopped, kept)


def _regressions() -> list[tuple[LexProblem, np.ndarray, dict]]:
    """`paper` problems (with the MPC's warm start) on which the activeset kernel of 3fca448
    reached its iteration cap: recorded from the full `paper` protocol, where that happened on
    183 of 67 253 steps (the safety net then ran)."""
    data = np.load(os.path.join(os.path.dirname(__file__), "data", "activeset_regressions.npz"))
    out = []
    i = 0
    while f"A_{i}" in data:
        meta = json.loads(str(data[f"meta_{i}"]))
        problem = LexProblem.from_stacked(data[f"A_{i}"], data[f"lower_{i}"], data[f"upper_{i}"],
                                          data[f"weights_{i}"], data[f"bp_{i}"], meta["levels"])
        out.append((problem, data[f"x0_{i}"], meta))
        i += 1
    return out


@pytest.mark.slow  # ~5 s: kept out of the fast subset (-m 'not slow'), in the full suite
def test_activeset_solves_the_paper_steps_that_once_reached_its_iteration_cap() -> None:
    """Two kernel defects, each seen on these problems: a blocking row dependent on the working
    rows while the updated null space had drifted from their basis (the same tiny step to the
    cap), and a Cholesky step through pivots below the rank cut (steps 1e11 long)."""
    cases = _regressions()
    assert len(cases) == 4
    for problem, x0, meta in cases:
        sol = solve(problem, backend="activeset", x0=x0)
        assert np.all(np.isfinite(sol.x)) and not sol.extras["merged"], meta
        # the first level at its optimum (nothing above it: the certificate's level 0 is exact)
        assert certify(problem, sol.x)[0].ok, meta


def test_activeset_solves_the_recorded_tiny_step_cycle() -> None:
    """A `fine` problem recorded from results/rl/heldout_activeset (ppo_grid,
    z32-p0.150-v0.050-k0018, the one step of its 1 117 186 that needed the retry backend at
    9fe6e0e): at `collision@15` the kernel cycled through 12 blocking steps at one degenerate
    vertex, 11 of them of zero length and one of 2.75e-17, which reset the count of zero-length
    steps, so neither the widening (after 20) nor Bland's rule (after 50) came and the kernel
    reached its iteration cap (971 iterations) from the MPC's carried answer and from 0. Steps
    that do not move ``x`` beyond rounding now count as zero-length: the widening breaks the
    cycle (52 iterations at that level)."""
    problem, data = _recorded("activeset_tiny_step_cycle.npz")
    for x0 in (data["x0"], None):
        sol = solve(problem, backend="activeset", x0=x0, merged_first=False)
        assert not sol.extras["restarted"] and sol.extras["widened"] > 0
        assert sol.extras["level_iterations"][15] < 200
        assert all(c.ok for c in certify(problem, sol.x))


def test_merged_qp_compiled_call_keeps_the_wrappers_bits(corpus, monkeypatch) -> None:
    """On every recorded MPC problem the merged QP (rows gathered and quadprog's routine called
    in compiled code) gives the bits that gathering with NumPy and calling solve_qp gives, or is
    infeasible on the same problems."""
    from baselines.lexls import sequential_

    compiled = [sequential_.merged_attempt(p, 1e-10, 1e-12) for p, _m in corpus]
    monkeypatch.setattr(sequential_, "_KERNEL", [None, None])
    wrapped = [sequential_.merged_attempt(p, 1e-10, 1e-12) for p, _m in corpus]
    assert sum(x is not None for x in compiled) > 40
    for a, b in zip(compiled, wrapped, strict=True):
        assert (a is None) == (b is None)
        if a is not None:
            assert a.tobytes() == b.tobytes()
