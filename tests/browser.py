"""A real headless Chromium for the console's page: Debian's `chromium` and `chromium-driver`
(`make test` installs them with apt-get when they are missing), driven by Selenium.

The browser has no network: every request that is not to loopback goes to a proxy that is not
there, so a page that needed a script or a style from elsewhere would fail to load it.
"""

import os
import shutil
from collections.abc import Collection, Iterator
from contextlib import contextmanager
from typing import Any

import pytest

from tests.conftest import require_extra

CHROMIUM_FLAGS = (
    "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
    "--window-size=1400,1100", "--proxy-server=http://127.0.0.1:9",  # no network beyond loopback
    "--no-first-run", "--disable-background-networking", "--disable-extensions",
    "--autoplay-policy=no-user-gesture-required",
)


def find_chromium() -> tuple[str, str]:
    """The paths of Chromium and its WebDriver; a skip (outside `make test`) or a failure."""
    binary = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which(
        "chromium-browser")
    driver = os.environ.get("CHROMEDRIVER") or shutil.which("chromedriver")
    if binary is None or driver is None:
        message = ("no chromium and chromedriver: apt-get install chromium chromium-driver "
                   "(make test does), or set CHROMIUM and CHROMEDRIVER")
        if os.environ.get("TILTRACK_REQUIRE_EXTRAS") == "1":
            pytest.fail(message)
        pytest.skip(message)
    return binary, driver


@contextmanager
def chromium(*flags: str, niceness: int = 0,
             cpus: Collection[int] | None = None) -> Iterator[Any]:
    """A headless Chromium under Selenium (its WebDriver given: Selenium downloads nothing);
    `niceness` > 0 runs it at that lower priority and `cpus` on those CPUs only (a
    benchmark's stand-in for a remote computer, whose browser does not take the robot's
    cores)."""
    webdriver = require_extra("selenium.webdriver")
    service_module = require_extra("selenium.webdriver.chrome.service")
    binary, driver_path = find_chromium()
    options = webdriver.ChromeOptions()
    options.binary_location = binary
    for flag in (*CHROMIUM_FLAGS, *flags):
        options.add_argument(flag)
    def lower() -> None:
        if niceness > 0:
            os.nice(niceness)
        if cpus is not None:
            os.sched_setaffinity(0, cpus)

    aside = {"preexec_fn": lower} if niceness > 0 or cpus is not None else {}
    service = service_module.Service(driver_path, popen_kw=aside)
    driver = webdriver.Chrome(options=options, service=service)
    try:
        yield driver
    finally:
        driver.quit()


def wait_for(driver: Any, script: str, timeout: float = 20.0) -> Any:
    """Poll a script until it returns a true value; that value."""
    from selenium.webdriver.support.ui import WebDriverWait

    return WebDriverWait(driver, timeout, poll_frequency=0.02).until(
        lambda d: d.execute_script(script))


def open_console(driver: Any, url: str, token: str | None) -> None:
    """Load the console's page at `url` and, when it asks, type `token` into it as a user
    does (the token is never in the address)."""
    driver.get(url)
    if token is None:
        return
    wait_for(driver, "return !document.getElementById('sign-in').hidden")
    field = driver.find_element("id", "token")
    field.send_keys(token)
    field.send_keys("\n")
