"""The tablet page in a real browser (headless Chromium through Selenium): it draws the
engine's stage and dancers, and a finger or a button on it steers the engine.

Where the page draws the stage is read off its own picture (the bounds' colour), not asked of
its code, so a wrong mapping fails here."""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest

from pyengine.engine.engine import Engine
from pyengine.music.clock import TapClock
from pyengine.records import DANCER_COLOURS
from pyengine.show.server import Show
from tests import browser
from tests.browser import PHONE, TABLET, js, picture, tap, touch, wait

pytest.importorskip("websockets")

from frontends.web import ShowSource, WebServer

if TYPE_CHECKING:
    from collections.abc import Iterator

    import pyengine

STAGE = (10.0, 5.0)
"""Not the default stage: the page must draw the engine's."""
BOUNDS = (200, 200, 210)
PINK = DANCER_COLOURS[0]


class Live:
    """A show with a performer standing at (1.5, 1.0) and a tap clock (2 beats a measure),
    on its own thread, with the page's server on ``port`` (any free one for 0)."""

    def __init__(self, graph: pyengine.MotionGraph, port: int = 0, **web: Any) -> None:
        self.clock = TapClock(2)
        e = Engine(graph, seed=3, stage=STAGE, start=(-3.0, -1.0, 0.0), clock=self.clock)
        e.set_mode("avoid")
        e.subscribe(lambda _s: e.set_performer((1.5, 1.0)))
        self.engine = e
        self.show = Show(e)
        self.thread = threading.Thread(target=self.show.run, daemon=True)
        self.thread.start()
        self.web = WebServer(ShowSource(self.show), port, **web).start()
        self.url = f"http://127.0.0.1:{self.web.port}/"

    def close(self) -> None:
        self.web.stop()
        self.show.stop()
        self.thread.join(10)
        self.show.close()


@pytest.fixture(scope="module")
def driver() -> Iterator[Any]:
    d = browser.chrome()
    yield d
    d.quit()


@pytest.fixture
def live(graph: pyengine.MotionGraph) -> Iterator[Live]:
    lv = Live(graph)
    yield lv
    lv.close()


def opened(driver: Any, url: str, size: tuple[int, int] = TABLET) -> None:
    browser.viewport(driver, size, mobile=size == PHONE)
    driver.get(url)
    wait(lambda: js(driver, "window.duet && window.duet.frames > 2"), message="frames")


class Plan:
    """The stage as the page drew it: the bounds' box in the picture, and from it where any
    stage point is on the screen."""

    def __init__(self, img: np.ndarray) -> None:
        on = browser.near(img, BOUNDS, 25)
        # The bounds are the long lines of their colour (text in it is short strokes).
        rows = np.flatnonzero(on.sum(axis=1) > 150)
        cols = np.flatnonzero(on.sum(axis=0) > 80)
        assert len(rows), "no stage bounds drawn"
        assert len(cols), "no stage bounds drawn"
        self.left, self.right = float(cols.min()), float(cols.max())
        self.top, self.bottom = float(rows.min()), float(rows.max())

    def screen(self, x: float, z: float) -> tuple[float, float]:
        """+X to the right, +Z (downstage) down."""
        u = (x + STAGE[0] / 2) / STAGE[0]
        v = (z + STAGE[1] / 2) / STAGE[1]
        return (
            self.left + u * (self.right - self.left),
            self.top + v * (self.bottom - self.top),
        )


def test_the_page_draws_the_engines_stage_and_the_dancers_move(driver: Any, live: Live) -> None:
    opened(driver, live.url)
    assert js(driver, "window.duet.setup.stage") == list(STAGE)
    first = picture(driver)
    plan = Plan(first)
    aspect = (plan.right - plan.left) / (plan.bottom - plan.top)
    assert aspect == pytest.approx(STAGE[0] / STAGE[1], rel=0.02)

    def dancer_at(img: np.ndarray) -> np.ndarray:
        ys, xs = np.nonzero(browser.near(img, PINK))
        assert len(xs) > 30, "no dancer drawn"
        return np.array([xs.mean(), ys.mean()])

    moved = wait(
        lambda: np.linalg.norm(dancer_at(picture(driver)) - dancer_at(first)) > 2.0,
        message="the dancer to move",
    )
    assert moved
    # The performer (blue) is drawn where the engine has them.
    ys, xs = np.nonzero(browser.near(first, (56, 189, 248)))
    assert len(xs) > 20
    px, py = plan.screen(1.5, 1.0)
    metre = (plan.right - plan.left) / STAGE[0]
    assert np.hypot(np.median(xs) - px, np.median(ys) - py) < 0.4 * metre


