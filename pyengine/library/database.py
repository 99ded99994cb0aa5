"""The motion database: many clips in meters, at one frame rate, on one skeleton.

Every clip is converted on entry, so everything downstream (distances, graphs, the engine) can
assume meters, a single frame time and identical joint layouts:

- units: given per clip (``unit="cm"``) or detected from the rest-pose height and reported;
- frame rate: clips at another rate are resampled to the database's (slerp for rotations);
- skeleton: every clip must have the reference skeleton's joints and parents (an optional
  ``rename`` map helps); joint order and rotation orders are rewritten to the reference's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pyengine._core import (
    FRAME_TIME_RANGE,
    UNITS,
    Motion,
    SkeletonError,
    carrier_joint,
    load_bvh,
    load_bvh_many,
    unit_to_meters,
)
from pyengine.music.audio import TrackedBeats, track_file
from pyengine.tomlfile import TomlFileError, read_toml

if TYPE_CHECKING:
    from collections.abc import Iterable, Iterator, Mapping


class DatabaseError(ValueError):
    """A clip cannot join the database; the message names the clip and the reason. Where the
    fix is something to pass, ``command`` says it as the ``duet`` command line passes it
    (``--unit mm``); ``str()`` says it as Python does (``unit='mm'``)."""

    def __init__(self, message: str, *, python: str = "", command: str | None = None) -> None:
        super().__init__(message + python)
        self.command_line = message + (python if command is None else command)


def parse_unit(unit: str) -> tuple[str, float]:
    """``(canonical name, meters per unit)`` from the core's unit table, or DatabaseError."""
    try:
        return unit_to_meters(unit)
    except ValueError as e:
        raise DatabaseError(str(e)) from None


_MANIFEST: dict[str, dict[str, tuple[type, ...]]] = {
    "database": {"frame_rate": (int, float), "rename": (dict,), "root": (str,)},
    "clip": {
        "file": (str,),
        "name": (str,),
        "unit": (str, int, float),
        "bpm": (int, float),
        "beats_per_measure": (int,),
        "first_downbeat": (int, float),
        "style": (object,),  # checked with its own message below
    },
}
"""A manifest's tables and the keys each may hold, with their types."""


def _check_manifest(p: Path, doc: dict[str, Any]) -> None:
    """DatabaseError naming the file, the table and the key for an unknown table or key (a
    misspelt ``bmp`` was ignored) or a value of the wrong type."""
    for section, body in doc.items():
        keys = _MANIFEST.get(section)
        if keys is None:
            raise DatabaseError(
                f"{p}: unknown table [{section}] (a manifest has [database] and [[clip]])"
            )
        tables = body if section == "clip" else [body]
        if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
            raise DatabaseError(f"{p}: [{section}] is not a table")
        for k, table in enumerate(tables):
            where = f"[[clip]] number {k + 1}" if section == "clip" else f"[{section}]"
            for key, value in table.items():
                want = keys.get(key)
                if want is None:
                    raise DatabaseError(
                        f"{p}: {where}: unknown key {key!r} (known: {', '.join(keys)})"
                    )
                if isinstance(value, bool) or not isinstance(value, want):
                    raise DatabaseError(f"{p}: {where}: {key} = {value!r} has the wrong type")
            renames = table.get("rename", {}) if section == "database" else {}
            if not all(isinstance(v, str) for v in renames.values()):
                raise DatabaseError(f"{p}: [database] rename maps joint names to joint names")


