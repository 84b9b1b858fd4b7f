"""Seeds of the validation crowds used while training, disjoint from the evaluation grid's.

:mod:`evaluation.scenarios` derives a crowd's seed from
``SeedSequence(entropy=base_seed, spawn_key=(Z, e_p [um], e_v [um/s], index))`` - a spawn key of
four integers. Validation crowds use ``SeedSequence(entropy=base_seed,
spawn_key=(VALIDATION_SPAWN_KEY, index))``, a spawn key of *two* integers whose first is a tag no
crowd size takes in practice (``0x76616c`` = 7 758 188, "val"). A SeedSequence's pool mixes the
spawn key, its length included, so these streams are distinct from the grid's; that the 63-bit
seeds actually differ from every seed of ``paper_grid(100)`` is checked in ``tests/test_agents.py``.

Training crowds (:mod:`agents.grid`) come from a third stream: episode ``e`` of worker ``w`` of a
run with seed ``s`` is ``SeedSequence(entropy=s, spawn_key=(TRAINING_SPAWN_KEY, w, e))``, a spawn
key of *three* integers tagged ``0x747261`` ("tra"). Its first 64-bit word gives the crowd's seed,
its second the crowd condition. Keys of three, two and four 32-bit words are different inputs to
SeedSequence's hash, so the three streams are distinct by construction; the 63-bit seeds could in
principle still coincide by a hash collision (probability about ``n_train * n_eval / 2**63``), so
:func:`training_draw` also *rejects* any seed of the reserved set - every seed of
``paper_grid(RESERVED_CROWDS, base_seed)`` for ``base_seed`` in :data:`RESERVED_BASE_SEEDS` and the
first ``RESERVED_CROWDS`` validation seeds - by moving on to the next ``attempt`` word. Training
therefore provably never meets a crowd of those evaluation grids (the 720- or 3600-crowd
held-out protocols with base seeds 0-4); ``tests/test_grid_training.py`` checks disjointness on a
large sample as well.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ttd_gym.validation import check_int

__all__ = [
    "RESERVED_BASE_SEEDS",
    "RESERVED_CROWDS",
    "TRAINING_SPAWN_KEY",
    "VALIDATION_SPAWN_KEY",
    "reserved_seeds",
    "training_draw",
    "validation_seed",
    "validation_seeds",
]

#: First element of the validation crowds' spawn key ("val" in ASCII).
VALIDATION_SPAWN_KEY = 0x76616C
#: First element of the training crowds' spawn key ("tra" in ASCII).
TRAINING_SPAWN_KEY = 0x747261
#: Crowds per condition of the evaluation grids that training seeds are checked against.
RESERVED_CROWDS = 100
#: Base seeds of the evaluation grids that training seeds are checked against.
RESERVED_BASE_SEEDS: tuple[int, ...] = tuple(range(5))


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


@lru_cache(maxsize=1)
def reserved_seeds() -> frozenset[int]:
    """Every seed training must never use: ``paper_grid(RESERVED_CROWDS, b)`` for ``b`` in
    :data:`RESERVED_BASE_SEEDS` and the first ``RESERVED_CROWDS`` validation seeds (18 100 seeds,
    computed once per process, about a second)."""
    from evaluation.scenarios import paper_grid

    seeds = {s.seed for b in RESERVED_BASE_SEEDS for s in paper_grid(RESERVED_CROWDS, b)}
    seeds.update(validation_seeds(RESERVED_CROWDS))
    return frozenset(seeds)


def training_draw(seed: int, worker: int, episode: int) -> tuple[int, int]:
    """``(crowd_seed, condition_word)`` of training episode ``episode`` of worker ``worker``.

    ``crowd_seed`` is a 63-bit seed for ``env.reset(seed=...)``, never one of
    :func:`reserved_seeds`; ``condition_word`` a 64-bit integer from which the grid env picks the
    episode's crowd condition (``condition_word % n_conditions``). Deterministic in its arguments.
    """
    s = check_int("seed", seed, minimum=0)
    w = check_int("worker", worker, minimum=0)
    e = check_int("episode", episode, minimum=0)
    reserved = reserved_seeds()
    words = np.random.SeedSequence(entropy=s, spawn_key=(TRAINING_SPAWN_KEY, w, e)).generate_state(8, dtype=np.uint64)
    condition = int(words[1])
    for word in (words[0], *words[2:]):
        crowd = int(word) >> 1
        if crowd not in reserved:
            return crowd, condition
    raise AssertionError("seven 63-bit hash outputs in a row fell in the reserved set")  # pragma: no cover