def test_a_finger_sets_the_target_and_two_fingers_do_not(driver: Any, live: Live) -> None:
    opened(driver, live.url)
    plan = Plan(picture(driver))
    x, y = plan.screen(2.0, -1.0)
    touch(driver, "touchStart", [(x, y)])
    # Drawn under the finger at once, before anything is sent.
    pending = js(driver, "window.duet.pending")
    assert pending is not None
    assert (pending["x"], pending["z"]) == pytest.approx((2.0, -1.0), abs=0.08)
    assert live.engine.target is None
    touch(driver, "touchEnd", [])
    wait(lambda: live.engine.target is not None, message="the engine's target")
    assert live.engine.target == pytest.approx((2.0, -1.0), abs=0.08)
    wait(lambda: js(driver, "window.duet.frame.dancers[0].target") is not None)

    # Two fingers: never a target, whichever lifts first.
    before = live.engine.target
    a, b = plan.screen(-3.0, 1.5), plan.screen(3.0, 1.5)
    touch(driver, "touchStart", [a])
    touch(driver, "touchStart", [a, b])
    assert js(driver, "window.duet.pending") is None
    touch(driver, "touchEnd", [])
    sent = js(driver, "window.duet.sent")
    time.sleep(0.3)
    assert js(driver, "window.duet.sent") == sent
    assert live.engine.target == before

    driver.find_element("id", "clear").click()
    wait(lambda: live.engine.target is None, message="the target cleared")


def test_a_tap_off_the_stage_is_refused_and_the_page_says_why(driver: Any, live: Live) -> None:
    opened(driver, live.url)
    plan = Plan(picture(driver))
    x, _ = plan.screen(0.0, 0.0)
    tap(driver, x, plan.bottom + 12)  # in the house, just past the downstage edge
    toast = driver.find_element("id", "toast")
    wait(lambda: toast.is_displayed() and "off the" in toast.text, message="the refusal shown")
    assert "refused" in toast.text
    assert "10 x 5 m stage" in toast.text
    assert live.engine.target is None
    assert js(driver, "window.duet.pending") is None


def test_mode_buttons_and_sliders_steer_the_engine(driver: Any, live: Live) -> None:
    opened(driver, live.url)

    def pressed(mode: str) -> bool:
        button = driver.find_element("css selector", f'button[data-mode="{mode}"]')
        return button.get_attribute("aria-pressed") == "true"

    for mode in ("seek", "avoid"):
        driver.find_element("css selector", f'button[data-mode="{mode}"]').click()
        wait(lambda mode=mode: live.engine.mode == mode, message=mode)
        wait(lambda mode=mode: pressed(mode), message=f"{mode} shown")
    slider = wait(
        lambda: driver.find_elements("css selector", 'input[name="min_distance"]'),
        message="the avoid sliders",
    )[0]
    assert (slider.get_attribute("min"), slider.get_attribute("max")) == ("0", "10")
    # A finger's drag ends in a change event; the value is the slider's own.
    driver.execute_script(
        "arguments[0].value = '2.5'; arguments[0].dispatchEvent(new Event('change'))", slider
    )
    wait(lambda: live.engine.mode_params.get("min_distance") == pytest.approx(2.5), message="2.5 m")
    assert live.engine.mode == "avoid"