@dataclass(frozen=True, slots=True)
class Music:
    """The music a clip was danced to: tempo, meter and where the first downbeat falls."""

    bpm: float
    beats_per_measure: int = 4
    first_downbeat: float = 0.0
    """Seconds from the clip's first frame to the first downbeat."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.bpm) and self.bpm > 0):
            raise DatabaseError(f"music tempo must be a positive number of BPM, got {self.bpm}")
        if self.beats_per_measure < 1:
            raise DatabaseError(
                f"beats per measure must be at least 1, got {self.beats_per_measure}"
            )
        if not (math.isfinite(self.first_downbeat) and self.first_downbeat >= 0):
            raise DatabaseError(f"first downbeat must be >= 0 s, got {self.first_downbeat}")

    @property
    def beat_seconds(self) -> float:
        """Seconds per beat."""
        return 60.0 / self.bpm

    @property
    def measure_seconds(self) -> float:
        """Seconds per measure."""
        return self.beats_per_measure * self.beat_seconds

    def frames_per_measure(self, frame_time: float) -> float:
        """Frames per measure at ``frame_time`` seconds per frame (not rounded)."""
        return self.measure_seconds / frame_time


TEMPO_AGREEMENT = 0.01
"""Claps and audio agree on a tempo within this fraction."""
DOWNBEAT_AGREEMENT = 0.03
"""Claps and audio agree on the first downbeat within this many seconds."""


@dataclass(frozen=True, slots=True)
class ClapBeats:
    """What a clip's claps say of its music (`Database.detect_beats`, the core's rule), and
    what the audio file beside it says, if there is one.
    """

    clip: str
    claps: tuple[float, ...]
    """Every clap found, seconds from the clip's first frame."""
    count_in: int
    """Claps in the steady run taken as the count-in (0 if none)."""
    bpm: float | None
    """Tempo of the count-in, one clap per beat."""
    first_downbeat: float | None
    """Seconds: the count-in's first clap."""
    audio: TrackedBeats | None = None
    """The beat tracking of the take's WAV file (same name, ``.wav``), when there is one."""
    audio_file: str | None = None
    """That file."""

    def music(self, beats_per_measure: int = 4) -> Music | None:
        """The clip's `Music` from its claps, else from its audio, or None."""
        if self.bpm is not None and self.first_downbeat is not None:
            return Music(self.bpm, beats_per_measure, self.first_downbeat)
        if self.audio is not None:
            return Music(self.audio.bpm, beats_per_measure, self.audio.first_downbeat)
        return None

    def disagreement(self) -> str | None:
        """How the claps and the audio disagree (tempo beyond `TEMPO_AGREEMENT`, downbeat
        beyond `DOWNBEAT_AGREEMENT`), or None when they agree or only one is known."""
        a = self.audio
        if a is None or self.bpm is None or self.first_downbeat is None:
            return None
        problems = []
        ratio = a.bpm / self.bpm - 1.0
        if abs(ratio) > TEMPO_AGREEMENT:
            problems.append(f"the audio's tempo is {a.bpm:.2f} BPM ({100 * ratio:+.1f}%)")
        # Compare the downbeats where they would be in the claps' first measure.
        gap = a.first_downbeat - self.first_downbeat
        if abs(gap) > DOWNBEAT_AGREEMENT:
            problems.append(
                f"the audio's first downbeat is {a.first_downbeat:.3f} s ({gap:+.3f} s)"
            )
        return "; ".join(problems) or None


@dataclass(frozen=True, slots=True)
class Clip:
    """One clip of the database, converted, with what was decided about it."""

    name: str
    motion: Motion
    """In meters, at the database frame time, on the database skeleton."""
    source: str
    source_frame_time: float
    unit: str
    """The unit of the source file: ``m``, ``cm``, ``mm`` or ``in``."""
    unit_detected: bool
    """True if the unit was guessed from the rest-pose height rather than given."""
    music: Music | None = None
    style: str | None = None
    """The dance style the clip is tagged with (what the `style` mode recognises)."""
    notes: tuple[str, ...] = field(default=())
    """Human-readable notes on conversions (units, resampling, skeleton mapping, glitches)."""
    glitches: tuple[tuple[int, int, str, float], ...] = ()
    """Frames of capture glitches: ``(start, end, joint, speed m/s)``, frames ``start..end``
    where ``joint`` moved faster than a body can (no edge of a graph plays them)."""

    @property
    def num_frames(self) -> int:
        """Frames after conversion."""
        return self.motion.num_frames

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return self.motion.duration


