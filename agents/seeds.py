"""Seeds of the validation crowds used while training, disjoint from the evaluation grid's.

:mod:`evaluation.scenarios` derives a crowd's seed from
``SeedSequence(entropy=base_seed, spawn_key=(Z, e_p [um], e_v [um/s], index))`` - a spawn key of
four integers. Validation crowds use ``SeedSequence(entropy=base_seed,
spawn_key=(VALIDATION_SPAWN_KEY, index))``, a spawn key of *two* integers whose first is a tag no
crowd size takes in practice (``0x76616c`` = 7 758 188, "val"). A SeedSequence's pool mixes the
spawn key, its length included, so these streams are distinct from the grid's; that the 63-bit
seeds actually differ from every seed of ``paper_grid(100)`` is checked in ``tests/test_agents.py``.

Training crowds are drawn by each training env's own generator, seeded with ``seed + i`` for worker
``i`` at the first reset and never reseeded: they are not evaluation crowds either.
"""

from __future__ import annotations

import numpy as np

from ttd_gym.validation import check_int

__all__ = ["VALIDATION_SPAWN_KEY", "validation_seed", "validation_seeds"]

#: First element of the validation crowds' spawn key ("val" in ASCII).
VALIDATION_SPAWN_KEY = 0x76616C


def validation_seed(index: int, base_seed: int = 0) -> int:
    """The 63-bit seed of validation crowd ``index`` (same reduction as the evaluation grid)."""
    i = check_int("index", index, minimum=0)
    entropy = check_int("base_seed", base_seed, minimum=0)
    seq = np.random.SeedSequence(entropy=entropy, spawn_key=(VALIDATION_SPAWN_KEY, i))
    return int(seq.generate_state(1, dtype=np.uint64)[0]) >> 1


def validation_seeds(count: int, base_seed: int = 0) -> list[int]:
    """The seeds of the first ``count`` validation crowds."""
    n = check_int("count", count, minimum=0)
    return [validation_seed(i, base_seed) for i in range(n)]
