"""A show (the engine side): the engine with its performer source, publishing, control
channel and recording.

`Show.run` is the real-time loop of `duet run` and `duet demo`. On every tick the snapshot
goes to in-process frontends (`latest`) and, when publishing, out on a ZeroMQ PUB socket that
never blocks (a slow or absent subscriber loses old snapshots; the engine never waits). Control
commands (mode and parameters, target, pause, resume, status) are read and decoded on the
control channel's own thread (`pyengine.show.channel`) and applied by the engine's own loop
between ticks, a bounded number at a time, so they need no locks and no request stalls a tick.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import threading
import time
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import zmq

from pyengine._core import DOWNSTAGE, BvhWriter, global_to_local
from pyengine.records import ModeSpec, OutputState, Telemetry
from pyengine.show.addresses import control_address
from pyengine.show.channel import PER_TICK, ControlChannel, harden, raise_fd_limit
from pyengine.show.control import (
    Cue,
    GesturesOn,
    MapGesture,
    Modes,
    Pause,
    Reply,
    Request,
    Resume,
    Seek,
    SetMode,
    SetTarget,
    Speed,
    Status,
    Step,
    Tap,
)
from pyengine.show.keys import authenticator, is_loopback, load_server_keys, secure_server
from pyengine.show.outputs import Rate
from pyengine.show.wire import assemble, pack_dancers

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from zmq.auth.thread import ThreadAuthenticator

    from pyengine.engine.engine import Engine
    from pyengine.engine.ensemble import Ensemble
    from pyengine.natnet.client import NatNetClient
    from pyengine.natnet.server import ReplayServer
    from pyengine.natnet.skeleton import PerformerPose, PerformerSkeleton
    from pyengine.records import TickSnapshot
    from pyengine.show.log import LogWriter
    from pyengine.show.outputs import Output


def dancer_take(record: str | Path, name: str) -> Path:
    """Where dancer ``name``'s take goes when an ensemble records to ``record``: beside it,
    the dancer's name after the stem (``take.bvh`` gives ``take-dancer1.bvh``)."""
    p = Path(record)
    return p.with_name(f"{p.stem}-{name}{p.suffix or '.bvh'}")


def apply_request(e: Ensemble, request: Request, modes: tuple[ModeSpec, ...] = ()) -> Reply:
    """Apply one control request to ``e``: the show's and a replay's one rule. The reply says
    the addressed dancer's state (the first dancer's when the request names none), or what
    failed; ``modes`` answers `Modes`."""
    about = e.lead
    try:
        match request:
            case SetMode(name, params, dancer):
                e.set_mode(name, dancer, **params)
                about = e.addressed(dancer)[0]
            case SetTarget(target, dancer):
                e.set_target(target, dancer)
                about = e.addressed(dancer)[0]
            case Pause():
                e.paused = True
            case Resume():
                e.paused = False
            case Tap():
                e.tap()
            case Cue():
                e.cue()
            case MapGesture(name, action):
                e.map_gesture(name, action)
            case GesturesOn(on):
                e.gesture_actions_on = on
            case Status(dancer):
                about = e.addressed(dancer)[0]
            case Modes():
                pass
            case Seek() | Speed() | Step():
                return Reply(
                    ok=False,
                    error="seek, speed and step are for a replay (duet replay LOG --frontend "
                    "...); this is a live show",
                )
    except (ValueError, TypeError) as err:
        return Reply(ok=False, error=f"{type(err).__name__}: {err}")
    return state_reply(e, about, e.paused, modes if isinstance(request, Modes) else ())


def state_reply(
    e: Ensemble, about: Engine, paused: bool, modes: tuple[ModeSpec, ...] = ()
) -> Reply:
    """A request's answer: the tick, ``about``'s mode and target, whether paused, every
    dancer's name (and ``modes``, for `Modes`)."""
    return Reply(
        ok=True,
        tick=e.tick,
        mode=about.mode,
        paused=paused,
        target=about.target,
        dancer=about.name,
        dancers=tuple(d.name for d in e.dancers),
        modes=modes,
    )


