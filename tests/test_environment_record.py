"""run.json records each session's machine and library stack; a resume on another one warns."""

from __future__ import annotations

import importlib.metadata
import json
from functools import partial

import numpy as np
import pytest
from test_evaluation_harness import POLICIES, fake_runner, small_grid

from evaluation import environment
from evaluation.harness import evaluate


def test_describe_names_the_cpu_the_libraries_and_the_blas_kernels():
    d = environment.describe()
    assert d["python"].count(".") == 2 and d["machine"]
    assert isinstance(d["cpu"], str) and d["cpu"]
    assert d["packages"]["numpy"] == importlib.metadata.version("numpy") == np.__version__
    assert d["packages"]["numba"] == importlib.metadata.version("numba")
    assert set(d["packages"]) <= set(environment.PACKAGES)
    # threadpoolctl is a dependency: numpy's OpenBLAS is listed with the kernels it picked
    assert isinstance(d["blas"], list) and d["blas"]
    assert all({"internal_api", "version", "architecture", "library"} <= set(b) for b in d["blas"])
    # NumPy's SIMD dispatch targets on this CPU (a list, possibly empty) and the overriding variables
    assert isinstance(d["numpy_simd"], list) and all(isinstance(t, str) for t in d["numpy_simd"])
    assert isinstance(d["variables"], dict)
    assert json.loads(json.dumps(d)) == d  # JSON-ready
    assert environment.describe() == d  # the same in one process


def test_disabling_numpy_simd_is_recorded():
    import subprocess
    import sys

    code = "import json; from evaluation.environment import describe; print(json.dumps(describe()))"
    env = {**__import__("os").environ, "NPY_DISABLE_CPU_FEATURES": ",".join(environment.describe()["numpy_simd"])}
    out = json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                                    env=env).stdout)
    assert out["numpy_simd"] == []
    assert out["variables"]["NPY_DISABLE_CPU_FEATURES"] == env["NPY_DISABLE_CPU_FEATURES"]


def test_differences_name_each_change_and_ignore_what_one_side_lacks():
    d = environment.describe()
    assert environment.differences(d, d) == []
    other = json.loads(json.dumps(d))
    other["packages"]["numpy"] = "1.0.0"
    other["packages"].pop("numba")
    other["cpu"] = "Another CPU"
    other["blas"] = [{**b, "architecture": "Nehalem"} for b in d["blas"]]
    changes = environment.differences(other, d)
    assert f"numpy 1.0.0 -> {np.__version__}" in changes
    assert f"numba absent -> {d['packages']['numba']}" in changes
    assert any(c.startswith("cpu Another CPU -> ") for c in changes)
    assert any(c.startswith("blas ") and "Nehalem" in c for c in changes)
    # a description from before an entry was recorded is compared on what both have
    older = {k: v for k, v in other.items() if k not in ("cpu", "blas")}
    assert not any(c.startswith(("cpu ", "blas ")) for c in environment.differences(older, d))


def test_every_session_records_its_environment(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        evaluate(POLICIES, small_grid(2), out=tmp_path, executor="serial", progress=False,
                 runner=partial(fake_runner, interrupt_at=1))
    evaluate(POLICIES, small_grid(2), out=tmp_path, executor="serial", progress=False, runner=fake_runner)
    run = json.loads((tmp_path / "run.json").read_text())
    now = environment.describe()
    assert len(run["sessions"]) == 2
    assert all(s["environment"] == now for s in run["sessions"])
    assert run["environment"] == now  # the top level repeats the latest session's


def test_resuming_on_another_stack_warns_and_names_the_difference(tmp_path, capsys):
    with pytest.raises(KeyboardInterrupt):
        evaluate(POLICIES, small_grid(2), out=tmp_path, executor="serial", progress=False,
                 runner=partial(fake_runner, interrupt_at=1))
    capsys.readouterr()
    # the same stack: no warning
    evaluate(POLICIES, small_grid(2)[:1], out=tmp_path, executor="serial", progress=False, runner=fake_runner)
    assert "another machine" not in capsys.readouterr().err
    # the first session's episodes as if made with another numpy and BLAS kernel
    path = tmp_path / "run.json"
    run = json.loads(path.read_text())
    first = run["sessions"][0]["environment"]
    first["packages"]["numpy"] = "1.0.0"
    first["blas"] = [{**b, "architecture": "Nehalem"} for b in first["blas"]]
    path.write_text(json.dumps(run))
    df = evaluate(POLICIES, small_grid(2), out=tmp_path, executor="serial", progress=False, runner=fake_runner)
    err = capsys.readouterr().err
    assert "holds episodes made on another machine or library stack" in err
    assert f"numpy 1.0.0 -> {np.__version__}" in err and "Nehalem" in err
    assert len(df) == 2 * len(small_grid(2))  # a warning, not a refusal
