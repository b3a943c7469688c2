"""Named implementations of one role: the built-in ones and those of installed plug-ins.

A :class:`Registry` maps a name (``tbd.filter = "local"``, ``detect.detector = "peaks"``) to
a :class:`Spec`: where the implementation lives (``"module:attribute"``) and, for a temporal
filter, the default detection threshold of its statistic and whether its chain runs behind
the clutter front end. The built-in specs are one tuple per role (:data:`saa.tbd.base.FILTERS`,
:data:`saa.detect.base.DETECTORS`); a user's package adds one through an entry-point group of
its metadata, as Stone Soup's plug-ins do::

    [project.entry-points."saa.detectors"]
    brightest = "mypkg.detect:BrightestPixel"

The group is read only when a name is not built in (or when every name is listed), and a
plug-in is imported only when its name is asked for. A plug-in's class may carry the spec's
figures as class attributes (``default_threshold``, ``clutter_front_end``). Every failure
(a plug-in that does not import, a name claimed twice) is a :class:`~saa.core.errors.ConfigError`
naming the plug-in.
"""

from __future__ import annotations

import importlib
import importlib.metadata
from dataclasses import dataclass
from typing import Any, Iterator, Sequence

from .errors import ConfigError
from .validate import note_allowed

__all__ = ["Registry", "Spec"]


@dataclass(frozen=True)
class Spec:
    """One named implementation.

    Attributes
    ----------
    name : str
        The name a config selects it by.
    target : str
        ``"package.module:attribute"``, imported by :meth:`load`.
    threshold : float or None
        Temporal filters: the default detection threshold of the statistic (None: none
        known; the config must set ``detect.threshold``).
    clutter_front_end : bool
        Temporal filters: the chain runs behind the clutter front end
        (:meth:`saa.pipeline.config.PipelineConfig.with_filter`).
    plugin : str
        The distribution that registered it (``""``: built in).
    """

    name: str
    target: str
    threshold: float | None = None
    clutter_front_end: bool = False
    plugin: str = ""

    def load(self) -> Any:
        """The implementation (a class), imported now."""
        module, _, attr = self.target.partition(":")
        try:
            obj: Any = importlib.import_module(module)
            for part in attr.split(".") if attr else ():
                obj = getattr(obj, part)
        except Exception as exc:  # a plug-in's own import error, reported with its name
            raise ConfigError(f"{self._who()}: cannot load {self.target!r} ({type(exc).__name__}: {exc})") from None
        return obj

    def _who(self) -> str:
        return f"plug-in {self.name!r} of {self.plugin}" if self.plugin else f"{self.name!r}"


class Registry:
    """The implementations of one role, by name (see the module docstring).

    Parameters
    ----------
    group : str
        The entry-point group plug-ins register under, e.g. ``"saa.filters"``.
    role : str
        What an implementation is, for messages (``"filter"``).
    builtin : sequence of Spec
        The built-in implementations, in the order they are listed.

    Examples
    --------
    >>> r = Registry("saa.examples", "example", [Spec("a", "math:sqrt")])
    >>> "a" in r, r.load("a")(4.0)
    (True, 2.0)
    """

    def __init__(self, group: str, role: str, builtin: Sequence[Spec]) -> None:
        self.group = group
        self.role = role
        self.builtin: dict[str, Spec] = {s.name: s for s in builtin}
        self._plugins: dict[str, importlib.metadata.EntryPoint] | None = None
        self._loaded: dict[str, Spec] = {}

    def refresh(self) -> None:
        """Read the entry-point group again on next use (after installing a plug-in)."""
        self._plugins = None
        self._loaded.clear()

    def plugins(self) -> dict[str, importlib.metadata.EntryPoint]:
        """The group's entry points by name (read once, not imported)."""
        if self._plugins is None:
            found: dict[str, importlib.metadata.EntryPoint] = {}
            for ep in importlib.metadata.entry_points(group=self.group):
                dist = getattr(ep.dist, "name", "?") if ep.dist is not None else "?"
                if ep.name in self.builtin:
                    raise ConfigError(f"plug-in {ep.name!r} of {dist} ({self.group}): "
                                      f"the name of a built-in {self.role}")
                found.setdefault(ep.name, ep)
            self._plugins = found
        return self._plugins

    def names(self) -> tuple[str, ...]:
        """Every name: the built-in ones, then the plug-ins' (sorted)."""
        return tuple(self.builtin) + tuple(sorted(self.plugins()))

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __contains__(self, name: object) -> bool:
        return name in self.builtin or (isinstance(name, str) and name in self.plugins())

    def check(self, field: str, name: Any) -> None:
        """Raise ConfigError naming ``field`` unless ``name`` is known (built-in first)."""
        note_allowed(field, f"one of {'|'.join(self.builtin)} or a plug-in's ({self.group})")
        if name in self:
            return
        raise ConfigError(f"{field}: must be one of {'|'.join(self.names())}, got {name!r}")

    def get(self, name: str) -> Spec:
        """The spec of ``name``; a plug-in's is made from its loaded class's attributes."""
        spec = self.builtin.get(name) or self._loaded.get(name)
        if spec is not None:
            return spec
        self.check(self.role, name)
        ep = self.plugins()[name]
        dist = getattr(ep.dist, "name", "?") if ep.dist is not None else "?"
        spec = Spec(name, ep.value, plugin=f"{dist} ({self.group})")
        obj = spec.load()
        thr = getattr(obj, "default_threshold", None)
        spec = Spec(name, ep.value, None if thr is None else float(thr),
                    bool(getattr(obj, "clutter_front_end", False)), spec.plugin)
        self._loaded[name] = spec
        return spec

    def load(self, name: str) -> Any:
        """The implementation registered as ``name``."""
        return self.get(name).load()