class _LoggedPerformer:
    """What `follow` hands the engine, logged first (the show log's performer inputs)."""

    def __init__(self, log: LogWriter, ensemble: Ensemble) -> None:
        self.log, self.ensemble = log, ensemble

    def body(self, skeleton: PerformerSkeleton, rest: npt.NDArray[np.float32]) -> None:
        from pyengine.show.log import PerformerBody

        self.log.write(
            PerformerBody(
                self.ensemble.tick,
                tuple(skeleton.names),
                np.asarray(rest, dtype=np.float32),
                tuple(skeleton.parents),
                np.asarray(skeleton.offsets, dtype=np.float64),
            )
        )

    def frame(
        self, pose: PerformerPose, position: tuple[float, float], velocity: tuple[float, float]
    ) -> None:
        from pyengine.show.log import PerformerFrame

        self.log.write(
            PerformerFrame(
                self.ensemble.tick,
                self.log.now(),
                pose.frame_number,
                (float(position[0]), float(position[1])),
                (float(velocity[0]), float(velocity[1])),
                np.asarray(pose.positions, dtype=np.float32),
                np.asarray(pose.local_rotations, dtype=np.float32),
                np.asarray(pose.local_translations, dtype=np.float32),
                pose.timecode,
                pose.timecode_subframe,
            )
        )


