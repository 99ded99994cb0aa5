"""Plugin modes that misbehave: too slow, wrong answers, exceptions of every kind. The show
keeps its ticks and its dancer whatever a plugin does."""

from __future__ import annotations

import subprocess
import sys
import threading
import warnings
from typing import TYPE_CHECKING, ClassVar

import pytest

import pyengine
from pyengine import Engine, register_mode
from pyengine.engine.modes import unregister_mode

if TYPE_CHECKING:
    from collections.abc import Iterator, Sequence

    from pyengine import Candidate, Context


class Gate:
    """Holds the plugin ``blocking`` until opened; counts the answers it gave."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.answered = threading.Semaphore(0)


@pytest.fixture
def blocked() -> Iterator[Gate]:
    gate = Gate()

    @register_mode("blocking")
    class Blocking:
        def choose(self, candidates: Sequence[Candidate], context: Context) -> int:
            gate.event.wait(30)
            gate.answered.release()
            return 0

    try:
        yield gate
    finally:
        gate.event.set()
        unregister_mode("blocking")


def test_a_plugin_that_never_answers_cannot_stop_the_dancer(
    graph: pyengine.MotionGraph, blocked: Gate
) -> None:
    # A budget well above any scheduling hiccup: only the blocked calls are late.
    e = Engine(graph, seed=3, plugin_budget=0.05)
    e.set_mode("blocking")
    # Without a budget this step would wait for the plugin for 30 s at the first decision.
    with pytest.warns(RuntimeWarning, match="blocking"):
        s = e.step(600)
    assert s.tick == 600
    assert e.plugin_late >= 2  # the first late call, then "still busy" decisions
    assert s.mode == "blocking"  # lateness is per decision: the plugin stays
    assert s.decision is not None
    assert s.decision.mode == "blocking"
    assert s.decision.reason.startswith("blocking late")
    assert s.note is not None
    assert "the random walk decided" in s.note
    # Once it answers again, it decides again.
    blocked.event.set()
    assert blocked.answered.acquire(timeout=10)  # the late call ends (its answer is dropped)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a decision while it finishes
        for _ in range(200):
            s = e.step(20)
            if s.decision is not None and s.decision.reason == "plugin":
                break
    assert s.decision is not None
    assert s.decision.reason == "plugin"
    late = e.plugin_late
    e.step(300)
    assert e.plugin_late == late


def test_without_a_budget_a_plugin_is_called_inline(graph: pyengine.MotionGraph) -> None:
    threads: list[str] = []

    @register_mode("where")
    class Where:
        def choose(self, candidates: Sequence[Candidate], context: Context) -> int:
            threads.append(threading.current_thread().name)
            return 0

    try:
        for budget, name in ((None, threading.current_thread().name), (0.5, "duet-plugin")):
            threads.clear()
            e = Engine(graph, seed=1, plugin_budget=budget)
            e.set_mode("where")
            e.step(300)
            assert threads
            assert set(threads) == {name}
    finally:
        unregister_mode("where")
    with pytest.raises(ValueError, match="plugin_budget"):
        Engine(graph, plugin_budget=0.0)


@pytest.mark.parametrize(
    ("answer", "why"),
    [
        ("0", "'0' as its choice"),
        (0.9, "0.9 as its choice"),
        (True, "True as its choice"),
        (None, "None as its choice"),
        ((0, [float("nan")]), "score 0 is NaN, not a finite number"),
        ((0, ["1"]), "score 0 is '1'"),
        ((0, "12"), "as its scores"),
        ((0, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0] * 30), "scores for"),
        (10_000, "choice 10000 is not one of the"),
    ],
    ids=["str", "float", "bool", "none", "nan", "str-score", "str-scores", "too-many", "range"],
)
def test_a_wrong_answer_is_an_error_not_a_coerced_choice(
    graph: pyengine.MotionGraph, answer: object, why: str
) -> None:
    @register_mode("wrong")
    class Wrong:
        def choose(self, candidates: Sequence[Candidate], context: Context) -> object:
            return answer

    try:
        e = Engine(graph, seed=2, plugin_budget=0.5)  # on the worker thread, never late
        e.set_mode("wrong")
        with pytest.warns(RuntimeWarning, match="fell back to random"):
            s = e.step(400)
    finally:
        unregister_mode("wrong")
    assert s.tick == 400
    assert s.mode == "random"
    assert s.note is not None
    assert why in s.note


def test_system_exit_from_a_plugin_never_ends_the_show(graph: pyengine.MotionGraph) -> None:
    @register_mode("exits")
    class Exits:
        def __init__(self, at_start: float = 0.0) -> None:
            if at_start:
                raise SystemExit(3)

        def choose(self, candidates: Sequence[Candidate], context: Context) -> int:
            sys.exit("bye")

    try:
        e = Engine(graph, seed=2, plugin_budget=0.5)
        with pytest.raises(ValueError, match="mode 'exits' could not start: SystemExit: 3"):
            e.set_mode("exits", at_start=1.0)
        assert e.mode == "random"
        e.set_mode("exits")
        with pytest.warns(RuntimeWarning, match="SystemExit: bye"):
            s = e.step(400)
    finally:
        unregister_mode("exits")
    assert s.tick == 400
    assert s.mode == "random"


PLUGIN_RUN = """
import sys, time
from pyengine import register_mode
from pyengine.cli import main

