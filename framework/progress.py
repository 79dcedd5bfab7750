"""Progress bars for the loops that can run for seconds (folds, segments, frames, files,
chunks): one convention for the whole project.

tqdm on stderr, cleared when the loop ends (``leave=False``) so that a run's log stays
readable, and silent when stderr is not a terminal (``disable=None``): logs, CI, pipes and
Hydra's sweep workers get no bar characters.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TypeVar

from tqdm import tqdm

T = TypeVar("T")


def progress(iterable: Iterable[T], desc: str, unit: str, total: int | None = None,
             **options) -> Iterable[T]:
    """``iterable`` with a progress bar named ``desc`` counting ``unit``\\ s."""
    return tqdm(iterable, desc=desc, unit=unit, total=total, disable=None, leave=False,
                dynamic_ncols=True, **options)


def progress_bar(total: int, desc: str, unit: str, **options) -> tqdm:
    """A bar to :meth:`~tqdm.tqdm.update` by hand, for work done in uneven pieces (chunks
    of segments); use it as a context manager so that it is closed."""
    return tqdm(total=total, desc=desc, unit=unit, disable=None, leave=False,
                dynamic_ncols=True, **options)
