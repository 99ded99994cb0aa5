"""A real browser for the tablet page's tests and pictures: Debian's Chromium, headless,
driven by Selenium through the system's chromedriver (nothing downloaded). `chrome` skips
the calling test where no browser can be had."""

from __future__ import annotations

import io
import os
import shutil
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Callable

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
TABLET = (1180, 820)
"""A tablet in landscape, CSS pixels (an 11-inch iPad's)."""
PHONE = (390, 844)
"""A phone in portrait."""


def available() -> str | None:
    """Why no browser can be had here, or None."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed"
    for path in (CHROMIUM, CHROMEDRIVER):
        if not (Path(path).exists() or shutil.which(Path(path).name)):
            return f"{path} is not installed (apt install chromium chromium-driver)"
    return None


def chrome() -> Any:
    """A headless Chromium with touch, or a skip."""
    import pytest

    why = available()
    if why is not None:
        pytest.skip(why)
    os.environ.setdefault("SE_OFFLINE", "true")  # never Selenium Manager's downloads
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM if Path(CHROMIUM).exists() else shutil.which("chromium")
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--hide-scrollbars",
        "--force-color-profile=srgb",
    ):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    driver.execute_cdp_cmd(
        "Emulation.setTouchEmulationEnabled", {"enabled": True, "maxTouchPoints": 5}
    )
    return driver


def viewport(driver: Any, size: tuple[int, int], mobile: bool = False) -> None:
    """The page's viewport in CSS pixels, one device pixel each."""
    driver.execute_cdp_cmd(
        "Emulation.setDeviceMetricsOverride",
        {"width": size[0], "height": size[1], "deviceScaleFactor": 1, "mobile": mobile},
    )


def touch(driver: Any, kind: str, points: list[tuple[float, float]]) -> None:
    """A real touch event (``touchStart``, ``touchMove``, ``touchEnd``) at ``points``."""
    driver.execute_cdp_cmd(
        "Input.dispatchTouchEvent",
        {
            "type": kind,
            "touchPoints": []
            if kind == "touchEnd"
            else [
                {"x": x, "y": y, "id": i, "radiusX": 4, "radiusY": 4, "force": 1}
                for i, (x, y) in enumerate(points)
            ],
        },
    )


def tap(driver: Any, x: float, y: float) -> None:
    touch(driver, "touchStart", [(x, y)])
    touch(driver, "touchEnd", [])


def picture(driver: Any) -> np.ndarray:
    """The viewport as an RGB array (rows, columns, 3)."""
    import pygame

    surf = pygame.image.load(io.BytesIO(driver.get_screenshot_as_png()), "shot.png")
    return np.transpose(pygame.surfarray.array3d(surf), (1, 0, 2)).astype(int)


def near(img: np.ndarray, colour: tuple[int, int, int], tol: int = 40) -> np.ndarray:
    """Where ``img`` is within ``tol`` (summed over channels) of ``colour``."""
    return np.abs(img - np.array(colour)).sum(axis=2) < tol


def js(driver: Any, expression: str) -> Any:
    return driver.execute_script(f"return {expression};")


def wait(what: Callable[[], Any], timeout: float = 20.0, message: str = "") -> Any:
    """``what()`` once it is truthy; AssertionError after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        got = what()
        if got:
            return got
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out: {message or what}")
        time.sleep(0.05)
