"""The studio end to end, in a real headless browser (Debian's chromium and chromium-driver,
driven by Selenium), against ``bayesmotion studio`` started as a user starts it.

The issue's scenario: on the synthetic walk (the edge sensors alone, no springs), drag the
left hand on frame 20 to its true position; the touched segment is solved again, the page
redraws, the MPJPE it shows goes down, and the saved springs file holds the spring where it
was dropped. Then the page's refusals: a drag that leaves the image, a frame outside the
tracked range, a second tab. Screenshots are kept in test-artifacts/studio/.
"""

from __future__ import annotations

import csv
import time

import numpy as np
import pytest

from conftest import require
from studio_support import (
    CHROMEDRIVER,
    CHROMIUM,
    StudioProcess,
    chromium,
    drag,
    go_to_frame,
    marker_pixel,
    open_page,
    revision,
    score,
    screenshot,
    text_of,
    wait_for,
)

pytestmark = [pytest.mark.slow, pytest.mark.needs_opengl]

WIDTH = 160          # the synthetic video's width in pixels (video.width)
#: The studio's synthetic walk, solved from the prior's mean only (the page is under test
#: here, not the solver's starts): 2 s to start instead of 6.
FAST = ["solver.starts=[prior_mean]"]


@pytest.fixture(scope="module")
def studio(tmp_path_factory):
    require(CHROMIUM is not None and CHROMEDRIVER is not None,
            "chromium and chromium-driver are not installed (apt-get install chromium "
            "chromium-driver)")
    folder = tmp_path_factory.mktemp("studio") / "session"
    server = StudioProcess(FAST, folder)
    yield server
    server.stop()


@pytest.fixture(scope="module")
def browser(studio):
    driver = chromium()
    yield driver
    driver.quit()


def saved_springs(folder) -> list[dict]:
    with open(folder / "springs.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def true_left_hand_plane(frame: int) -> np.ndarray:
    """The true left hand on ``frame`` of the walk in the image plane (x, z; metres)."""
    from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource

    walk = next(c for c in DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)
                if c.name == "walk")
    return walk.markers[frame, walk.marker_names.index("left_hand")][[0, 2]]


def test_dragging_the_left_hand_to_the_truth_lowers_the_error(studio, browser):
    open_page(browser, studio.url)
    assert saved_springs(studio.output) == []
    go_to_frame(browser, 20)
    screenshot(browser, "walk_frame20_before")
    before, shown = score(browser), revision(browser)
    start = marker_pixel(browser, "estimate", "left_hand")
    truth = marker_pixel(browser, "truth", "left_hand")
    assert np.hypot(*np.subtract(start, truth)) > 2.0      # there is something to correct
    drag(browser, start, truth, WIDTH)
    wait_for(lambda: revision(browser) > shown)
    after = score(browser)
    screenshot(browser, "walk_frame20_after")
    # Measured 451.0 -> 435.3 mm: the hand's segment is pulled to the true image point.
    assert after < before - 5.0, (before, after)
    moved = marker_pixel(browser, "estimate", "left_hand")
    assert np.hypot(*np.subtract(moved, truth)) < 1.0       # pixels; the spring's std 0.63
    rows = saved_springs(studio.output)
    assert [(r["sequence"], r["frame"], r["marker"]) for r in rows] == \
        [("walk", "20", "left_hand")]
    # Saved in the springs model's units (metres of the image plane here), where dropped:
    # within a quarter of a screen pixel (1/4 of an image pixel of 1/63.5 m) plus rounding.
    placed = np.array([float(rows[0]["x"]), float(rows[0]["z"])])
    assert np.allclose(placed, true_left_hand_plane(20), atol=0.005)

    # undo takes the spring away again, and the file with it; redo puts it back
    browser.find_element("css selector", '[data-testid="undo"]').click()
    wait_for(lambda: revision(browser) > shown + 1)
    assert abs(score(browser) - before) < 0.5
    assert saved_springs(studio.output) == []
    browser.find_element("css selector", '[data-testid="redo"]').click()
    wait_for(lambda: revision(browser) > shown + 2)
    assert abs(score(browser) - after) < 0.5
    assert len(saved_springs(studio.output)) == 1