class Show:
    """Run ``engine`` (one dancer, or an `Ensemble`) live: performer from ``client``,
    snapshots published on ``publish`` (None: not at all), control on ``control`` (default:
    the port after ``publish``), the virtual dancers recorded to ``record`` (one dancer), or
    one take per dancer beside it named after each (``take-dancer1.bvh``, ...).

    ``keys`` (a folder made by ``duet keys``) encrypts both channels with CURVE and admits only
    the authorized frontends. Binding either beyond loopback without keys is refused unless
    ``insecure`` says the operator means it (anyone on the network could steer the show)."""

    def __init__(
        self,
        engine: Engine | Ensemble,
        *,
        client: NatNetClient | None = None,
        server: ReplayServer | None = None,
        source: str = "none",
        publish: str | None = None,
        control: str | None = None,
        record: str | Path | None = None,
        keys: str | Path | None = None,
        insecure: bool = False,
        outputs: Sequence[Output] = (),
        log: LogWriter | None = None,
        motive_take: str | None = None,
    ) -> None:
        from pyengine.engine.ensemble import Ensemble
        from pyengine.natnet.client import follow

        self.outputs = list(outputs)
        """The stage outputs every tick is sent to (`pyengine.show.outputs`)."""
        self.ensemble = engine if isinstance(engine, Ensemble) else Ensemble([engine])
        """Every dancer of the show (one, for a single engine)."""
        # A request wakes the loop: it is answered between ticks at once, not a tick later.
        self._waker = threading.Event()
        self.ensemble.waker = self._waker
        self.engine = self.ensemble.lead
        """The first dancer."""
        self.client, self.server, self.source = client, server, source
        self._ctx: zmq.Context[zmq.Socket[bytes]] | None = None
        self._pub: zmq.Socket[bytes] | None = None
        self._control: ControlChannel | None = None
        self._auth: ThreadAuthenticator | None = None
        self.publish_address = publish
        self.control_address: str | None = None
        self.secure = False
        """Both channels are encrypted and only authorized frontends get in."""
        if publish is not None:
            control = control or control_address(publish)
            server_keys = None if keys is None else load_server_keys(keys)
            exposed = [a for a in (publish, control) if not is_loopback(a)]
            if exposed and server_keys is None and not insecure:
                raise OSError(
                    f"refusing to listen on {exposed[0]} without keys: anyone on that network "
                    "could watch and steer the show. Make keys with `duet keys DIR` and pass "
                    "--keys DIR (or [publish] keys), or pass --insecure on a closed network"
                )
            raise_fd_limit()
            self._ctx = zmq.Context()
            what = publish
            try:
                if server_keys is not None:
                    self._auth = authenticator(self._ctx, server_keys)
                    self.secure = True
                self._pub = self._ctx.socket(zmq.PUB)
                harden(self._pub)
                self._pub.setsockopt(zmq.SNDHWM, 4)
                if server_keys is not None:
                    secure_server(self._pub, server_keys)
                self._pub.bind(publish)
                # The port bound, where the address asked for any (":0").
                self.publish_address = self._pub.getsockopt_string(zmq.LAST_ENDPOINT)
                what = control
                self._control = ControlChannel(
                    self._ctx, control, server_keys, wake=self._waker.set
                )
                self.control_address = self._control.address
            except zmq.ZMQError as e:
                self.close()
                raise OSError(f"cannot publish on {what}: {e} (is another engine running?)") from e
        graph = self.ensemble.graph
        ref = graph.clip_motion(0)
        self.parents = tuple(int(p) for p in ref.parents)
        self.carrier = list(graph.joint_names).index(graph.carrier)
        from pyengine.engine.modes import BUILTIN, available_modes

        # Plugins register when imported, before a show starts: the list is read once.
        self._modes = tuple(available_modes())
        self._mode_specs = tuple(
            BUILTIN.get(name) or ModeSpec(name, doc, ()) for name, doc in available_modes().items()
        )
        self._rate = Rate()
        self._lock = threading.Lock()
        self._latest: tuple[TickSnapshot, Telemetry] | None = None
        self._stop = threading.Event()
        self._requests: collections.deque[tuple[Request, Callable[[Reply], object] | None]] = (
            collections.deque()
        )
        self._last_paused_send = 0.0
        self._shown_paused = False
        self._budget = (-1, PER_TICK)
        """Requests still to be applied before the next tick: (the tick, how many)."""
        self._paused_since: float | None = None
        self.paused_seconds = 0.0
        """Wall seconds the show has stood paused (they count towards `run`'s seconds)."""
        self.published = 0
        self.dropped = 0
        self._output_failures: dict[int, int] = {}
        self._output_errors: dict[int, str] = {}
        self.recorders: dict[str, BvhWriter] = {}
        """Each dancer's take by name, on the database skeleton, one frame per tick."""
        self.record_error: str | None = None
        self.log_error: str | None = None
        """Why the show log stopped early (a failed write), or None."""
        """Why a recording stopped early (a failed write), or None."""
        if record is not None:
            names = [d.name for d in self.ensemble.dancers]
            try:
                for name in names:
                    path = record if len(names) == 1 else dancer_take(record, name)
                    self.recorders[name] = BvhWriter(path, ref, graph.frame_time)
            except (OSError, ValueError):
                self.close()
                raise
        self.log = log
        """The show log every input and tick goes to (`pyengine.show.log`), or None."""
        self._packed: tuple[TickSnapshot, bytes, list[bytes]] | None = None
        observer = None
        if log is not None:
            from pyengine.show.log import KEYFRAME_SECONDS

            self._keyframe_every = max(1, round(KEYFRAME_SECONDS / self.ensemble.graph.frame_time))
            # First of the tick's subscribers: a tick's snapshot is logged before the inputs
            # that come after it (the performer's next frame), as the engine saw them.
            self._log_sub = self.ensemble.subscribe(self._log_tick)
            self.ensemble.observe_pauses(self._log_paused)
            observer = _LoggedPerformer(log, self.ensemble)
            clock = self.ensemble.clock
            if clock is not None and not clock.replayable:
                from pyengine.show.log import LoggingClock

                self.ensemble.clock = LoggingClock(clock, log, lambda: self.ensemble.tick)  # type: ignore[assignment]
        self._follow = follow(self.ensemble, client, observer) if client is not None else None
        self.motive_recording = False
        """Motive is recording its own take (``motive_take``), asked by this show."""
        if motive_take is not None:
            self._start_motive_take(motive_take)
        self._sub = self.ensemble.subscribe(self._on_tick)

    # -- the engine thread ----------------------------------------------------------------

    def telemetry(self) -> Telemetry:
        perf_parents = None
        if self.client is not None and self.client.skeleton is not None:
            perf_parents = self.client.skeleton.parents
        return Telemetry(
            target_rate=1.0 / self.ensemble.graph.frame_time,
            actual_rate=self._rate.value(time.monotonic()),
            paused=self.ensemble.paused,
            stage=self.ensemble.stage,
            beats_per_measure=self.ensemble.graph.measure_beats,
            parents=self.parents,
            performer_parents=perf_parents,
            carrier=self.carrier,
            downstage=(DOWNSTAGE[0], DOWNSTAGE[1]),
            natnet=None if self.client is None else self.client.stats(),
            source=self.source,
            outputs=tuple(self._output_state(i) for i in range(len(self.outputs))),
            dancers=self.ensemble.dancers,
            modes=self._modes,
        )

    def _on_tick(self, snap: TickSnapshot) -> None:
        self._rate.tick(time.monotonic())
        for i, out in enumerate(self.outputs):
            try:
                out.send(snap)  # never blocks; counts what it could not send
            except Exception as e:  # an output's own fault must not take the show's handler
                self._output_failed(i, e)
        tel = self.telemetry()
        with self._lock:
            self._latest = (snap, tel)
        for dancer in snap.dancers:
            if dancer.dancer in self.recorders:
                self._record(dancer)
        self._send(snap, tel)

    def _output_failed(self, i: int, e: Exception) -> None:
        n = self._output_failures.get(i, 0) + 1
        self._output_failures[i] = n
        what = f"{type(e).__name__}: {e}"
        self._output_errors[i] = what
        if n == 1:  # said once; the count goes on in the telemetry
            self._warn(f"output {i + 1} failed ({what}); the show goes on")

    def _output_state(self, i: int) -> OutputState:
        out = self.outputs[i]
        try:
            state = out.state()
        except Exception as e:
            self._output_failed(i, e)
            state = OutputState(
                kind=type(out).__name__, target="?", rate=0.0, bundles=0, datagrams=0, dropped=0
            )
        n = self._output_failures.get(i, 0)
        if n == 0:
            return state
        return dataclasses.replace(state, failures=n, last_error=self._output_errors[i])

    @property
    def recorder(self) -> BvhWriter | None:
        """The first dancer's take, while it is being recorded."""
        return self.recorders.get(self.engine.name)

    def _record(self, snap: TickSnapshot) -> None:
        recorder = self.recorders[snap.dancer]
        rot, trans = global_to_local(
            self.parents,
            snap.positions.astype(np.float64),
            snap.rotations.astype(np.float64),
        )
        try:
            recorder.append_local(rot.astype(np.float64), trans.astype(np.float64))
        except (OSError, ValueError) as e:
            # This recorder stops, loudly; the show (ticks, publishing, control, the other
            # dancers' takes) goes on.
            self.record_error = f"recording {recorder.path} stopped: {e}"
            self._warn(self.record_error)
            warnings.warn(self.record_error, RuntimeWarning, stacklevel=2)
            with contextlib.suppress(OSError):
                recorder.close()
            del self.recorders[snap.dancer]

    def _start_motive_take(self, name: str) -> None:
        """Ask Motive to record a take named ``name`` (NatNet's ``SetRecordTakeName`` and
        ``StartRecording``), so its take and the show log line up; said if it will not."""
        if self.client is None:
            self._warn("--motive-record: no Motive to ask (the performer is not from NatNet)")
            return
        named = self.client.request(f"SetRecordTakeName,{name}", timeout=2.0)
        started = self.client.request("StartRecording", timeout=2.0)
        if named == 0 and started == 0:
            self.motive_recording = True
        else:
            self._warn(f"Motive did not start recording the take {name!r} ({named}, {started})")

    def event(self, text: str) -> None:
        """Log ``text``, something that happened around the show (a frontend came or went);
        from any thread (the log's queue takes it)."""
        if self.log is not None:
            from pyengine.show.log import Event

            self.log.write(Event(self.ensemble.tick, self.log.now(), text))

    def _warn(self, note: str) -> None:
        """Show ``note`` in the next snapshots, logged: a note is an input of the snapshot."""
        if self.log is not None:
            from pyengine.show.log import Note

            self.log.write(Note(self.ensemble.tick, note))
        self.ensemble.warn(note)

    def _pack(self, snap: TickSnapshot) -> tuple[bytes, list[bytes]]:
        """``snap`` packed whole and a dancer at a time, once for the log and the wire."""
        if self._packed is None or self._packed[0] is not snap:
            self._packed = (snap, *pack_dancers(snap))
        return self._packed[1], self._packed[2]

    def _log_tick(self, snap: TickSnapshot) -> None:
        assert self.log is not None
        from pyengine.show.log import Tick, motion_digest

        key = self.log.tick == 0 or snap.tick % self._keyframe_every == 0
        self.log.tick = snap.tick
        digests = tuple(motion_digest(d) for d in snap.dancers)
        whole = self._pack(snap)[0] if key else None
        self.log.write(Tick(snap.tick, self.log.now(), time.time(), digests, whole))
        if self.log.error is not None and self.log_error is None:
            self.log_error = self.log.error
            self._warn(self.log.error)
            warnings.warn(self.log.error, RuntimeWarning, stacklevel=2)

    def _log_paused(self, seconds: float) -> None:
        assert self.log is not None
        from pyengine.show.log import Paused

        self.log.write(Paused(self.ensemble.tick, seconds))

    def _send(self, snap: TickSnapshot, tel: Telemetry) -> None:
        if self._pub is None:
            return
        try:
            self._pub.send(assemble(self._pack(snap)[0], tel), zmq.NOBLOCK)
            self.published += 1
        except zmq.Again:
            self.dropped += 1  # a subscriber fell behind: it loses this one, we go on

    def submit(self, request: Request, answer: Callable[[Reply], object] | None = None) -> None:
        """Queue a control request from another thread (an in-process frontend); the engine's
        loop applies it between ticks, exactly as one from the network, and calls
        ``answer(reply)`` on its own thread (so ``answer`` must not block)."""
        self._requests.append((request, answer))
        self._waker.set()

    def _poll(self) -> bool:
        """Between ticks: answer control requests, at most `PER_TICK` between two ticks (the
        rest wait for the next, so no flood stalls the show); True to stop."""
        tick = self.ensemble.tick
        if tick != self._budget[0] or self.ensemble.paused:
            self._budget = (tick, PER_TICK)  # paused, every wake-up is a tick's worth
        left = self._budget[1]
        handled = 0
        for _ in range(min(left, len(self._requests))):
            request, answer = self._requests.popleft()
            reply = self.handle(request)
            handled += 1
            if answer is not None:
                try:
                    answer(reply)
                except Exception as e:  # a frontend's callback must not take the show
                    self._warn(f"a frontend's answer failed: {e!r}")
            elif not reply.ok:
                self._warn(f"control request failed: {reply.error}")
        if self._control is not None:
            for route, request in self._control.take(left - handled):
                self._control.reply(route, self.handle(request))
                handled += 1
        self._budget = (tick, left - handled)
        if self.ensemble.paused or self._shown_paused:
            now = time.monotonic()
            if self._paused_since is not None:
                self.paused_seconds += now - self._paused_since
            self._paused_since = now if self.ensemble.paused else None
            if handled or now - self._last_paused_send > 0.1:
                # No ticks come while paused: what the requests changed (the pause itself, a
                # mode, a target) is shown by the latest tick made again, in process and on
                # the wire, and a reconnecting frontend is kept informed.
                self._last_paused_send = now
                snap, tel = self.ensemble.refresh(), self.telemetry()
                with self._lock:
                    self._latest = (snap, tel)
                self._send(snap, tel)
            self._shown_paused = self.ensemble.paused
        return self._stop.is_set()

    def handle(self, request: Request) -> Reply:
        """Apply one control request; the reply says the addressed dancer's state (the first
        dancer's when the request names none), or what failed. Logged, with its reply."""
        reply = apply_request(self.ensemble, request, self._mode_specs)
        if self.log is not None:
            from pyengine.show.control import request_map
            from pyengine.show.log import Command

            self.log.write(Command(self.ensemble.tick, self.log.now(), request_map(request), reply))
        return reply

    # -- running ----------------------------------------------------------------------------

    def latest(self) -> tuple[TickSnapshot, Telemetry] | None:
        """The newest snapshot and telemetry (for frontends in this process)."""
        with self._lock:
            return self._latest

    def run(self, seconds: float | None = None, realtime: bool = True) -> None:
        """The real-time loop, until ``seconds`` (the show's time danced plus the time it
        stood paused: a paused show ends too), `stop` or Ctrl-C."""
        dt = self.ensemble.graph.frame_time

        def stop() -> bool:
            if self._poll():
                return True
            return (
                seconds is not None
                and self.paused_seconds > 0
                and self.ensemble.tick * dt + self.paused_seconds >= seconds
            )

        self.ensemble.run(seconds, realtime=realtime, should_stop=stop)

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        """Stop everything the show owns (the recording stays complete)."""
        if getattr(self, "_sub", None) is not None:
            self._sub.unsubscribe()
        if getattr(self, "_follow", None) is not None:
            assert self._follow is not None
            self._follow.unsubscribe()
        for recorder in getattr(self, "recorders", {}).values():
            recorder.close()
        if getattr(self, "log", None) is not None:
            assert self.log is not None
            self.log.close()
        for out in getattr(self, "outputs", ()):
            out.close()
        if self._control is not None:
            self._control.close()
            self._control = None
        if self._pub is not None:
            self._pub.close(0)
            self._pub = None
        if getattr(self, "_auth", None) is not None:
            assert self._auth is not None
            self._auth.stop()
            self._auth = None
        if self._ctx is not None:
            self._ctx.term()
            self._ctx = None
        if self.client is not None:
            if getattr(self, "motive_recording", False):
                self.client.request("StopRecording", timeout=2.0)
                self.motive_recording = False
            self.client.close()
        if self.server is not None:
            self.server.stop()
        clock = self.ensemble.clock if hasattr(self, "ensemble") else None
        if clock is not None:
            clock.close()  # a sound card's stream, a Link session

    def __enter__(self) -> Show:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
