"""Generated instruction wordings in template families, split by family (train/dev/test).

``generate_wordings(splits=("train",))`` returns :class:`Wording` objects (text, family, split,
target behaviour and values, MPC memory and its values, slots) for fine-tuning data; the test
families are locked (nothing is tuned on them).
"""

from .families import FAMILIES, Family
from .generate import (
    REVERSE_DEFAULT_MPS,
    Wording,
    family_splits,
    generate_wordings,
    lock_hash,
    write_wordings,
)

__all__ = ["FAMILIES", "Family", "Wording", "family_splits", "generate_wordings", "lock_hash",
           "write_wordings", "REVERSE_DEFAULT_MPS"]
