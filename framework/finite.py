"""Not-a-number never reaches the end of a run.

A NaN or an infinity in a computed result (a prior fitted on bad data, a solver that
diverged, observations whose squares overflow) is caught at the step that produced it and
named there: :func:`check_array` for arrays between steps, :func:`check_results` for the
content of ``results.json`` before anything is written (which must be strict JSON). Both
raise :class:`~bayesmotion.errors.NumericalError`, so the command line prints one line.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from bayesmotion.errors import NumericalError


def nonfinite_rows(array: Any) -> np.ndarray:
    """Indices of the rows (first axis) of ``array`` holding a NaN or an infinity."""
    values = np.asarray(array, dtype=np.float64)
    if values.ndim == 0:
        return np.flatnonzero(~np.isfinite(values.reshape(1)))
    return np.flatnonzero(~np.isfinite(values.reshape(len(values), -1)).all(axis=1))


def check_array(array: Any, what: str) -> None:
    """Refuse ``array`` if any value is NaN or infinite; ``what`` says whose array it is
    (``"prior 'gmm' (fold 3): mean_"``)."""
    values = np.asarray(array, dtype=np.float64)
    finite = np.isfinite(values)
    if finite.all():
        return
    bad = int((~finite).sum())
    first = tuple(int(i) for i in np.argwhere(~finite)[0])
    raise NumericalError(f"{what}: {bad} of {values.size} values are NaN or infinite "
                         f"(first at index {first if len(first) != 1 else first[0]})")


def first_nonfinite(value: Any, path: str = "") -> str | None:
    """The key path (``metrics.bayes.mpjpe_mm``, ``posterior[2].ratio[4]``) of the first NaN
    or infinity in a JSON-like structure of dicts, lists, numbers and arrays, or None."""
    if isinstance(value, (float, np.floating)):
        return None if math.isfinite(float(value)) else (path or "(the value)")
    if isinstance(value, (int, np.integer)):
        return None
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "fc" and not np.isfinite(value).all():
            index = tuple(int(i) for i in np.argwhere(~np.isfinite(value))[0])
            return f"{path}[{', '.join(str(i) for i in index)}]"
        return None
    if isinstance(value, Mapping):
        for key, item in value.items():
            found = first_nonfinite(item, f"{path}.{key}" if path else str(key))
            if found:
                return found
        return None
    if isinstance(value, (list, tuple)):
        for index, item in enumerate(value):
            found = first_nonfinite(item, f"{path}[{index}]")
            if found:
                return found
    return None


def check_results(results: Mapping[str, Any]) -> None:
    """Refuse results that strict JSON cannot hold, naming the first bad key."""
    where = first_nonfinite(results)
    if where is not None:
        raise NumericalError(f"the run's results hold a NaN or infinite number at {where}; "
                             f"nothing was written")