class Database:
    """Clips of one skeleton, in meters, at one frame rate.

    ``frame_time`` fixes the database rate; by default the first clip's rate is used.
    ``reference`` fixes the skeleton; by default the first clip's. ``rename`` maps joint names
    of incoming clips to the reference's names.
    """

    def __init__(
        self,
        frame_time: float | None = None,
        *,
        reference: Motion | None = None,
        rename: Mapping[str, str] | None = None,
        root: str | None = None,
    ) -> None:
        lo, hi = FRAME_TIME_RANGE
        if frame_time is not None and not (math.isfinite(frame_time) and lo <= frame_time <= hi):
            raise DatabaseError(
                f"a frame time of {frame_time} s is outside {lo} to {hi} s "
                f"({1 / hi:g} to {1 / lo:g} fps)"
            )
        self._frame_time = frame_time
        self._reference = reference
        self._rename = dict(rename or {})
        self.root = root
        """The joint named as carrying the body's translation and facing (the joints above it
        must never move), or None to detect it (`carrier`)."""
        self._clips: list[Clip] = []

    # -- building -------------------------------------------------------------------------

    def add(
        self,
        motion: Motion | str | Path,
        *,
        name: str | None = None,
        unit: str | None = None,
        music: Music | None = None,
        style: str | None = None,
    ) -> Clip:
        """Add one clip (a `Motion` or a BVH path), converting it; returns the stored clip.
        ``style`` tags it with a dance style (a non-empty name).
        Frames of capture glitches (a joint faster than a body moves, the core's rule) are
        found and reported in `Clip.glitches` and the notes."""
        m = motion if isinstance(motion, Motion) else load_bvh(motion)
        clip_name = name or Path(m.source).stem or f"clip{len(self._clips)}"
        if style is not None and not (isinstance(style, str) and style.strip()):
            raise DatabaseError(f"clip {clip_name!r}: style {style!r} is not a style name")
        if any(c.name == clip_name for c in self._clips):
            raise DatabaseError(f"clip {clip_name!r}: a clip with this name is already loaded")
        notes: list[str] = []
        was_detected = unit is None
        if unit is None:
            guess = m.unit_guess()  # the core decides, from the whole take
            unit = guess["unit"]
            if unit is None:
                raise DatabaseError(
                    f"clip {clip_name!r} ({m.source}): cannot tell its units: "
                    f"{guess['reasoning']}; ",
                    python="give unit="
                    + ", ".join(repr(u) for u in UNITS[:-1])
                    + f" or {UNITS[-1]!r}",
                    command=f"give --unit {', '.join(UNITS[:-1])} or {UNITS[-1]} (or `unit` "
                    "for the clip in the manifest)",
                )
            notes.append(f"units detected as {unit}: {guess['reasoning']}")
        name, factor = parse_unit(unit)
        converted = m.scaled(factor) if factor != 1.0 else m
        if self._reference is None:
            self._reference = converted
        missing = sorted(set(self._rename.values()) - set(self._reference.joint_names))
        if missing:
            # A rename to a joint the skeleton does not have maps nothing: a typo.
            raise DatabaseError(
                f"rename to {missing[0]!r}: the reference skeleton ({self._reference.source}) "
                "has no such joint"
            )
        if not converted.same_skeleton_layout(self._reference):
            try:
                converted = converted.conformed(self._reference, self._rename)
            except SkeletonError as e:
                raise DatabaseError(f"clip {clip_name!r} ({m.source}): {e}") from e
            notes.append("skeleton mapped to the reference layout")
        if self._frame_time is None:
            self._frame_time = converted.frame_time
        if abs(converted.frame_time - self._frame_time) > 1e-9 * self._frame_time:
            notes.append(
                f"resampled from {1 / converted.frame_time:.6g} to {1 / self._frame_time:.6g} fps"
            )
            converted = converted.resampled(self._frame_time)
        limit, glitches = converted.glitches()  # the core's rule, on the take in meters
        if glitches:
            where = ", ".join(f"{a}-{b - 1} ({j} {v:.0f} m/s)" for a, b, j, v in glitches)
            notes.append(f"capture glitches over {limit:.1f} m/s at frames {where}")
        clip = Clip(
            name=clip_name,
            motion=converted,
            source=m.source,
            source_frame_time=m.frame_time,
            unit=name,
            unit_detected=was_detected,
            music=music,
            style=None if style is None else style.strip(),
            notes=tuple(notes),
            glitches=tuple(glitches),
        )
        self._clips.append(clip)
        return clip

    def add_files(
        self,
        paths: Iterable[str | Path],
        *,
        unit: str | None = None,
        music: Music | None = None,
    ) -> list[Clip]:
        """Add BVH files and folders (every ``*.bvh`` inside, sorted), parsing them in parallel."""
        files = _expand(paths)
        motions = load_bvh_many(files)
        return [self.add(m, unit=unit, music=music) for m in motions]

    @classmethod
    def from_manifest(cls, path: str | Path, *, into: Database | None = None) -> Database:
        """A database described by a TOML manifest (or, with ``into``, its clips added to that
        database, whose rate and skeleton then rule).

        ``[database]`` may set ``frame_rate`` (fps), ``rename`` (a table) and ``root`` (the
        joint carrying the translation and facing, when a dummy joint above it is not quite
        still; detected otherwise); each ``[[clip]]``
        has ``file`` (relative to the manifest) and optionally ``name``, ``unit``, ``bpm``,
        ``beats_per_measure``, ``first_downbeat`` (seconds) and ``style`` (the dance style,
        which the `style` mode recognises and prefers).
        """
        p = Path(path)
        try:
            doc = read_toml(p)
        except TomlFileError as e:
            raise DatabaseError(str(e)) from e
        _check_manifest(p, doc)
        head = doc.get("database", {})
        rate = head.get("frame_rate")
        lo, hi = FRAME_TIME_RANGE
        if rate is not None and not (
            isinstance(rate, (int, float))
            and not isinstance(rate, bool)
            and math.isfinite(rate)
            and 1 / hi <= rate <= 1 / lo
        ):
            # Checked before any clip is resampled: 1e9 fps would allocate terabytes.
            raise DatabaseError(
                f"{p}: [database] frame_rate = {rate!r} is not a rate from "
                f"{1 / hi:g} to {1 / lo:g} fps"
            )
        root = head.get("root")
        if root is not None and not isinstance(root, str):
            raise DatabaseError(f"{p}: [database] root = {root!r} is not a joint name")
        if into is None:
            db = cls(1.0 / float(rate) if rate else None, rename=head.get("rename"), root=root)
        else:
            db = into
            db._rename.update(head.get("rename") or {})
        clips = doc.get("clip", [])
        if not clips:
            raise DatabaseError(f"{p}: the manifest lists no [[clip]] entries")
        for k, entry in enumerate(clips):
            if "file" not in entry:
                raise DatabaseError(f"{p}: [[clip]] number {k + 1} has no 'file'")
            music = None
            if "bpm" in entry:
                music = Music(
                    bpm=float(entry["bpm"]),
                    beats_per_measure=int(entry.get("beats_per_measure", 4)),
                    first_downbeat=float(entry.get("first_downbeat", 0.0)),
                )
            style = entry.get("style")
            if style is not None and not (isinstance(style, str) and style.strip()):
                raise DatabaseError(
                    f"{p}: [[clip]] number {k + 1} has style = {style!r}, not a style name"
                )
            db.add(
                p.parent / entry["file"],
                name=entry.get("name"),
                unit=entry.get("unit"),
                music=music,
                style=style,
            )
        return db

    @classmethod
    def load(
        cls, *sources: str | Path, unit: str | None = None, into: Database | None = None
    ) -> Database:
        """A database from a manifest (``.toml``), or from BVH files and folders; with
        ``into``, their clips are added to that database (its rate and skeleton rule)."""
        if len(sources) == 1 and Path(sources[0]).suffix == ".toml":
            return cls.from_manifest(sources[0], into=into)
        if len(sources) == 1 and (Path(sources[0]) / "manifest.toml").is_file():
            return cls.from_manifest(Path(sources[0]) / "manifest.toml", into=into)
        db = cls() if into is None else into
        db.add_files(sources, unit=unit)
        return db

    # -- reading --------------------------------------------------------------------------

    @property
    def clips(self) -> tuple[Clip, ...]:
        """The clips, in the order they were added."""
        return tuple(self._clips)

    @property
    def frame_time(self) -> float:
        """Seconds per frame of every clip."""
        if self._frame_time is None:
            raise DatabaseError("the database is empty: it has no frame rate yet")
        return self._frame_time

    @property
    def frame_rate(self) -> float:
        """Frames per second of every clip."""
        return 1.0 / self.frame_time

    @property
    def reference(self) -> Motion:
        """The clip whose skeleton every clip follows."""
        if self._reference is None:
            raise DatabaseError("the database is empty: it has no skeleton yet")
        return self._reference

    @property
    def joint_names(self) -> list[str]:
        """Joint names of the database skeleton."""
        return self.reference.joint_names

    @property
    def total_frames(self) -> int:
        """Frames over all clips."""
        return sum(c.num_frames for c in self._clips)

    def __len__(self) -> int:
        return len(self._clips)

    def __iter__(self) -> Iterator[Clip]:
        return iter(self._clips)

    def __getitem__(self, key: int | str) -> Clip:
        if isinstance(key, int):
            return self._clips[key]
        for c in self._clips:
            if c.name == key:
                return c
        raise KeyError(f"no clip named {key!r}; clips are {[c.name for c in self._clips]}")

    @property
    def carrier(self) -> str:
        """The joint read as the dancer's root: the root, or the joint carrying the
        translation and facing below a dummy root that never moves."""
        if not self._clips:
            return self.root or ""
        if self.root is not None:
            if self.root not in self.joint_names:
                raise DatabaseError(
                    f"the database names {self.root!r} as its root, a joint the skeleton "
                    "does not have"
                )
            return self.root
        return self.joint_names[carrier_joint([c.motion for c in self._clips])]

    def detect_beats(self, audio: bool = True) -> list[ClapBeats]:
        """Per clip, the tempo and first downbeat its claps give (hands meeting at speed at a
        steady interval; see the core's `claps` rule) and, with ``audio``, what beat tracking
        the WAV file beside its take finds (`pyengine.music.audio.track_file`)."""
        out = []
        for c in self._clips:
            found = c.motion.claps()
            run = found["count_in"]
            wav = _beside(Path(c.source), ".wav") if audio else None
            beats = c.music.beats_per_measure if c.music is not None else 4
            out.append(
                ClapBeats(
                    clip=c.name,
                    claps=tuple(found["times"]),
                    count_in=0 if run is None else run[1] - run[0],
                    bpm=found["bpm"],
                    first_downbeat=found["first_downbeat"],
                    audio=None if wav is None else track_file(wav, beats),
                    audio_file=None if wav is None else str(wav),
                )
            )
        return out

    def report(self) -> list[str]:
        """One line per clip: frames, duration, source rate and unit, music, conversions;
        first, the dancer's root when it is not the skeleton's."""
        lines = []
        carrier = self.carrier
        if self._clips and carrier != self.joint_names[0]:
            lines.append(
                f"the dancer's root is {carrier!r}: {self.joint_names[0]!r} above it never moves"
            )
        for c in self._clips:
            music = (
                f", {c.music.bpm:g} BPM {c.music.beats_per_measure}/4"
                if c.music is not None
                else ""
            )
            how = "detected" if c.unit_detected else "given"
            style = f", style {c.style}" if c.style is not None else ""
            notes = f" [{'; '.join(c.notes)}]" if c.notes else ""
            lines.append(
                f"{c.name}: {c.num_frames} frames, {c.duration:.2f} s, source "
                f"{1 / c.source_frame_time:.6g} fps in {c.unit} ({how}){music}{style}{notes}"
            )
        return lines


def _beside(take: Path, suffix: str) -> Path | None:
    """The file beside ``take`` with its name and ``suffix`` (any case), if there is one."""
    for s in (suffix, suffix.upper()):
        p = take.with_suffix(s)
        if p.is_file():
            return p
    return None


def _expand(paths: Iterable[str | Path]) -> list[Path]:
    files: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            found = sorted(q for q in p.rglob("*") if q.suffix.lower() == ".bvh" and q.is_file())
            if not found:
                raise DatabaseError(f"{p}: folder holds no .bvh files")
            files.extend(found)
        elif p.is_file():
            files.append(p)
        else:
            raise DatabaseError(f"{p}: no such file or folder")
    return files
