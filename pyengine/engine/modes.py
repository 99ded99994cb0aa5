"""The registry of improvisation modes: built-in (native) ones and Python plugins alike.

A plugin is a small class with a ``choose(candidates, context)`` method; register it with
`register_mode` or through the entry-point group ``pyengine.modes`` of an installed package
(see docs/writing-a-mode.md). The engine calls it at every decision point.
"""

from __future__ import annotations

import math
import random
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from pyengine import _core
from pyengine.records import ClockState, ModeSpec, ParamSpec, Qualities

if TYPE_CHECKING:
    from collections.abc import Sequence

ENTRY_POINT_GROUP = "pyengine.modes"


@dataclass(frozen=True)
class Candidate:
    """One possible next edge, as a mode sees it."""

    index: int
    """Position in the candidate list (what `choose` returns)."""
    edge: int
    path: npt.NDArray[np.float64]
    """Predicted root ``(x, z, heading)`` on the stage at every frame of the edge and at its end."""
    annotations: Mapping[str, Any]
    """The edge's annotations (see `MotionGraph.edge`): duration, displacement, speeds, energy
    (read from the graph when first used)."""

    @property
    def end(self) -> tuple[float, float]:
        """Where the root is predicted to be when the edge ends."""
        return float(self.path[-1, 0]), float(self.path[-1, 1])


@dataclass(frozen=True)
class Context:
    """What a mode knows when it decides."""

    time: float
    tick: int
    stage: tuple[float, float]
    """Stage width and depth, meters, centred at the origin."""
    dancer: tuple[float, float, float]
    """The dancer's root ``(x, z, heading)`` now."""
    performer: tuple[float, float] | None
    performer_velocity: tuple[float, float] | None
    performer_stale: bool
    target: tuple[float, float] | None
    beat: float | None
    """Phase within the measure (0..1) in a measure-synchronous graph, else None."""
    params: Mapping[str, Any]
    """The mode's parameters, as given to `Engine.set_mode`."""
    rng: random.Random = field(repr=False)
    """A generator seeded from the engine's seed: use it, so runs stay reproducible."""
    clock: ClockState | None = None
    """The beat clock's reading now (tempo, meter, phase of the live music), if the show
    has a clock."""
    performer_qualities: Qualities | None = None
    """How the performer moves now (`Qualities`, smoothed over the engine's quality window),
    when the engine knows the performer's skeleton; a candidate's own are in
    ``candidate.annotations["qualities"]``, defined the same way."""
    performer_history: tuple[tuple[float, Qualities], ...] = ()
    """``(time, qualities)`` of the performer every `PERFORMER_HISTORY_STEP` s over the last
    `HISTORY` s, oldest first."""
    facing: float | None = None
    """Radians (0 to pi) the dancer's front turns from facing the performer."""
    performer_facing: float | None = None
    """Radians (0 to pi) the performer's front turns from facing the dancer, when their
    skeleton is known."""
    others_at: Callable[[float], tuple[tuple[float, float, float], ...]] | None = field(
        default=None, repr=False
    )
    """In an ensemble, where the other dancers will be ``t`` seconds from now, each
    ``(x, z, slack)`` meters: exactly, along their committed moves; past a move's end at its
    end, ``slack`` meters less sure (the built-in modes keep ``min_distance`` from them so)."""

    def on_stage(self, x: float, z: float) -> bool:
        """Whether ``(x, z)`` is inside the stage."""
        return abs(x) <= self.stage[0] / 2 and abs(z) <= self.stage[1] / 2


HISTORY = 10.0
"""Seconds of the performer's qualities a `Context` holds."""
PERFORMER_HISTORY_STEP = _core.PERFORMER_HISTORY_STEP
"""Seconds between them (the core remembers them so)."""


@runtime_checkable
class Mode(Protocol):
    """What a plugin implements. ``choose`` returns the index of a candidate, or
    ``(index, scores)`` with one score per candidate for the monitor. An attribute
    ``keep_clear`` (``True``, or a mapping of the ``avoid`` mode's parameters; on the class or
    set by ``__init__``) slides the dancer's path out of other bodies' way as the built-in
    modes do (`Engine.set_mode`)."""

    def choose(
        self, candidates: Sequence[Candidate], context: Context
    ) -> int | tuple[int, Sequence[float]]: ...


BUILTIN: dict[str, ModeSpec] = {
    m["name"]: ModeSpec(m["name"], m["doc"], tuple(ParamSpec(**p) for p in m["params"]))
    for m in _core.builtin_modes()
}
"""The built-in (native) modes with their parameters, read from the core's table."""

_PLUGINS: dict[str, Callable[..., Mode]] = {}
_loaded_entry_points = False


def register_mode(name: str) -> Callable[[type], type]:
    """Class decorator: make a mode available to `Engine.set_mode` under ``name``.

    The class is instantiated with the keyword parameters given to ``set_mode``.
    """

    def deco(cls: type) -> type:
        if name in BUILTIN:
            raise ValueError(f"mode {name!r} is built in and cannot be replaced")
        if not callable(getattr(cls, "choose", None)):
            raise TypeError(f"mode {name!r}: {cls.__name__} has no choose(candidates, context)")
        _PLUGINS[name] = cls
        return cls

    return deco


def unregister_mode(name: str) -> None:
    """Remove a plugin mode (tests, reloading)."""
    _PLUGINS.pop(name, None)


def load_entry_points(force: bool = False) -> None:
    """Import the modes installed packages declare under ``pyengine.modes``.

    A plugin that fails to import is reported with a warning and skipped.
    """
    global _loaded_entry_points
    if _loaded_entry_points and not force:
        return
    _loaded_entry_points = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            cls = ep.load()
        except Exception as e:  # any import failure of a third-party plugin
            warnings.warn(
                f"mode plugin {ep.name!r} ({ep.value}) failed to import: {e}",
                RuntimeWarning,
                stacklevel=2,
            )
            continue
        if ep.name in BUILTIN:
            warnings.warn(
                f"mode plugin {ep.name!r} would replace a built-in mode; ignored",
                RuntimeWarning,
                stacklevel=2,
            )
            continue
        _PLUGINS.setdefault(ep.name, cls)


def available_modes() -> dict[str, str]:
    """Every mode name with a one-line description."""
    load_entry_points()
    out = {n: m.doc for n, m in BUILTIN.items()}
    for name, cls in sorted(_PLUGINS.items()):
        doc = (getattr(cls, "__doc__", None) or "plugin").strip().splitlines()[0]
        out[name] = doc
    return out


def plugin(name: str) -> Callable[..., Mode] | None:
    """The plugin class registered as ``name``, if any."""
    load_entry_points()
    return _PLUGINS.get(name)


def nearest(candidates: Sequence[Candidate], x: float, z: float) -> int:
    """Index of the candidate whose end is nearest to ``(x, z)`` (a helper for plugins)."""
    return min(candidates, key=lambda c: math.dist(c.end, (x, z))).index