def test_pause_resume_tap_tempo_and_gestures(driver: Any, live: Live) -> None:
    opened(driver, live.url)
    pause = driver.find_element("id", "pause")
    pause.click()
    wait(lambda: live.show.ensemble.paused, message="paused")
    wait(lambda: pause.text == "Resume")
    tick = live.engine.tick
    time.sleep(0.3)
    assert live.engine.tick == tick  # paused means still
    pause.click()
    wait(lambda: not live.show.ensemble.paused, message="resumed")
    wait(lambda: live.engine.tick > tick)

    button = driver.find_element("id", "tap")
    for _ in range(4):  # three gaps: one median
        button.click()
        time.sleep(1.0)
    wait(lambda: len(live.clock.taps) == 4, message="four taps")
    taps = list(live.clock.taps)
    gap = float(np.median(np.diff(taps)))
    wait(lambda: js(driver, "window.duet.frame.clock") is not None, message="the clock shown")
    bpm = js(driver, "window.duet.frame.clock.bpm")
    assert bpm == pytest.approx(2 * 60.0 / gap, rel=1e-3)  # one tap a 2-beat measure

    # No recordings here: the gestures' button says so and cannot be pressed.
    gestures = driver.find_element("id", "gestures")
    assert gestures.text == "No gestures"
    assert not gestures.is_enabled()


def test_a_second_page_sees_the_first_ones_changes(driver: Any, live: Live) -> None:
    opened(driver, live.url)
    first = driver.current_window_handle
    driver.switch_to.new_window("tab")
    try:
        opened(driver, live.url)
        second = driver.current_window_handle
        driver.switch_to.window(first)
        driver.find_element("css selector", 'button[data-mode="random"]').click()
        wait(lambda: live.engine.mode == "random")
        driver.switch_to.window(second)
        wait(lambda: js(driver, "window.duet.frame.dancers[0].mode") == "random")
    finally:
        driver.close()
        driver.switch_to.window(first)


def test_the_page_survives_the_show_restarting(driver: Any, graph: pyengine.MotionGraph) -> None:
    one = Live(graph)
    port = one.web.port
    try:
        opened(driver, one.url)
        driver.find_element("css selector", 'button[data-mode="seek"]').click()
        wait(lambda: one.engine.mode == "seek")
    finally:
        one.close()
    wait(lambda: js(driver, "window.duet.connected") is False, message="the loss seen")
    wait(
        lambda: "connection to the show lost" in driver.find_element("id", "warnings").text,
        message="the loss shown",
    )
    two = Live(graph, port)
    try:
        frames = js(driver, "window.duet.frames")
        wait(lambda: js(driver, "window.duet.connected"), timeout=30, message="reconnected")
        wait(lambda: js(driver, "window.duet.frames") > frames + 5, message="frames again")
        # The new show's state, whole: its mode, not the old one's.
        assert js(driver, "window.duet.frame.dancers[0].mode") == "avoid"
        driver.find_element("css selector", 'button[data-mode="seek"]').click()
        wait(lambda: two.engine.mode == "seek")
    finally:
        two.close()


def test_without_the_token_nothing_is_served(driver: Any, graph: pyengine.MotionGraph) -> None:
    token = "a-token-for-the-browser-test"
    lv = Live(graph, token=token, require_token=True)
    try:
        browser.viewport(driver, TABLET)
        driver.delete_all_cookies()
        driver.get(lv.url)
        time.sleep(0.5)
        assert "access link" in driver.find_element("tag name", "body").text
        assert js(driver, "typeof window.duet") == "undefined"
        driver.get(lv.url + "#" + "not-the-token")
        wait(lambda: "not this show's" in driver.find_element("tag name", "body").text)
        assert js(driver, "typeof window.duet") == "undefined"
        # The printed link opens it, and leaves no token in the address bar or history.
        driver.get(lv.web.links()[0])
        wait(lambda: js(driver, "window.duet && window.duet.frames > 2"), message="the page")
        assert token not in driver.current_url
        assert js(driver, "location.hash") == ""
        # The cookie keeps it open on a reload.
        driver.get(lv.url)
        wait(lambda: js(driver, "window.duet && window.duet.frames > 2"), message="reloaded")
    finally:
        driver.delete_all_cookies()
        lv.close()


