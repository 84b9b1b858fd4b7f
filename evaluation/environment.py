"""The machine and library stack a run was made on, as recorded in ``run.json``.

Episodes are deterministic functions of (policy, preset, scenario) *on one machine and library
stack*: the same seed gives the same episode, bit for bit, in any process there. Across stacks
the last bits of floating-point results can differ (BLAS kernels are chosen by CPU, library
versions round differently), and on the `paper` preset such a difference can change an episode
(docs/evaluation.md, "Reproducing results on another machine", measures it). So every session of
:func:`evaluation.evaluate` records :func:`describe` under ``"environment"``, and a run resumed on
a different one says so (:func:`differences`).
"""

from __future__ import annotations

import importlib.metadata
import os
import platform
from collections.abc import Mapping
from typing import Any

__all__ = ["PACKAGES", "describe", "differences"]

#: The distributions whose versions an episode's numbers can depend on (those installed are
#: recorded; the others are left out).
PACKAGES: tuple[str, ...] = (
    "numpy", "scipy", "numba", "llvmlite", "quadprog", "daqp", "proxsuite", "qpsolvers",
    "gymnasium", "pandas", "pyrvo", "torch", "stable-baselines3", "sb3-contrib",
)


def _cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else :func:`platform.processor`)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def _blas() -> list[dict[str, Any]] | str:
    """The BLAS libraries loaded in this process and the kernels they picked for this CPU
    (threadpoolctl), or a string saying why that is unknown."""
    try:
        import threadpoolctl
    except ImportError:
        return "unknown (threadpoolctl is not installed)"
    import numpy  # noqa: F401  (loads numpy's BLAS, so that it is listed)

    try:
        import scipy.linalg  # noqa: F401  (scipy's own BLAS, which the compiled kernels call)
    except ImportError:
        pass
    out = []
    for lib in threadpoolctl.threadpool_info():
        if lib.get("user_api") != "blas":
            continue
        entry = {key: lib.get(key) for key in ("internal_api", "version", "architecture")}
        entry["library"] = os.path.basename(str(lib.get("filepath", "")))
        out.append(entry)
    return sorted(out, key=lambda d: str(d["library"]))


#: the CPU's vector extensions that decide which kernels BLAS and numpy pick
_FEATURES = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_bf16", "amx_tile", "neon", "asimd", "sve")


def _cpu_features() -> list[str]:
    """Which of :data:`_FEATURES` the CPU has (``/proc/cpuinfo``'s flags on Linux; else empty)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.lower().startswith(("flags", "features")):
                    have = set(line.split(":", 1)[1].split())
                    return [name for name in _FEATURES if name in have]
    except OSError:
        pass
    return []


def _numpy_simd() -> list[str] | str:
    """The SIMD targets NumPy dispatches its loops to in this process (those it was built for
    that this CPU has and that ``NPY_DISABLE_CPU_FEATURES`` leaves on). NumPy's own ``exp``,
    ``cosh``, ``sinh``, ``hypot`` and products differ from the C library's in the last bits on
    AVX2 / AVX-512 targets, which is what made the `paper` preset's episodes differ between two
    hosts (docs/evaluation.md)."""
    try:  # (NumPy's own runtime report, np.show_runtime, reads the same three names)
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:
        try:
            from numpy.core._multiarray_umath import __cpu_dispatch__, __cpu_features__
        except ImportError:
            return "unknown (this NumPy does not report its dispatch)"
    return [target for target in __cpu_dispatch__ if __cpu_features__.get(target)]


#: environment variables that change which kernels NumPy, OpenBLAS and numba use
_VARIABLES = ("NPY_DISABLE_CPU_FEATURES", "NPY_ENABLE_CPU_FEATURES", "OPENBLAS_CORETYPE",
              "NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES")


def describe() -> dict[str, Any]:
    """This process's machine and library stack: CPU, platform, Python, package versions, BLAS.

    JSON-ready. Two runs whose descriptions are equal ran on the same stack (as far as it can be
    told from inside the process); the ``"cpu"``, ``"numpy_simd"`` and ``"blas"`` entries are
    what makes the same library versions round differently on two machines, and ``"variables"``
    the environment variables that override them."""
    packages = {}
    for name in PACKAGES:
        try:
            packages[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    return {
        "cpu": _cpu_model(),
        "cpu_features": _cpu_features(),
        "machine": platform.machine(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "packages": packages,
        "blas": _blas(),
        "numpy_simd": _numpy_simd(),
        "variables": {name: os.environ[name] for name in _VARIABLES if name in os.environ},
    }


def differences(before: Mapping[str, Any], now: Mapping[str, Any]) -> list[str]:
    """What differs between two :func:`describe` results, one short phrase each (empty: none).

    Only the entries both record are compared (a description from an older version of this
    module may lack some)."""
    out = []
    for key in ("cpu", "cpu_features", "machine", "python", "blas", "numpy_simd", "variables"):
        if key in before and key in now and before[key] != now[key]:
            out.append(f"{key} {_short(before[key])} -> {_short(now[key])}")
    old, new = before.get("packages"), now.get("packages")
    if isinstance(old, Mapping) and isinstance(new, Mapping):
        for name in sorted(set(old) | set(new)):
            if old.get(name) != new.get(name):
                out.append(f"{name} {old.get(name, 'absent')} -> {new.get(name, 'absent')}")
    return out


def _short(value: Any) -> str:
    if isinstance(value, Mapping):
        return ", ".join(f"{k}={v}" for k, v in value.items()) or "none"
    if isinstance(value, list):
        return "; ".join(f"{d.get('internal_api')} {d.get('version')} {d.get('architecture')}"
                         if isinstance(d, Mapping) else str(d) for d in value) or "none"
    return str(value)
