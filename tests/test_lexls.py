"""Tests of baselines.lexls: hand-solved hierarchies, backend agreement, input errors."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.lexls import (
    BackendNotFound,
    Level,
    LexError,
    LexProblem,
    ProblemError,
    SolverError,
    backends,
    solve,
)
from baselines.lexls.check import level_optimum
from baselines.lexls.generate import mpc_like
from ttd_gym.errors import TTDGymError

BACKENDS = ["activeset", "sequential", "daqp", "cascade", "cascade-retry"]  # the last: the MPC's retry settings


def _solve(p: LexProblem, backend: str):
    if backend == "cascade-retry":
        from baselines.mpc.controller import RETRY_OPTIONS

        s = solve(p, "cascade", **RETRY_OPTIONS)
        assert s.extras["polished"] == []
        return s
    return solve(p, backend)


RTOL, ATOL = 1e-6, 1e-8  # agreement of per-level violation norms: |a-b| <= RTOL*|b| + ATOL


# ---------------------------------------------------------------- hand-solved hierarchies
@pytest.mark.parametrize("backend", BACKENDS)
def test_conflicting_levels(backend: str) -> None:
    # x0 <= 1 first; then x0 >= 2 and x1 = 3: level 1 keeps x0 = 1, x1 = 3, cost 1
    p = LexProblem((Level.inequality([[1.0, 0.0]], [1.0], name="cap"),
                    Level([[1.0, 0.0], [0.0, 1.0]], [2.0, 3.0], [np.inf, 3.0], name="want")))
    s = _solve(p, backend)
    np.testing.assert_allclose(s.x, [1.0, 3.0], atol=1e-6)
    np.testing.assert_allclose(s.violation_norms, [0.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(s.violations[1], [-1.0, 0.0], atol=1e-6)
    assert s.backend == backend.split("-")[0] and s.status == "optimal"


@pytest.mark.parametrize("backend", BACKENDS)
def test_equality_levels_and_min_norm(backend: str) -> None:
    # x0 + x1 = 2 then nothing: min-norm tie-break gives (1, 1)
    p = LexProblem((Level.equality([[1.0, 1.0]], [2.0]),))
    np.testing.assert_allclose(_solve(p, backend).x, [1.0, 1.0], atol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_weighted_last_level(backend: str) -> None:
    # min (x - 0)^2 + (3 (x - 10))^2  ->  x = 90 / 10 = 9
    p = LexProblem((Level.inequality([[1.0]], [100.0]),
                    Level.equality([[1.0], [1.0]], [0.0, 10.0], weights=[1.0, 3.0])))
    s = _solve(p, backend)
    np.testing.assert_allclose(s.x, [9.0], atol=1e-6)
    np.testing.assert_allclose(s.violation_norms[1], 81.0 + 9.0 * 1.0, rtol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_rows_of_very_different_norms(backend: str) -> None:
    # min x^2 + (100 x - 100)^2  ->  x = 1e4 / (1 + 1e4); DAQP's row normalisation would give 0.5
    p = LexProblem((Level.equality([[1.0], [100.0]], [0.0, 100.0]),))
    np.testing.assert_allclose(_solve(p, backend).x, [1e4 / (1 + 1e4)], rtol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_infeasible_first_level(backend: str) -> None:
    # x = 0 and x = 2 conflict: LS gives x = 1 (cost 2); then x <= 0.5 cannot move it
    p = LexProblem((Level.equality([[1.0], [1.0]], [0.0, 2.0]),
                    Level.inequality([[1.0]], [0.5])))
    s = _solve(p, backend)
    np.testing.assert_allclose(s.x, [1.0], atol=1e-5)
    np.testing.assert_allclose(s.violation_norms, [2.0, 0.25], rtol=1e-5)


def test_violations_are_recomputed_from_x() -> None:
    p = mpc_like(np.random.default_rng(3), n=12, m_total=80, n_levels=5)
    s = solve(p)
    # bit for bit what make_solution documents: one product over the problem's stack at x
    A, lower, upper, _w, bp = p.stacked()
    ax = A @ s.x
    stacked = ax - np.clip(ax, lower, upper)
    np.testing.assert_array_equal(np.concatenate(s.violations), stacked)
    for lev, v, nv in zip(p.levels, s.violations, s.violation_norms):
        # and each level's own product at x to its rounding: NumPy does not promise the same
        # bits for a product over a block of rows as over the whole stack (on CPUs where it
        # dispatches its own AVX2 / AVX-512 loops they differ by an ulp; docs/evaluation.md)
        bound = 4 * np.finfo(float).eps * (np.abs(lev.A) @ np.abs(s.x))
        assert np.all(np.abs(v - lev.violation(s.x)) <= bound)
        assert nv == pytest.approx(lev.cost(s.x), rel=1e-12, abs=1e-300)


# ---------------------------------------------------------------- random agreement
def _agree(p: LexProblem) -> tuple[float, float]:
    d, c = solve(p, "daqp"), solve(p, "cascade")
    err = np.abs(d.violation_norms - c.violation_norms) - (RTOL * np.abs(c.violation_norms) + ATOL)
    return float(err.max()), float(np.max(np.abs(d.x - c.x)) / (1 + np.max(np.abs(c.x))))


@pytest.mark.parametrize("seed", range(5))
def test_small_random_hierarchies_agree(seed: int) -> None:
    p = mpc_like(np.random.default_rng(seed), n=10, m_total=60, n_levels=5)
    err, dx = _agree(p)
    assert err <= 0.0 and dx <= 1e-5


@pytest.mark.parametrize("backend, seed", [("daqp", s) for s in range(3)]
                         + [("cascade", s) for s in range(6)] + [("sequential", s) for s in range(6)]
                         + [("activeset", s) for s in range(6)])
def test_mpc_size_every_level_optimal_given_upper_levels(backend: str, seed: int) -> None:
    # lexicographic optimality certificate: no level can be improved without changing the levels
    # above it (an exact QP per level); DAQP's early stop or a biased cascade would fail it
    p = mpc_like(np.random.default_rng(100 + seed))
    # (activeset: its own method, not the sequential backend's merged QP)
    s = solve(p, backend, **({"merged_first": False} if backend == "activeset" else {}))
    for k, lev in enumerate(p.levels):
        best = level_optimum(p, np.array(s.x), k)
        assert s.violation_norms[k] <= best + RTOL * abs(best) + 1e-9, (k, s.violation_norms[k], best)


@pytest.mark.parametrize("seed", range(6))
def test_mpc_size_backends_agree_on_top_levels(seed: int) -> None:
    # both backends agree (RTOL/ATOL) on the levels above the first one where either leaves
    # the optimum set of level 0 (MPC's hard level): level 0 always, and x to 1e-3
    p = mpc_like(np.random.default_rng(200 + seed))
    d, c = solve(p, "daqp"), solve(p, "cascade")
    assert abs(d.violation_norms[0] - c.violation_norms[0]) <= RTOL * abs(c.violation_norms[0]) + ATOL
    assert np.max(np.abs(d.x - c.x)) / (1 + np.max(np.abs(c.x))) <= 1e-3


@pytest.mark.benchmark
def test_mpc_size_hierarchies_certified() -> None:
    """The default backend's answer is optimal on every level of 200 MPC-size hierarchies, level
    by level given the levels above (``certify``), wherever the certificate's own QP can be
    solved (it fails on the last level of 2 of them). ~3 min. This replaced a comparison with the
    reference cascade, which the certificate shows above a level's optimum on some of these
    (problems 28 and 47, 2e-6 to 1e-4 relative), and with DAQP, whose hierarchical call stops
    at a level on some (exit flag 3, docs/solver.md)."""
    from baselines.lexls.check import certify

    rng = np.random.default_rng(2023)
    above: list[tuple[int, int, str]] = []
    no_certificate = 0
    levels = 0
    for k in range(200):
        p = mpc_like(rng)
        for c in certify(p, solve(p, "activeset").x):
            levels += 1
            if c.optimum is None:
                no_certificate += 1
            elif not c.ok:
                above.append((k, c.level, c.reason))
    assert not above, f"{len(above)} levels above their optimum: {above[:5]}"
    # (a certificate that fails everywhere would make the check above empty)
    assert no_certificate <= 0.01 * levels, f"the certificate failed on {no_certificate} of {levels} levels"


def test_face_point_is_the_exact_optimum_of_the_face_closest_to_x() -> None:
    from baselines.lexls.cascade_ import _face_point

    E = np.array([[1.0, 1.0, 0.0]])
    # least squares (x0 - 1)^2 + (x1 - 2)^2 on x0 + x1 = 1, x2 free: (0, 1, x2), x2 kept from x
    y = _face_point(np.array([5.0, 5.0, 7.0]), E, np.array([1.0]), np.eye(3)[:2],
                    np.array([1.0, 2.0]), np.ones(2), 1e-11)
    np.testing.assert_allclose(y, [0.0, 1.0, 7.0], atol=1e-14)
    # weights: (x0 - 1)^2 + 9 (x1 - 2)^2 on x0 = 1 - x1: d/dx1 [x1^2 + 9 (x1 - 2)^2] = 0
    # -> x1 = 1.8, x0 = -0.8
    y = _face_point(np.zeros(3), E, np.array([1.0]), np.eye(3)[:2], np.array([1.0, 2.0]),
                    np.array([1.0, 3.0]), 1e-11)
    np.testing.assert_allclose(y, [-0.8, 1.8, 0.0], atol=1e-14)
    # no least-squares rows: the projection of x onto the face
    y = _face_point(np.array([3.0, 1.0, 2.0]), E, np.array([1.0]), np.zeros((0, 3)), np.zeros(0),
                    np.zeros(0), 1e-11)
    np.testing.assert_allclose(y, [1.5, -0.5, 2.0], atol=1e-14)


def test_cascade_polish_is_reported_and_can_be_turned_off() -> None:
    p = mpc_like(np.random.default_rng(7), n=12, m_total=80, n_levels=5)
    on, off = solve(p, "cascade"), solve(p, "cascade", polish=False)
    solved = len(p) - len(on.extras["skipped_levels"])
    assert len(on.extras["polished"]) == solved + 1 and any(on.extras["polished"])
    assert off.extras["polished"] == []
    np.testing.assert_allclose(on.violation_norms, off.violation_norms, rtol=1e-6, atol=1e-8)


# ---------------------------------------------------------------- errors
def test_error_hierarchy() -> None:
    assert not issubclass(LexError, TTDGymError)  # the solver's own root
    import ast
    import pathlib

    import baselines.lexls as lexls_package

    for path in pathlib.Path(lexls_package.__file__).parent.glob("*.py"):
        tree = ast.parse(path.read_text())
        imported = [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
        imported += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        assert not any(m.split(".")[0] in ("ttd_gym", "evaluation", "agents") for m in imported), path
    assert issubclass(ProblemError, ValueError) and issubclass(BackendNotFound, ValueError)
    assert issubclass(SolverError, RuntimeError)


@pytest.mark.parametrize("kwargs, match", [
    ({"A": [[1.0, np.nan]], "lower": [0.0], "upper": [1.0]}, r"row 0: A\[0, 1\] = nan"),
    ({"A": [[np.inf]], "lower": [0.0], "upper": [1.0]}, r"A\[0, 0\] = inf"),
    ({"A": [[1.0], [1.0]], "lower": [0.0], "upper": [1.0, 1.0]}, r"lower has shape \(1,\)"),
    ({"A": [[1.0]], "lower": [np.nan], "upper": [1.0]}, r"lower\[0\] is NaN"),
    ({"A": [[1.0], [1.0]], "lower": [0.0, 2.0], "upper": [1.0, 1.0]}, r"row 1: lower\[1\] = 2.0 > upper"),
    ({"A": [[1.0]], "lower": [-np.inf], "upper": [-np.inf]}, r"upper\[0\] = -inf"),
    ({"A": [[1.0]], "lower": [np.inf], "upper": [np.inf]}, r"lower\[0\] = \+inf"),
    ({"A": [[1.0]], "lower": [0.0], "upper": [1.0], "weights": [0.0]}, r"weights\[0\] = 0.0"),
    ({"A": [[1.0]], "lower": [0.0], "upper": [1.0], "weights": [np.inf]}, r"weights\[0\] = inf"),
    ({"A": [1.0, 2.0], "lower": [0.0], "upper": [1.0]}, r"must be 2-D"),
])
def test_malformed_level(kwargs: dict, match: str) -> None:
    with pytest.raises(ProblemError, match=match):
        Level(name="bad", **kwargs)


def test_messages_name_level_index_and_name() -> None:
    good = Level.equality([[1.0, 0.0]], [0.0], name="top")
    bad = Level.equality([[1.0, 0.0]], [0.0], name="low")
    with pytest.raises(ProblemError, match=r"level 1 \('wide'\): A has 3 columns.*n = 2"):
        LexProblem((good, Level.equality([[1.0, 0.0, 0.0]], [0.0], name="wide")))
    with pytest.raises(ProblemError, match="at least one level"):
        LexProblem(())
    with pytest.raises(ProblemError, match=r"level 1: expected a Level"):
        LexProblem((good, "x"))  # type: ignore[arg-type]
    assert LexProblem((good, bad)).levels[1]._index == 1


def test_backend_not_found_lists_and_suggests() -> None:
    p = LexProblem((Level.equality([[1.0]], [0.0]),))
    with pytest.raises(BackendNotFound, match=r"'daqq'.*\['sequential', 'daqp', 'cascade', 'activeset'\].*did you mean 'daqp'"):
        solve(p, "daqq")
    assert backends() == ("sequential", "daqp", "cascade", "activeset")


def test_unknown_option_and_bad_x0() -> None:
    p = LexProblem((Level.equality([[1.0]], [0.0]),))
    with pytest.raises(ProblemError, match=r"unknown option 'max_iters'.*did you mean 'max_iter'"):
        solve(p, "cascade", max_iters=3)
    with pytest.raises(ProblemError, match=r"x0 must be .*\(1,\)"):
        solve(p, x0=[0.0, 1.0])


def test_solver_failure_is_raised_not_returned() -> None:
    p = LexProblem((Level.equality([[1.0], [1.0]], [0.0, 2.0]), Level.inequality([[1.0]], [0.5])))
    with pytest.raises(SolverError, match="proxqp failed"):
        solve(p, "cascade", qp_solver="proxqp", max_iter=1, eps_abs=1e-14)
    with pytest.raises(SolverError, match="daqp failed: exit flag"):
        solve(mpc_like(np.random.default_rng(0)), "daqp", iter_limit=2)
    # daqp 0.11 reports a level's iteration limit as exit flag 3 (only a prefix solved)
    with pytest.raises(SolverError, match=r"exit flag 3 \(a level failed"):
        solve(mpc_like(np.random.default_rng(0)), "daqp", iter_limit=50)


def test_trusted_level_is_the_validated_level() -> None:
    p = mpc_like(np.random.default_rng(7), n=12, m_total=80, n_levels=5)
    levels = tuple(Level.trusted(lev.A.copy(), lev.lower.copy(), lev.upper.copy(), lev.weights.copy(),
                                 lev.name, k) for k, lev in enumerate(p.levels))
    q = LexProblem.trusted(levels)
    for a, b in zip(p.levels, q.levels, strict=True):
        for field_name in ("A", "lower", "upper", "weights"):
            np.testing.assert_array_equal(getattr(a, field_name), getattr(b, field_name))
            assert not getattr(b, field_name).flags.writeable
        assert (a.name, a._index) == (b.name, b._index)
    np.testing.assert_array_equal(solve(p).x, solve(q).x)


def test_trusted_stack_problem_is_the_problem_of_its_levels() -> None:
    """LexProblem.trusted_stack (the MPC's build: a stack and names, the levels made on first
    use) is the problem of those levels: the same n, m, length, stack, level rows and levels,
    the same answers from every backend, also after a pickle round trip."""
    import pickle

    p = mpc_like(np.random.default_rng(8), n=10, m_total=60, n_levels=4)
    stacked = tuple(arr.copy() for arr in p.stacked())
    names = tuple(lev.name for lev in p.levels)
    q = LexProblem.trusted_stack(stacked, names)
    assert "levels" not in q.__dict__  # not made yet
    assert (q.n, q.m, len(q)) == (p.n, p.m, len(p))
    for k, lev in enumerate(p.levels):
        for got, want in zip(q.level_rows(k), (lev.A, lev.lower, lev.upper, lev.weights), strict=True):
            assert got.tobytes() == want.tobytes() and not got.flags.writeable
    for backend in ("activeset", "sequential"):
        assert solve(q, backend=backend).x.tobytes() == solve(p, backend=backend).x.tobytes()
    r = pickle.loads(pickle.dumps(q))
    for problem in (q, r):
        assert len(problem.levels) == len(p.levels)
        for a, b in zip(p.levels, problem.levels, strict=True):
            for field_name in ("A", "lower", "upper", "weights"):
                assert getattr(a, field_name).tobytes() == getattr(b, field_name).tobytes()
            assert (a.name, a._index) == (b.name, b._index)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        q.nope  # noqa: B018


def test_merged_attempt_is_the_sequential_backends_first_qp() -> None:
    """merged_attempt (its first QP written out for x = 0, nothing kept) gives the bits of the
    sequential backend's answer wherever that QP is feasible, on problems with equality,
    one-sided and two-sided rows; with no variables it checks the one point x = 0."""
    from baselines.lexls.sequential_ import OPTIONS, merged_attempt

    rng = np.random.default_rng(100)
    feasible = 0
    for trial in range(12):
        n = 10
        x_star = rng.normal(size=n)
        levels = []
        for k in range(3):  # equality, one-sided and two-sided rows, all met at x_star
            A = rng.normal(size=(6, n))
            ax = A @ x_star
            lower = ax - rng.uniform(0.0, 1.0, 6)
            upper = ax + rng.uniform(0.0, 1.0, 6)
            lower[0] = upper[0] = ax[0]  # an equality row
            lower[1], upper[2] = -np.inf, np.inf  # one-sided rows
            if trial % 3 == 2 and k == 2:  # a level that contradicts level 0's equality row
                A[3], lower[3], upper[3] = levels[0].A[0], ax[0] + 1.0, ax[0] + 2.0
            levels.append(Level(A, lower, upper, name=f"hard{k}"))
        levels.append(Level.equality(rng.normal(size=(12, n)), rng.normal(size=12),
                                     weights=rng.uniform(0.5, 2.0, 12), name="objective"))
        p = LexProblem(tuple(levels))
        x = merged_attempt(p, OPTIONS["reg"], OPTIONS["widen"])
        if x is not None:
            feasible += 1
            assert x.tobytes() == solve(p, backend="sequential").x.tobytes()
    assert feasible == 8  # the 4 contradictory hierarchies are not the merged QP's
    empty = np.zeros((1, 0))
    ok = LexProblem((Level(empty, [-1.0], [1.0]), Level(empty, [0.0], [0.0])))
    assert merged_attempt(ok, 1e-10, 1e-12).shape == (0,)
    bad = LexProblem((Level(empty, [1.0], [2.0]), Level(empty, [0.0], [0.0])))
    assert merged_attempt(bad, 1e-10, 1e-12) is None  # 0 x = 0 outside [1, 2]
    assert solve(ok, backend="activeset").x.shape == (0,)


def test_level_rows_and_trusted_stack_reject_bad_arguments() -> None:
    p = mpc_like(np.random.default_rng(9), n=8, m_total=40, n_levels=3)
    q = LexProblem.trusted_stack(tuple(a.copy() for a in p.stacked()), tuple(lev.name for lev in p.levels))
    for problem in (p, q):
        last = problem.level_rows(-1)
        assert last[0].tobytes() == p.levels[-1].A.tobytes()
        for k in (3, -4, 1.0, True):
            with pytest.raises(ProblemError, match="level index"):
                problem.level_rows(k)
    with pytest.raises(ProblemError, match="2 names for 3 levels"):
        LexProblem.trusted_stack(tuple(a.copy() for a in p.stacked()), ("a", "b"))
    with pytest.raises(ProblemError, match="option rank_tol"):
        solve(p, backend="activeset", rank_tol=10**400)


def test_mpc_build_with_a_non_finite_state_names_the_row() -> None:
    from baselines.strategies import mpc_ttd
    from ttd_gym.config import RobotConfig, preset
    from ttd_gym.robot.plant import Plant
    from ttd_gym.zones import DangerZones

    ctrl = mpc_ttd()
    ctrl.configure(RobotConfig(), preset("fine"))
    state = Plant(RobotConfig(), preset("fine")).initial_state()
    bad = type(state)(**{**state.__dict__, "com": np.full_like(state.com, np.nan)}) if hasattr(state, "__dict__") else None
    if bad is None:
        pytest.skip("RobotState is not a plain dataclass")
    with pytest.raises(ProblemError, match="not finite|NaN"):
        ctrl.build(bad, DangerZones.empty(0.0), np.array([0.5, 0.0]))


@pytest.mark.parametrize("backend", ["activeset", "sequential"])
def test_a_problem_with_its_own_stack_solves_to_the_same_bits(backend) -> None:
    """LexProblem.trusted(levels, stacked): the solvers and the solution's violations reuse the
    given stack; the answer is the one of the same levels without it, bit for bit."""
    p = mpc_like(np.random.default_rng(11), n=12, m_total=80, n_levels=5)
    A, lo, up, w, bp = p.stacked()
    starts = [0, *bp.tolist()]
    for arr in (A, lo, up, w):
        arr.setflags(write=False)
    levels = tuple(Level.trusted_views(A[a:b], lo[a:b], up[a:b], w[a:b], lev.name, k)
                   for k, (lev, a, b) in enumerate(zip(p.levels, starts[:-1], starts[1:], strict=True)))
    q = LexProblem.trusted(levels, (A, lo, up, w, bp))
    assert q.stacked()[0] is A and not q.stacked()[4].flags.writeable
    sp, sq = solve(p, backend), solve(q, backend)
    assert sp.x.tobytes() == sq.x.tobytes()
    assert sp.violation_norms.tobytes() == sq.violation_norms.tobytes()
    for vp, vq in zip(sp.violations, sq.violations, strict=True):
        assert vp.tobytes() == vq.tobytes()


def test_near_null_finds_a_direction_the_upper_level_fixes_only_weakly() -> None:
    """Two equality rows 1e-8 apart in angle fix (x0, x1) only weakly along their difference:
    near_null reports that direction (relative singular value ~7e-9, carried by x1) above the
    level below; two orthogonal rows fix both variables clearly, and nothing is reported."""
    from baselines.lexls.check import NEAR_NULL, near_null

    weak = LexProblem((Level.equality([[1.0, 0.0], [1.0, 1e-8]], [1.0, 1.0], name="hard"),
                       Level.equality([[0.0, 1.0]], [5.0], name="want")))
    x = solve(weak).x
    dirs = near_null(weak, x, 1)
    assert len(dirs) == 1
    assert NEAR_NULL[0] < dirs[0].sigma < NEAR_NULL[1]
    assert abs(dirs[0].sigma - 1e-8 / 2) < 1e-9
    assert dirs[0].variables[0] == 1
    clear = LexProblem((Level.equality([[1.0, 0.0], [0.0, 1.0]], [1.0, 1.0], name="hard"),
                        Level.equality([[1.0, 1.0]], [5.0], name="want")))
    assert near_null(clear, solve(clear).x, 1) == ()
    assert near_null(clear, solve(clear).x, 0) == ()  # no level above the first
    with pytest.raises(ProblemError, match="level index"):
        near_null(clear, np.zeros(2), 2)


def test_certify_says_why_a_level_is_not_certified() -> None:
    """A point above a level's optimum gets a reason naming its cost, its optimum and the
    tolerance; a certified level gets none."""
    from baselines.lexls.check import certify

    problem = LexProblem((Level.equality([[1.0, 0.0]], [1.0], name="hard"),
                          Level.equality([[0.0, 1.0]], [2.0], name="want")))
    good = certify(problem, np.array([1.0, 2.0]))
    assert all(c.ok and c.reason == "" for c in good)
    bad = certify(problem, np.array([1.0, 2.5]))
    assert bad[0].ok and not bad[1].ok
    assert "above its optimum" in bad[1].reason and "allowed: 1e-06 relative" in bad[1].reason
    assert "ill-determined" not in bad[1].reason


def _line_min_sorted(axl, sl, lo, up, w2, c0, c1, a_hi, dphi):
    """The activeset kernel's exact line search written in plain Python (a sort of every
    breakpoint, then the binary search over them): the reference a rewrite of the compiled one
    must equal bit for bit."""
    bps = []
    for i in range(axl.size):
        if sl[i] != 0.0:
            for bound in (lo[i], up[i]):
                if np.isfinite(bound):
                    t_b = (bound - axl[i]) / sl[i]
                    if 0.0 < t_b < a_hi:
                        bps.append(t_b)
    if np.isfinite(a_hi):
        bps.append(a_hi)
    bps = np.sort(np.array(bps, dtype=np.float64))
    nb = bps.size
    j0, j1 = 0, nb
    while j0 < j1:
        mid = (j0 + j1) // 2
        if dphi(bps[mid], axl, sl, lo, up, w2, c0, c1) >= 0.0:
            j1 = mid
        else:
            j0 = mid + 1
    left = bps[j0 - 1] if j0 > 0 else 0.0
    d_left = dphi(left, axl, sl, lo, up, w2, c0, c1)
    if j0 < nb:
        right = bps[j0]
        d_right = dphi(right, axl, sl, lo, up, w2, c0, c1)
        if d_right <= d_left:
            return right
        return min(max(left - d_left * (right - left) / (d_right - d_left), left), right)
    if np.isfinite(a_hi):
        return a_hi
    slope = dphi(left + 1.0, axl, sl, lo, up, w2, c0, c1) - d_left
    return left - d_left / slope if slope > 0.0 else left


def test_activeset_line_search_is_the_sorted_binary_search_bit_for_bit():
    """The kernel's exact line search gives the plain sorted binary search's step, bit for bit, on
    random levels (one- and two-sided rows, equalities, rows the step does not move, ties, a cap
    or none, few and many rows): a rewrite for speed must keep every result (a partition-based
    search, no sort, was tried on 2026-12-23 and passed this, but was slower: docs/solver.md).
    The kernel's search since 2026-12-24 (the last breakpoint, then the ``LINE_PROBES``
    smallest, then a sort of the rest) takes each of its paths here: the minimum past the last
    breakpoint (139 of the 400 trials), at breakpoint 0 (109) or another probed one (98), beyond
    the probes (45), no breakpoint at all (9)."""
    from baselines.lexls import _activeset_kernel as kern

    rng = np.random.default_rng(7)
    for trial in range(400):
        m = int(rng.choice([1, 2, 5, 6, 40, 150, 360]))
        axl = rng.normal(size=m)
        sl = rng.normal(size=m)
        sl[rng.random(m) < 0.1] = 0.0
        lo = axl + rng.normal(scale=0.5, size=m)
        up = lo + np.abs(rng.normal(size=m))
        lo[rng.random(m) < 0.2] = -np.inf
        up[rng.random(m) < 0.2] = np.inf
        eq = rng.random(m) < 0.15
        up[eq] = lo[eq] = np.where(np.isfinite(lo[eq]), lo[eq], 0.3)
        if trial % 7 == 0:  # ties: breakpoints at the same step
            lo[: m // 2] = axl[: m // 2] - sl[: m // 2]
        w2 = rng.uniform(0.1, 4.0, size=m)
        # a descent direction at alpha = 0 (the kernel only searches along one): the minimum-norm
        # term's c0 makes the derivative at 0 negative where the rows alone do not
        c1 = float(rng.choice([0.0, 1e-3]))
        d0 = kern._dphi(0.0, axl, sl, lo, up, w2, 0.0, c1)
        c0 = min(0.0, -abs(d0) - 1.0) if d0 >= 0.0 else 0.0
        a_hi = float(rng.choice([np.inf, 0.5, 2.0, 1e-3]))
        got = kern._line_min(axl, sl, lo, up, w2, c0, c1, a_hi)
        want = _line_min_sorted(axl, sl, lo, up, w2, c0, c1, a_hi, kern._dphi)
        assert np.float64(got).tobytes() == np.float64(want).tobytes(), (trial, got, want)


def test_compiled_quadprog_call_is_solve_qp_bit_for_bit() -> None:
    """The merged QP's and the sequential backend's quadprog call without its Python wrapper
    (baselines.lexls._quadprog_kernel: the same routine on the same inputs) returns solve_qp's
    bits: x and the multipliers, on QPs with equality, inequality and no rows; the same errors on
    inconsistent rows and on a cost that is not positive definite."""
    import quadprog

    from baselines.lexls import _quadprog_kernel as kernel
    from baselines.lexls.sequential_ import _Infeasible, _qp

    fn = kernel.routine()
    assert fn is not None  # (the pinned quadprog is a verified version)
    rng = np.random.default_rng(7)
    for trial in range(40):
        n, m = int(rng.integers(2, 12)), int(rng.integers(0, 30))
        M = rng.normal(size=(n + 3, n))
        P = M.T @ M + 0.1 * np.eye(n)
        q = rng.normal(size=n)
        C = rng.normal(size=(m, n))
        b = rng.normal(size=m) - (1.0 if trial % 4 else -3.0)  # some trials infeasible
        meq = int(rng.integers(0, min(m, n) + 1)) if m else 0
        try:
            z, _f, _xu, _it, lag, _act = (quadprog.solve_qp(P, -q, C.T, b, meq) if m
                                          else quadprog.solve_qp(P, -q))
            want = (z, lag[meq:])
        except ValueError as exc:
            assert "inconsistent" in str(exc)
            want = None
        if want is None:
            with pytest.raises(_Infeasible):
                _qp(P, q, C, b, meq)
            code, _x, _lag = kernel.solve(fn, P, -q, C, b, meq)
            assert code == kernel.INCONSISTENT
        else:
            got = _qp(P, q, C, b, meq)
            assert got[0].tobytes() == want[0].tobytes() and got[1].tobytes() == want[1].tobytes()
    with pytest.raises(SolverError, match="not positive definite"):
        _qp(-np.eye(3), np.ones(3), np.ones((1, 3)), np.zeros(1), 0)


def test_quadprog_versions_not_verified_use_the_wrapper(monkeypatch) -> None:
    """Any quadprog other than a verified version is called through solve_qp (its routine's C
    signature is only known for those): routine() is None, and the answers are the same."""
    import importlib.metadata

    from baselines.lexls import _quadprog_kernel as kernel
    from baselines.lexls import sequential_

    kernel.routine.cache_clear()
    with monkeypatch.context() as patch:
        patch.setattr(importlib.metadata, "version", lambda name: "0.1.11")
        try:
            assert kernel.routine() is None
        finally:
            kernel.routine.cache_clear()
    assert kernel.routine() is not None
    P, q = 2.0 * np.eye(2), -np.ones(2)
    C, b = np.array([[1.0, 1.0]]), np.array([3.0])
    compiled = sequential_._qp(P, q, C, b, 0)
    monkeypatch.setattr(sequential_, "_KERNEL", [None, None])
    wrapped = sequential_._qp(P, q, C, b, 0)
    assert compiled[0].tobytes() == wrapped[0].tobytes() and compiled[1].tobytes() == wrapped[1].tobytes()



def test_compiled_quadprog_call_checks_shapes() -> None:
    """The compiled call checks its arrays' shapes (the C routine would read past a short one)."""
    from baselines.lexls import _quadprog_kernel as kernel

    fn = kernel.routine()
    P, a = np.eye(3), np.ones(3)
    with pytest.raises(ValueError, match="b \\(m,\\)"):
        kernel.solve(fn, P, a, np.ones((2, 3)), np.ones(1), 0)
    with pytest.raises(ValueError, match="meq"):
        kernel.solve(fn, P, a, np.ones((2, 3)), np.ones(2), 3)
    with pytest.raises(ValueError, match="P must be"):
        kernel.merged_qp(fn, np.eye(2), a, np.ones((2, 3)), np.zeros(2), np.ones(2))


def test_activeset_stop_above_gives_the_full_solves_worst_first_level_violation():
    """On random MPC-like hierarchies (some with a top level that cannot be met): stopped after
    the first level, the answer's worst first-level violation is the full solve's to rounding
    (every optimum of a level has the same violations), so a caller's accept/reject decision on
    it is the same; where the first level is met to ``stop_above`` nothing changes, bit for bit."""
    rng = np.random.default_rng(5)
    stopped = 0
    for _ in range(40):
        problem = mpc_like(rng)
        full = solve(problem, backend="activeset", merged_first=False)
        worst = float(np.abs(full.violations[0]).max(initial=0.0))
        tol = 0.5 * worst if worst > 1e-6 else 1e-3
        sol = solve(problem, backend="activeset", merged_first=False, stop_above=tol)
        if sol.status == "stopped":
            stopped += 1
            assert abs(float(np.abs(sol.violations[0]).max()) - worst) <= 1e-12 * (1.0 + worst)
            assert sol.extras["level_iterations"][1:] == (0,) * (len(problem) - 1)
        else:
            assert sol.status == "optimal" and worst <= tol
            assert np.array_equal(sol.x, full.x)
    assert stopped >= 5