@pytest.mark.parametrize("size", [PHONE, TABLET], ids=["phone-portrait", "tablet-landscape"])
def test_every_control_is_a_finger_wide_and_the_page_fits(
    driver: Any, live: Live, size: tuple[int, int]
) -> None:
    opened(driver, live.url, size)
    small = js(
        driver,
        """[...document.querySelectorAll('button, input')].filter((e) => e.offsetParent)
           .map((e) => { const r = e.getBoundingClientRect();
                         return [e.id || e.name || e.textContent, r.width, r.height]; })
           .filter((x) => x[1] < 48 || x[2] < 48)""",
    )
    assert small == []
    assert js(driver, "document.documentElement.scrollWidth") <= size[0]
    canvas = js(driver, "document.getElementById('stage').getBoundingClientRect().height")
    assert canvas > 0.35 * size[1]  # the stage keeps a good part of the screen
    assert js(driver, "window.duet.frames") > 0


def test_in_an_ensemble_commands_go_to_the_dancer_chosen_or_all(
    driver: Any, graph: pyengine.MotionGraph
) -> None:
    from pyengine.engine.ensemble import Ensemble

    ens = Ensemble.create(graph, 3, seed=1, stage=STAGE)
    ens.set_mode("avoid")
    show = Show(ens)
    runner = threading.Thread(target=show.run, daemon=True)
    runner.start()
    web = WebServer(ShowSource(show), 0).start()
    try:
        opened(driver, f"http://127.0.0.1:{web.port}/")
        names = [d.name for d in ens.dancers]
        row = driver.find_element("id", "dancers")
        assert row.is_displayed()
        assert [b.text for b in row.find_elements("tag name", "button")] == ["All", *names]
        modes = {d.name: d for d in ens.engines}

        def mode_of(name: str) -> str:
            return modes[name].mode

        driver.find_element("css selector", f'button[data-dancer="{names[1]}"]').click()
        driver.find_element("css selector", 'button[data-mode="seek"]').click()
        wait(lambda: mode_of(names[1]) == "seek", message="the second dancer in seek")
        assert [mode_of(n) for n in names] == ["avoid", "seek", "avoid"]
        # A finger's target goes to that dancer only.
        plan = Plan(picture(driver))
        tap(driver, *plan.screen(3.0, 1.5))
        wait(lambda: modes[names[1]].target is not None, message="its target")
        assert modes[names[1]].target == pytest.approx((3.0, 1.5), abs=0.08)
        assert modes[names[0]].target is None
        assert modes[names[2]].target is None
        # All: every dancer.
        driver.find_element("css selector", 'button[data-dancer=""]').click()
        driver.find_element("css selector", 'button[data-mode="random"]').click()
        wait(lambda: all(mode_of(n) == "random" for n in names), message="all in random")
    finally:
        web.stop()
        show.stop()
        runner.join(10)
        show.close()


def plan_point(plan: Plan) -> tuple[float, float]:
    """The screen point of the stage's centre in ``plan``."""
    return ((plan.left + plan.right) / 2, (plan.top + plan.bottom) / 2)


def test_a_replay_s_timeline_on_the_page(driver: Any, tmp_path: Any) -> None:
    import pyengine.log as plog
    from pyengine.show.playback import Playback
    from tests.test_log import logged_show

    path = tmp_path / "show.duetlog"
    logged_show(path, 2.0)
    playback = Playback(plog.open(path))
    runner = threading.Thread(target=playback.run, daemon=True)
    runner.start()
    web = WebServer(ShowSource(playback), 0).start()  # type: ignore[arg-type]
    try:
        opened(driver, f"http://127.0.0.1:{web.port}/")
        timeline = driver.find_element("id", "timeline")
        wait(lambda: timeline.is_displayed(), message="the timeline")
        driver.find_element("id", "pause").click()
        wait(lambda: playback.paused, message="paused")
        tick = playback.tick
        driver.find_element("id", "step").click()
        wait(lambda: playback.tick == tick + 1, message="a tick on")
        driver.find_element("id", "stepback").click()
        wait(lambda: playback.tick == tick, message="a tick back")
        driver.find_element("id", "faster").click()
        wait(lambda: playback.speed == 2.0, message="twice as fast")
        assert "replay" in driver.find_element("id", "when").text
        # A target (the show's own kind of command) is refused, and the page says why.
        plan = Plan(picture(driver))
        tap(driver, *plan_point(plan))
        toast = driver.find_element("id", "toast")
        wait(lambda: toast.is_displayed() and "what if" in toast.text, message="the refusal")
    finally:
        web.stop()
        playback.stop()
        runner.join(10)
