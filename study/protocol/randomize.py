"""Order of the trials of a block: randomization schemes and the balance report.

The order is a pure function of (study seed, participant id, block name, scheme, algorithm
version): those are hashed with sha256 (never Python's ``hash()``, which is salted per
process) and the digest seeds a :class:`numpy.random.SeedSequence`. It is generated once at
enrolment and stored; :data:`ALGORITHM_VERSION` is stored with it and changes whenever any
ordering below changes, so a stored plan is never silently replaced by a different one.

Schemes (a block has conditions c_1..c_n and r repetitions):

``full``
    a random permutation of all n·r trials (ch. 6.4.2, 7.3.1).
``within_repetition``
    repetition after repetition, each a random permutation of the n conditions.
``pairwise``
    n = 2: r pairs, each containing both conditions in random order (ch. 8.5.5).
``williams``
    counterbalanced across participants with a Williams design (balanced Latin square,
    Williams 1949): participant k (enrolment index, 0-based) gets row k mod R of the square
    (R = n for even n, 2n for odd n: the square and its mirror image). Each row is repeated
    for every repetition. Which condition is which symbol of the square is drawn once per study
    (from the study seed and the block, not the participant) so the square stays balanced.

Repetition numbers are assigned by occurrence: the k-th trial of a condition in the order is
its repetition k.

References
----------
E. J. Williams, "Experimental designs balanced for the estimation of residual effects of
treatments," Aust. J. Sci. Res. A 2(3), 149-168, 1949. doi:10.1071/CH9490149
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence

import numpy as np

from study.exceptions import PlanError

__all__ = [
    "ALGORITHM_VERSION",
    "SCHEMES",
    "balance",
    "block_order",
    "derive_seed",
    "williams_square",
]

ALGORITHM_VERSION = 1
"""Version of every ordering in this module; bump it whenever an order could change."""

SCHEMES = ("full", "within_repetition", "pairwise", "williams")


def derive_seed(
    study_seed: int, participant: str, block: str, scheme: str,
    version: int = ALGORITHM_VERSION,
) -> str:
    """Return the sha256 hex digest that seeds one participant's order of one block.

    The hashed text is the canonical JSON of the inputs, so the digest is the same on every
    machine and Python version.
    """
    canonical = json.dumps(
        {"study_seed": int(study_seed), "participant": participant, "block": block,
         "scheme": scheme, "algorithm_version": int(version)},
        sort_keys=True, separators=(",", ":"),
    )
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()


def _rng(digest: str) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(digest, 16))))


def williams_square(n: int) -> list[list[int]]:
    """Rows of a Williams design for ``n`` symbols 0..n-1.

    Even ``n``: n rows; odd ``n``: 2n rows (the cyclic square and its mirror image). Every
    symbol appears once at every position of each n×n square, and every ordered pair (a, b),
    a ≠ b, follows directly once (even n) or twice (odd n, over the 2n rows).

    Raises
    ------
    PlanError
        If ``n < 2``.
    """
    if n < 2:
        raise PlanError(f"williams design: expected at least 2 conditions, found {n}")
    first = [0]
    low, high = 1, n - 1
    while len(first) < n:
        first.append(low)
        low += 1
        if len(first) < n:
            first.append(high)
            high -= 1
    rows = [[(symbol + shift) % n for symbol in first] for shift in range(n)]
    if n % 2:
        rows += [row[::-1] for row in rows]
    return rows


def _by_occurrence(conditions: Sequence[str]) -> list[tuple[str, int]]:
    counts: dict[str, int] = {}
    out = []
    for condition in conditions:
        counts[condition] = counts.get(condition, 0) + 1
        out.append((condition, counts[condition]))
    return out


def block_order(
    conditions: Sequence[str],
    repetitions: int,
    scheme: str,
    *,
    study_seed: int,
    participant: str,
    participant_index: int,
    block: str,
    version: int = ALGORITHM_VERSION,
) -> tuple[list[tuple[str, int]], str]:
    """Order the trials of one block for one participant.

    Parameters
    ----------
    conditions : sequence of str
        The block's condition names (protocol order).
    repetitions : int
        Trials per condition.
    scheme : str
        One of :data:`SCHEMES`.
    study_seed : int
        The study seed (stored in study.db).
    participant : str
        Pseudonymous participant id.
    participant_index : int
        0-based enrolment index (selects the Williams row).
    block : str
        Block name (different blocks of one participant get independent orders).
    version : int
        Algorithm version; only :data:`ALGORITHM_VERSION` can be generated.

    Returns
    -------
    order : list of (condition, repetition)
        The trials in running order; repetition counts occurrences from 1.
    seed : str
        The sha256 digest the order was drawn from.

    Raises
    ------
    PlanError
        If the scheme is unknown, does not fit the conditions, or ``version`` is not the
        current algorithm version (an old order can be read from the store, not regenerated).
    """
    if version != ALGORITHM_VERSION:
        raise PlanError(
            f"randomization algorithm version {version} requested, but this cuelab implements "
            f"version {ALGORITHM_VERSION}; stored plans are kept as they are, never regenerated"
        )
    if scheme not in SCHEMES:
        raise PlanError(f"randomization scheme: expected one of {', '.join(SCHEMES)}, "
                        f"found {scheme!r}")
    n = len(conditions)
    if n == 0 or repetitions < 1:
        raise PlanError(f"block {block!r}: expected conditions and repetitions ≥ 1, found "
                        f"{n} conditions x {repetitions}")
    digest = derive_seed(study_seed, participant, block, scheme, version)
    names = list(conditions)
    if scheme == "full":
        trials = names * repetitions
        order = [trials[i] for i in _rng(digest).permutation(len(trials))]
    elif scheme in ("within_repetition", "pairwise"):
        if scheme == "pairwise" and n != 2:
            raise PlanError(f"block {block!r}: randomization 'pairwise' expects exactly 2 "
                            f"conditions, found {n}")
        rng = _rng(digest)
        order = [names[i] for _ in range(repetitions) for i in rng.permutation(n)]
    else:
        # the symbol→condition mapping depends on the study, not on the participant
        mapping_digest = derive_seed(study_seed, "", block, scheme, version)
        symbols = [names[i] for i in _rng(mapping_digest).permutation(n)]
        rows = williams_square(n)
        row = rows[participant_index % len(rows)]
        order = [symbols[s] for s in row] * repetitions
    return _by_occurrence(order), digest


def balance(orders: Sequence[Sequence[str]], conditions: Sequence[str]) -> np.ndarray:
    """Count how often each condition sits at each position.

    Parameters
    ----------
    orders : sequence of sequences of str
        One order (condition names or codes, all of equal length) per participant.
    conditions : sequence of str
        Row labels, in the order wanted.

    Returns
    -------
    numpy.ndarray of int, shape (len(conditions), positions)
        ``counts[i, j]``: participants whose trial j+1 is ``conditions[i]``.
    """
    lengths = {len(order) for order in orders}
    if len(lengths) > 1:
        raise PlanError(f"balance: expected orders of equal length, found lengths "
                        f"{sorted(lengths)}")
    positions = lengths.pop() if lengths else 0
    index = {c: i for i, c in enumerate(conditions)}
    counts = np.zeros((len(conditions), positions), dtype=int)
    for order in orders:
        for j, condition in enumerate(order):
            counts[index[condition], j] += 1
    return counts
