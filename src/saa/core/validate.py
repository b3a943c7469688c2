"""One place for value checks, so that every config, option and image fails the same way.

Each config check raises :class:`saa.core.errors.ConfigError` whose message names the field,
the allowed range and the value received, e.g.
``hmm.beta: must be in (0, 1), got 1.5``. The checks are also the one source of the
allowed ranges that ``saa config --defaults`` prints: inside :func:`recording`, each check
notes the range it tests (:mod:`saa.pipeline.reference`). The image checks
(:func:`check_image`, :func:`as_float32`) raise ValueError (a wrong array handed to a stage is
misuse, not input).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from typing import Any, Iterable, Iterator

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ConfigError

#: The open :func:`recording` blocks (innermost last).
_RECORDERS: list[dict[str, str]] = []


@contextlib.contextmanager
def recording() -> Iterator[dict[str, str]]:
    """Collect ``{name: allowed}`` from every check made inside the block (first one wins).

    Examples
    --------
    >>> with recording() as seen:
    ...     check_range("beta", 0.5, 0, 1, lo_open=True, hi_open=True)
    >>> seen
    {'beta': 'in (0, 1)'}
    """
    seen: dict[str, str] = {}
    _RECORDERS.append(seen)
    try:
        yield seen
    finally:
        _RECORDERS.remove(seen)


def note_allowed(name: str, allowed: str) -> None:
    """Tell an open :func:`recording` what ``name`` may be (for checks made elsewhere)."""
    if _RECORDERS:
        _RECORDERS[-1].setdefault(name, allowed)


def check_range(
    name: str,
    value: Any,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    integer: bool = False,
) -> None:
    """Raise ConfigError unless ``lo <= value <= hi`` (ends open when asked).

    Examples
    --------
    >>> check_range("beta", 0.5, 0, 1, lo_open=True, hi_open=True)
    >>> check_range("beta", 1.0, 0, 1, hi_open=True)
    Traceback (most recent call last):
    ...
    saa.core.errors.ConfigError: beta: must be in [0, 1), got 1.0
    """
    lb = "(" if lo_open else "["
    rb = ")" if hi_open else "]"
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    allowed = f"{lb}{lo_s}, {hi_s}{rb}"
    note_allowed(name, f"integer in {allowed}" if integer else f"in {allowed}")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{name}: must be a number in {allowed}, got {value!r}")
    if integer and int(value) != value:
        raise ConfigError(f"{name}: must be an integer in {allowed}, got {value!r}")
    if math.isnan(value):
        raise ConfigError(f"{name}: must be in {allowed}, got NaN")
    bad = (
        (lo is not None and (value < lo or (lo_open and value == lo)))
        or (hi is not None and (value > hi or (hi_open and value == hi)))
    )
    if bad:
        raise ConfigError(f"{name}: must be in {allowed}, got {value!r}")


def check_choice(name: str, value: Any, choices: Iterable[Any]) -> None:
    """Raise ConfigError unless ``value`` is one of ``choices``."""
    choices = tuple(choices)
    allowed = "|".join(str(c) for c in choices)
    note_allowed(name, "one of " + "|".join('""' if c == "" else str(c) for c in choices))
    if value not in choices:
        raise ConfigError(f"{name}: must be one of {allowed}, got {value!r}")


def check_image(img: ArrayLike, *, name: str = "image") -> NDArray:
    """``img`` as an array (not copied) if it is a non-empty 2-D real-valued image, else a
    ValueError naming ``name``: the shape check, then the dtype (bool, integer or float).

    Examples
    --------
    >>> check_image(np.zeros((2, 3), np.uint8)).shape
    (2, 3)
    >>> check_image(np.zeros((2, 3, 3)), name="Y")
    Traceback (most recent call last):
    ...
    ValueError: Y must be a non-empty 2-D (H, W) array, got shape (2, 3, 3)
    """
    arr = np.asarray(img)
    if arr.ndim != 2 or arr.size == 0:
        raise ValueError(f"{name} must be a non-empty 2-D (H, W) array, got shape {arr.shape}")
    if arr.dtype.kind not in "fiub":
        raise ValueError(f"{name} must be a real-valued image, got dtype {arr.dtype}")
    return arr


def as_float32(img: ArrayLike, *, name: str = "image") -> NDArray[np.float32]:
    """:func:`check_image`, then float32: the array itself when it is float32, else a new
    array with the same values (uint8 converted by OpenCV: exact, and half the time of
    ``astype``)."""
    arr = check_image(img, name=name)
    if arr.dtype == np.float32:
        return arr
    if arr.dtype == np.uint8:
        return cv2.add(arr, 0.0, dtype=cv2.CV_32F)
    return arr.astype(np.float32)


def from_mapping(cls: type, data: dict[str, Any], prefix: str, base: Any | None = None) -> Any:
    """Build the frozen config dataclass ``cls`` from a TOML table.

    The table's values replace those of ``base`` (default: ``cls()``), recursively for
    nested config dataclasses, so a file that sets one key of a stage keeps every other
    default of the pipeline. Unknown keys are an error naming the key; each dataclass
    validates itself in ``__post_init__``.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix}: must be a table, got {data!r}")
    if base is None:
        base = cls()
    fields = {f.name for f in dataclasses.fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        full = f"{prefix}.{key}" if prefix else key
        if key not in fields:
            known = ", ".join(sorted(fields))
            raise ConfigError(f"{full}: unknown key (known: {known})")
        current = getattr(base, key)
        if dataclasses.is_dataclass(current) and not isinstance(current, type):
            kwargs[key] = from_mapping(type(current), value, full, current)
        else:
            kwargs[key] = tuple(value) if isinstance(value, list) else value
    try:
        return dataclasses.replace(base, **kwargs)
    except ConfigError as exc:
        msg = str(exc)
        if prefix and not msg.startswith(prefix):
            msg = f"{prefix}.{msg}"
        raise ConfigError(msg) from None
    except (TypeError, ValueError) as exc:  # wrong type reaching a comparison
        raise ConfigError(f"{prefix}: {exc}") from None


def to_mapping(cfg: Any) -> dict[str, Any]:
    """A config dataclass as plain, JSON/TOML-friendly data."""
    out = dataclasses.asdict(cfg)
    return _listify(out)


def _listify(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _listify(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_listify(v) for v in obj]
    return obj
