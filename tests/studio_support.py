"""What the studio's browser tests and its benchmark share: a studio server in a process of
its own, as a user starts it, and a headless Chromium driven by Selenium.

Screenshots go to ``test-artifacts/studio/`` at the top of the repository (or
``$BAYESMOTION_TEST_ARTIFACTS/studio``), kept after the run for a person to look at.
"""

from __future__ import annotations

import os
import queue
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ARTIFACTS = Path(os.environ.get("BAYESMOTION_TEST_ARTIFACTS") or REPO / "test-artifacts") \
    / "studio"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")
ADDRESS = re.compile(r"open (http://\S+)")


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


class StudioProcess:
    """``bayesmotion studio ARGS --no-browser --port N`` running; ``url`` once it listens."""

    def __init__(self, args: list[str], output: Path, host: str = "127.0.0.1",
                 timeout: float = 240.0) -> None:
        self.port = free_port()
        self.output = Path(output)
        command = [sys.executable, "-m", "bayesmotion", "studio", *args, "--no-browser",
                   "--host", host, "--port", str(self.port), "--output", str(self.output)]
        self.process = subprocess.Popen(command, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True,
                                        cwd=self.output.parent)
        self.lines: list[str] = []
        found: queue.Queue = queue.Queue()

        def read() -> None:
            for line in self.process.stdout:
                self.lines.append(line)
                match = ADDRESS.search(line)
                if match:
                    found.put(match.group(1))

        threading.Thread(target=read, daemon=True).start()
        deadline = time.monotonic() + timeout
        self.url = None
        while time.monotonic() < deadline and self.process.poll() is None:
            try:
                self.url = found.get(timeout=0.5)
                break
            except queue.Empty:
                continue
        if self.url is None:
            self.stop()
            raise RuntimeError("the studio did not start:\n" + "".join(self.lines[-30:]))
        self._wait_listening(deadline)

    def _wait_listening(self, deadline: float) -> None:
        while time.monotonic() < deadline:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=1):
                    return
            except OSError:
                time.sleep(0.2)
        raise RuntimeError("the studio printed its address but does not listen")

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


def chromium(width: int = 1280, height: int = 900):
    """A headless Chromium under Selenium (WebGL through SwiftShader, for the 3-D view)."""
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    options = Options()
    options.binary_location = CHROMIUM
    for argument in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
                     f"--window-size={width},{height}", "--enable-unsafe-swiftshader",
                     "--use-angle=swiftshader", "--disable-gpu-sandbox"):
        options.add_argument(argument)
    return webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)


def text_of(driver, testid: str) -> str:
    from selenium.webdriver.common.by import By

    return driver.find_element(By.CSS_SELECTOR, f'[data-testid="{testid}"]').text


def revision(driver) -> int:
    match = re.search(r"revision (\d+)", text_of(driver, "revision"))
    return int(match.group(1)) if match else -1


def score(driver) -> float:
    match = re.search(r"([0-9.]+) mm", text_of(driver, "score"))
    if not match:
        raise AssertionError(f"no score shown: {text_of(driver, 'score')!r}")
    return float(match.group(1))


def wait_for(condition, timeout: float = 60.0, interval: float = 0.02):
    """Poll ``condition()`` until it is truthy; returns its value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(interval)
    raise TimeoutError("condition not met in time")


def open_page(driver, url: str) -> None:
    driver.get(url)
    wait_for(lambda: revision(driver) >= 0 and shown_frame(driver) == 0)


def shown_frame(driver) -> int | None:
    """The frame the overlay is drawn for (read in one script: the overlay is redrawn
    whole, so an element found in one call may be gone in the next)."""
    found = driver.execute_script(
        'const e = document.querySelector(\'rect[data-role="frame"]\'); '
        'return e ? e.dataset.frame : null;')
    return None if found is None else int(found)


def go_to_frame(driver, frame: int) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    box = driver.find_element(By.CSS_SELECTOR, 'input[data-testid="frame"], '
                                               '[data-testid="frame"] input')
    box.send_keys(Keys.CONTROL, "a")
    box.send_keys(str(frame))
    wait_for(lambda: shown_frame(driver) == frame)


def marker_pixel(driver, role: str, marker: str) -> tuple[float, float]:
    """Where the page draws ``marker`` (``role`` estimate or truth), in image pixels."""
    found = driver.execute_script(
        "const e = document.querySelector(arguments[0]); "
        "return e ? [e.dataset.u, e.dataset.v] : null;",
        f'circle[data-role="{role}"][data-marker="{marker}"]')
    if found is None:
        raise AssertionError(f"the page draws no {role} marker '{marker}'")
    return float(found[0]), float(found[1])


def drag(driver, start: tuple[float, float], end: tuple[float, float],
         natural_width: int, outside: bool = False) -> float:
    """Drag on the video from image pixel ``start`` to ``end`` (or off the image when
    ``outside``); returns the perf_counter time of the release."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    image = driver.find_element(By.CSS_SELECTOR, '[data-testid="video"] img')
    width = float(driver.execute_script("return arguments[0].clientWidth", image))
    height = float(driver.execute_script("return arguments[0].clientHeight", image))
    scale = width / natural_width

    def offset(point):       # Selenium's offsets count from the element's centre
        return (round(point[0] * scale - width / 2), round(point[1] * scale - height / 2))

    chain = ActionChains(driver, duration=20)
    chain.move_to_element_with_offset(image, *offset(start)).click_and_hold()
    if outside:
        chain.move_to_element_with_offset(image, 0, round(height / 2 + 40))
    else:
        for fraction in (0.3, 0.6, 1.0):
            point = (start[0] + fraction * (end[0] - start[0]),
                     start[1] + fraction * (end[1] - start[1]))
            chain.move_to_element_with_offset(image, *offset(point))
    chain.perform()
    released = time.perf_counter()
    ActionChains(driver, duration=0).release().perform()
    return released


def screenshot(driver, name: str) -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / f"{name}.png"
    driver.save_screenshot(str(path))
    return path