@register_mode("sleepy")
class Sleepy:
    def choose(self, candidates, context):
        time.sleep(0.05)
        return 0

@register_mode("quits")
class Quits:
    def choose(self, candidates, context):
        raise SystemExit("plugin quit")

@register_mode("broken-start")
class BrokenStart:
    def __init__(self):
        raise KeyError("no config")

    def choose(self, candidates, context):
        return 0

sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize(
    ("mode", "code", "said"),
    [
        ("sleepy", 0, "took over its budget"),
        ("quits", 0, "SystemExit: plugin quit"),
        ("broken-start", 1, "mode 'broken-start' could not start: KeyError"),
    ],
)
def test_duet_run_with_a_misbehaving_plugin(mode: str, code: int, said: str) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            PLUGIN_RUN,
            "run",
            "--mode",
            mode,
            "--seconds",
            "1.5",
            "--no-publish",
            "-q",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == code, proc.stderr
    assert said in proc.stderr
    assert "Traceback" not in proc.stderr
    # One line each, never Python's two-line form (file:line: RuntimeWarning, then source)
    # printed over a live monitor; a kind that repeats is printed once and counted.
    assert "RuntimeWarning" not in proc.stderr
    assert "warnings.warn" not in proc.stderr
    said_lines = [ln for ln in proc.stderr.splitlines() if said in ln and " more like " not in ln]
    assert said_lines[0].startswith(("duet: warning: ", "duet: error: "))
    assert len(said_lines) == 1, proc.stderr


def test_warnings_are_one_line_and_counted_by_kind() -> None:
    import io
    import warnings

    from pyengine.cli import one_line_warnings

    out = io.StringIO()
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        with one_line_warnings(out) as seen:
            for ms in (41, 52, 52, 7.5):
                warnings.warn(f"mode 'x' late by {ms} ms", RuntimeWarning, stacklevel=1)
            warnings.warn("subscriber dropped", RuntimeWarning, stacklevel=1)
    assert out.getvalue().splitlines() == [
        "duet: warning: mode 'x' late by 41 ms",
        "duet: warning: subscriber dropped",
        "duet: warning: 3 more like \"mode 'x' late by 41 ms\"",
    ]
    assert sorted(seen.values()) == [1, 4]


def test_a_plugin_that_kept_clear_fails_over_to_a_mode_that_keeps_clear(
    graph: pyengine.MotionGraph,
) -> None:
    # A show must not lose its safety net with its plugin: the fallback is avoid, with the
    # plugin's own keep_clear parameters, and it keeps sliding out of the performer's way.
    @register_mode("kept-then-fails")
    class KeptThenFails:
        keep_clear: ClassVar[object] = {"min_distance": 0.7, "steer": 0.6}

        def choose(self, candidates: Sequence[Candidate], context: Context) -> int:
            raise RuntimeError("lost the plot")

    try:
        e = Engine(graph, seed=2, plugin_budget=0.5)
        e.set_mode("kept-then-fails")
        with pytest.warns(RuntimeWarning, match="fell back to avoid"):
            s = e.step(400)
    finally:
        unregister_mode("kept-then-fails")
    assert s.mode == "avoid"
    assert e.mode_params["min_distance"] == 0.7
    assert e.mode_params["steer"] == 0.6
    at = s.root
    e.set_performer((at[0] + 0.4, at[2]))
    assert e.step(20).slide[0] < -0.1  # sliding away from the performer at +x
