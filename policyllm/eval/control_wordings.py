"""``eval control`` with generated wordings: the four cases' instructions drawn from a split.

Instead of the fixed instructions of :data:`~policyllm.eval.control.CASES`, each case takes
instructions from the wordings of one split (train, dev or test; the test families are
locked) whose MPC memory is the case's target memory:

- ``E_C`` the ``centerline`` memory;
- ``E_V`` the ``reference_speed`` memory, wordings that ask for one exact speed (drive at X);
  X is the reference speed (a range such as "between 1 and 2 m/s" has no single reference);
- ``E_R`` the ``reverse`` memory, wordings that mean -1 m/s (the metric's reverse speed);
- ``E_S`` the ``smooth`` memory.

``n`` instructions in all (20 by default) are split evenly over the cases the split has
wordings for (a split without wordings for a case leaves that case out, and says so), and
drawn from each case's wordings by a seeded shuffle: the same split and seed give the same
instructions.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence

from ..spec import ParameterSpace
from ..wordings import Wording, generate_wordings
from .control import CASES, ControlCase, ControlInstruction

__all__ = ["CASE_MEMORIES", "REVERSE_TARGET_MPS", "wording_cases", "missing_cases"]

CASE_MEMORIES: dict[str, str] = {"E_C": "centerline", "E_V": "reference_speed",
                                 "E_R": "reverse", "E_S": "smooth"}
REVERSE_TARGET_MPS = -1.0  # [m/s] the speed E_R measures against


def _instruction(case: str, wording: Wording, speed_upper: str) -> ControlInstruction | None:
    """The control instruction of a wording for ``case`` (None: it does not fit the case)."""
    if wording.memory != CASE_MEMORIES[case]:
        return None
    if case == "E_V":
        if wording.behaviour != "drive_at":
            return None
        return ControlInstruction(wording.text, float(wording.values["speed"]))
    if case == "E_R":
        target = wording.memory_values.get(speed_upper)
        if target is None or not math.isclose(target, REVERSE_TARGET_MPS):
            return None
    return ControlInstruction(wording.text)


def _pools(split: str, space: ParameterSpace | None, seed: int
           ) -> dict[str, list[ControlInstruction]]:
    wordings = generate_wordings(splits=(split,), space=space)
    speed_upper = "v_max" if space is None else space.slot("speed_upper")
    pools: dict[str, list[ControlInstruction]] = {}
    for case in CASES:
        found = [i for w in wordings if (i := _instruction(case.key, w, speed_upper)) is not None]
        unique = sorted({i.text: i for i in found}.values(), key=lambda i: i.text)
        random.Random(f"{seed}:{split}:{case.key}").shuffle(unique)
        pools[case.key] = unique
    return pools


def wording_cases(split: str, n: int = 20, seed: int = 0,
                  space: ParameterSpace | None = None) -> tuple[ControlCase, ...]:
    """The control cases with ``n`` instructions drawn from ``split``'s wordings (see module).

    Raises ValueError for an unknown split or when the split has no wordings for any case.
    """
    if split not in ("train", "dev", "test"):
        raise ValueError(f"unknown split {split!r}; use train, dev or test")
    if n < 1:
        raise ValueError("n must be at least 1")
    pools = _pools(split, space, seed)
    present = [c for c in CASES if pools[c.key]]
    if not present:
        raise ValueError(f"the {split} wordings hold no instruction for any control case")
    share, extra = divmod(n, len(present))
    out = []
    for index, case in enumerate(present):
        take = share + (1 if index < extra else 0)
        out.append(ControlCase(case.key, case.name, case.unit,
                               tuple(pools[case.key][:take])))
    return tuple(c for c in out if c.instructions)


def missing_cases(cases: Sequence[ControlCase]) -> list[str]:
    """The keys of :data:`CASES` that ``cases`` leave out."""
    have = {c.key for c in cases}
    return [c.key for c in CASES if c.key not in have]