def test_the_page_loads_nothing_from_the_network(studio, browser):
    """Vue, Quasar, three.js, fonts: every resource the page loads comes from the studio."""
    from urllib.parse import urlparse

    open_page(browser, studio.url)
    loaded = browser.execute_script(
        "return performance.getEntriesByType('resource').map(e => e.name)"
        ".concat([location.href]);")
    hosts = {urlparse(url).netloc for url in loaded if not url.startswith("data:")}
    assert hosts == {urlparse(studio.url).netloc}, hosts
    assert any("three" in url or "scene" in url for url in loaded)     # the 3-D view's own


def test_a_drag_that_leaves_the_image_places_nothing(studio, browser):
    open_page(browser, studio.url)
    go_to_frame(browser, 10)
    rows, shown = saved_springs(studio.output), revision(browser)
    start = marker_pixel(browser, "estimate", "right_hand")
    drag(browser, start, start, WIDTH, outside=True)
    wait_for(lambda: "left the image" in text_of(browser, "message"), timeout=20)
    time.sleep(0.5)
    assert revision(browser) == shown
    assert saved_springs(studio.output) == rows
    screenshot(browser, "drag_outside")


def test_an_unreadable_video_is_refused_in_the_page(studio, browser, tmp_path):
    from selenium.webdriver.common.by import By

    broken = tmp_path / "broken.mp4"
    broken.write_bytes(b"not a video" * 20)
    open_page(browser, studio.url)
    rows, shown = saved_springs(studio.output), revision(browser)
    field = browser.find_element(By.CSS_SELECTOR, 'input[data-testid="open-path"], '
                                                  '[data-testid="open-path"] input')
    field.send_keys(str(broken))
    browser.find_element(By.CSS_SELECTOR, '[data-testid="open"]').click()
    wait_for(lambda: "cannot open" in text_of(browser, "message"), timeout=60)
    assert "broken.mp4" in text_of(browser, "message")
    assert revision(browser) == shown and saved_springs(studio.output) == rows
    assert "walk" in browser.title
    screenshot(browser, "unreadable_video")


def test_a_second_tab_only_watches(studio, browser):
    open_page(browser, studio.url)
    first = browser.current_window_handle
    browser.switch_to.new_window("tab")
    try:
        open_page(browser, studio.url)
        assert "Another tab is editing" in text_of(browser, "message")
        rows, shown = saved_springs(studio.output), revision(browser)
        go_to_frame(browser, 5)
        start = marker_pixel(browser, "estimate", "head_top")
        drag(browser, start, (start[0] + 5, start[1]), WIDTH)
        time.sleep(1.0)
        assert revision(browser) == shown
        assert saved_springs(studio.output) == rows
        screenshot(browser, "second_tab")
    finally:
        browser.close()
        browser.switch_to.window(first)


def test_a_frame_outside_the_tracked_range_takes_no_spring(studio, browser):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    open_page(browser, studio.url)
    last = browser.find_element(By.CSS_SELECTOR, 'input[data-testid="range-last"], '
                                                 '[data-testid="range-last"] input')
    last.send_keys(Keys.CONTROL, "a")
    last.send_keys("15")                       # the last tracked frame: 25 -> 15
    time.sleep(0.5)
    shown = revision(browser)
    browser.find_element(By.CSS_SELECTOR, '[data-testid="track-range"]').click()
    wait_for(lambda: revision(browser) > shown)
    assert "segment(s) solved" in text_of(browser, "timing")
    assert text_of(browser, "timing").startswith("2 segment(s)")      # frames 0 to 15
    go_to_frame(browser, 20)
    rows = saved_springs(studio.output)
    assert browser.execute_script(
        "return document.querySelectorAll('circle[data-role=\"estimate\"]').length") == 0
    truth = marker_pixel(browser, "truth", "left_hand")
    drag(browser, truth, (truth[0] + 4, truth[1]), WIDTH)
    wait_for(lambda: "outside the tracked range" in text_of(browser, "message"), timeout=20)
    assert saved_springs(studio.output) == rows
    screenshot(browser, "outside_tracked_range")


