"""Resumable checkpoints of a training run (``DIR/checkpoints``), written atomically.

A checkpoint is a directory ``DIR/checkpoints/step_<timesteps, 12 digits>/`` holding

* ``model.zip`` - the SB3 model (weights, optimiser state, ``num_timesteps``, for
  ``ppo_lagrangian`` the multiplier), loadable on its own by :func:`agents.load`;
* ``model.json`` - the run's metadata with this ``num_timesteps`` (so the checkpoint is a model
  directory);
* ``state.json`` - what else a resumed run needs: the training seed stream's position of every
  worker, the number of ``monitor.csv`` and ``evaluations.csv`` rows written so far, the next
  validation and checkpoint timesteps, the wall time spent, NumPy's global generator state;
* ``rng.pt`` - torch's CPU generator state (a uint8 tensor, read with ``weights_only=True``);
* ``replay.npz`` - SAC's replay buffer (filled part only; plain arrays, read with
  ``allow_pickle=False``), kept in the latest checkpoint only.

It is written to ``checkpoints/.tmp_step_<N>`` and renamed into place, then
``checkpoints/latest.json`` (``{"step": N, "path": "step_..."}``) is replaced atomically: a run
killed at any instant leaves the previous complete checkpoint as the latest. Nothing here unpickles.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from agents.errors import ResumeError

__all__ = ["LATEST", "checkpoint_name", "latest_checkpoint", "load_replay_buffer", "save_replay_buffer", "write_checkpoint"]

LATEST = "latest.json"
_REPLAY_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def checkpoint_name(timesteps: int) -> str:
    """``step_<timesteps, 12 digits>``."""
    return f"step_{int(timesteps):012d}"


def _write_json(path: Path, value: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(value, indent=2))
    os.replace(tmp, path)


def save_replay_buffer(buffer: Any, path: Path) -> None:
    """The filled part of an SB3 ``ReplayBuffer`` as plain arrays (``np.savez``)."""
    n = buffer.buffer_size if buffer.full else buffer.pos
    arrays = {name: getattr(buffer, name)[:n] for name in _REPLAY_FIELDS if getattr(buffer, name, None) is not None}
    np.savez(path, pos=np.int64(buffer.pos), full=np.bool_(buffer.full), **arrays)


def load_replay_buffer(buffer: Any, path: Path) -> int:
    """Fill ``buffer`` from :func:`save_replay_buffer`'s file; returns the number of transitions."""
    with np.load(path, allow_pickle=False) as data:
        n = None
        for name in _REPLAY_FIELDS:
            if name in data.files and getattr(buffer, name, None) is not None:
                stored = data[name]
                target = getattr(buffer, name)
                if stored.shape[1:] != target.shape[1:] or len(stored) > len(target):
                    raise ResumeError(
                        f"replay buffer {os.fspath(path)!r}: {name} has shape {stored.shape}, the run's buffer {target.shape}"
                    )
                target[: len(stored)] = stored
                n = len(stored)
        buffer.pos = int(data["pos"])
        buffer.full = bool(data["full"])
    return int(n or 0)


def write_checkpoint(
    root: Path, model: Any, metadata: Mapping[str, Any], state: Mapping[str, Any], *, replay: bool, keep_replay: bool = False
) -> Path:
    """Write the checkpoint of ``model`` at its ``num_timesteps``; returns its directory."""
    import torch

    steps = int(model.num_timesteps)
    root.mkdir(parents=True, exist_ok=True)
    final = root / checkpoint_name(steps)
    tmp = root / f".tmp_{checkpoint_name(steps)}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    model.save(tmp / "model.zip")
    (tmp / "model.json").write_text(json.dumps({**dict(metadata), "num_timesteps": steps}, indent=2))
    (tmp / "state.json").write_text(json.dumps({**dict(state), "num_timesteps": steps}, indent=2))
    torch.save({"torch": torch.get_rng_state()}, tmp / "rng.pt")
    if replay:
        save_replay_buffer(model.replay_buffer, tmp / "replay.npz")
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    previous = latest_checkpoint(root.parent, missing_ok=True)
    _write_json(root / LATEST, {"step": steps, "path": final.name})
    if previous is not None and previous != final and not keep_replay:
        (previous / "replay.npz").unlink(missing_ok=True)  # only the latest keeps the (large) buffer
    return final


def latest_checkpoint(run: Path, missing_ok: bool = False) -> Path | None:
    """The directory of the latest complete checkpoint of run directory ``run``."""
    pointer = Path(run) / "checkpoints" / LATEST
    if not pointer.is_file():
        if missing_ok:
            return None
        raise ResumeError(
            f"{os.fspath(run)!r} has no checkpoint to resume from (no checkpoints/{LATEST}): the run was stopped "
            "before its first checkpoint; start it again without --resume"
        )
    try:
        entry = json.loads(pointer.read_text())
        path = pointer.parent / str(entry["path"])
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ResumeError(f"cannot read {os.fspath(pointer)!r}: {error}") from error
    for name in ("model.zip", "model.json", "state.json", "rng.pt"):
        if not (path / name).is_file():
            raise ResumeError(f"checkpoint {os.fspath(path)!r} lacks {name}")
    return path


def read_state(checkpoint: Path) -> dict[str, Any]:
    """The ``state.json`` of a checkpoint."""
    try:
        state = json.loads((checkpoint / "state.json").read_text())
    except (OSError, ValueError) as error:
        raise ResumeError(f"cannot read {os.fspath(checkpoint / 'state.json')!r}: {error}") from error
    if not isinstance(state, dict) or "num_timesteps" not in state:
        raise ResumeError(f"{os.fspath(checkpoint / 'state.json')!r} is not a ttd-gym checkpoint state")
    return state


def restore_rng(checkpoint: Path, state: Mapping[str, Any]) -> None:
    """Restore torch's and NumPy's global generators from a checkpoint."""
    import torch

    saved = torch.load(checkpoint / "rng.pt", weights_only=True)
    torch.set_rng_state(saved["torch"])
    np_state = state.get("numpy_rng")
    if np_state:
        np.random.set_state((np_state[0], np.asarray(np_state[1], dtype=np.uint32), int(np_state[2]), int(np_state[3]), float(np_state[4])))


def numpy_rng_state() -> list[Any]:
    """NumPy's global generator state, as JSON."""
    name, keys, pos, has_gauss, cached = np.random.get_state()
    return [str(name), [int(k) for k in keys], int(pos), int(has_gauss), float(cached)]