# ---------------------------------------------------------------------- what it serves
def raw_get(port: int, path: str, headers: dict | None = None) -> tuple[int, bytes]:
    """GET ``path`` exactly as written (no client-side normalisation of ``..``)."""
    import http.client

    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    try:
        connection.putrequest("GET", path, skip_host=False, skip_accept_encoding=True)
        for name, value in (headers or {}).items():
            connection.putheader(name, value)
        connection.endheaders()
        response = connection.getresponse()
        return response.status, response.read()
    finally:
        connection.close()


TRAVERSALS = [
    "/../../../../etc/passwd",
    "/studio/files/../../../../etc/passwd",
    "/studio/files/..%2F..%2F..%2F..%2Fetc%2Fpasswd",
    "/studio/files/%2e%2e/%2e%2e/etc/passwd",
    "/studio/files//etc/passwd",
    "/studio/files/%2Fetc%2Fpasswd",
    "/studio/frame/..%2F..%2Fetc%2Fpasswd",
    "/studio/frame/-1",
    "/studio/frame/26",
    "//etc/passwd",
    "/etc/passwd",
    "/_nicegui/static/../../../../../../etc/passwd",
]


def test_an_export_is_written_and_served_by_its_name(studio, browser):
    from selenium.webdriver.common.by import By

    open_page(browser, studio.url)
    browser.find_element(By.CSS_SELECTOR, '[data-testid="export-csv"]').click()
    wait_for(lambda: "wrote" in text_of(browser, "message"), timeout=60)
    assert (studio.output / "walk.csv").is_file()
    status, body = raw_get(studio.port, "/studio/files/walk.csv")
    assert status == 200 and body == (studio.output / "walk.csv").read_bytes()


@pytest.mark.parametrize("path", TRAVERSALS)
def test_a_path_outside_the_session_is_not_found(studio, path):
    status, body = raw_get(studio.port, path)
    assert status == 404, (path, status)
    assert b"root:" not in body


def test_the_session_files_and_frames_are_served(studio):
    status, body = raw_get(studio.port, "/studio/frame/3")
    assert status == 200 and body[:8] == b"\x89PNG\r\n\x1a\n"
    # a file is served by the name the session gave it, once it wrote it
    assert raw_get(studio.port, "/studio/files/springs.csv")[0] == 404
    assert raw_get(studio.port, "/")[0] == 200


def test_a_host_beyond_loopback_needs_the_token(tmp_path):
    require(CHROMIUM is not None, "chromium is not installed")
    server = StudioProcess(FAST, tmp_path / "session",
                           host="0.0.0.0")
    try:
        assert "?token=" in server.url
        token = server.url.split("?token=")[1]
        assert raw_get(server.port, "/")[0] == 403
        assert raw_get(server.port, "/studio/frame/0")[0] == 403
        assert raw_get(server.port, "/?token=wrong" + token[:-5])[0] == 403
        assert raw_get(server.port, "/", {"Cookie": "bayesmotion_studio_token=nope"})[0] == 403
        status, _ = raw_get(server.port, f"/?token={token}")
        assert status == 200
        assert raw_get(server.port, "/studio/frame/0",
                       {"Cookie": f"bayesmotion_studio_token={token}"})[0] == 200
        driver = chromium()
        try:        # the page works with the token in the address: its websocket passes
            driver.get(server.url.replace("0.0.0.0", "127.0.0.1"))
            wait_for(lambda: revision(driver) >= 0, timeout=60)
            assert "MPJPE" in text_of(driver, "score")
        finally:
            driver.quit()
    finally:
        server.stop()
