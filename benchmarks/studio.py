"""The studio's click-to-redraw latency, measured in the browser.

    python benchmarks/studio.py [--drags 12] [--screenshot docs/images/studio.png]

Starts ``bayesmotion studio`` on the synthetic walk (the edge sensors alone) as a user
starts it, opens it in headless Chromium (Selenium; Debian's chromium and chromium-driver),
and drags a marker to its true position on one frame after another, as a user correcting
the figure would. Each latency is measured inside the page, on the browser's clock: from the
``mouseup`` on the video to the moment the page shows the new estimate (the revision label
changes; the overlay and the score arrive in the same update). Printed per drag and as the
median and largest, beside the server's own share (re-solving the touched segments,
blending, saving the springs, scoring) as the page reports it. Goal: under 0.3 s on 2 cores.
"""

from __future__ import annotations

import argparse
import re
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from studio_support import (  # noqa: E402 - the tests' studio process and browser
    StudioProcess,
    chromium,
    drag,
    go_to_frame,
    marker_pixel,
    open_page,
    revision,
    text_of,
)

WIDTH = 160
WATCH = """
const label = document.querySelector('[data-testid="revision"]');
const image = document.querySelector('[data-testid="video"] img');
window.studioTimes = {up: null, shown: null};
image.addEventListener('mouseup', () => { window.studioTimes.up = performance.now();
                                          window.studioTimes.shown = null; });
new MutationObserver(() => {
    if (window.studioTimes.up !== null && window.studioTimes.shown === null)
        window.studioTimes.shown = performance.now();
}).observe(label, {childList: true, subtree: true, characterData: true});
"""
WAIT = """
const done = arguments[arguments.length - 1];
const check = () => window.studioTimes.shown !== null ? done(window.studioTimes)
                                                       : setTimeout(check, 5);
check();
"""
MOVES = [(20, "left_hand"), (5, "right_hand"), (10, "left_ankle"), (15, "head_top"),
         (2, "right_knee"), (22, "left_elbow"), (8, "right_toe"), (12, "left_knee"),
         (18, "right_elbow"), (24, "left_toe"), (3, "chest"), (14, "right_ankle")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--drags", type=int, default=12)
    parser.add_argument("--screenshot", type=Path, default=None,
                        help="save the page after the drags as this PNG")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        started = time.perf_counter()
        server = StudioProcess([], Path(folder) / "session")
        print(f"studio on the synthetic walk: listening after "
              f"{time.perf_counter() - started:.1f} s (prior, video, first solve)")
        driver = chromium()
        try:
            open_page(driver, server.url)
            driver.execute_script(WATCH)
            page, solve = [], []
            for index in range(args.drags):
                frame, marker = MOVES[index % len(MOVES)]
                go_to_frame(driver, frame)
                shown = revision(driver)
                start = marker_pixel(driver, "estimate", marker)
                truth = marker_pixel(driver, "truth", marker)
                drag(driver, start, truth, WIDTH)
                # one call that returns when the page has redrawn: polling the page from
                # here would take the CPU the server needs (2 cores for all three)
                times = driver.execute_async_script(WAIT)
                assert revision(driver) > shown
                latency = (times["shown"] - times["up"]) / 1000.0
                server_s = float(re.search(r"in ([0-9.]+) s", text_of(driver, "timing"))
                                 .group(1))
                page.append(latency)
                solve.append(server_s)
                print(f"  drag {index + 1:2d}: {marker:11s} on frame {frame:2d}: "
                      f"click to redraw {latency:.3f} s (server {server_s:.3f} s); "
                      f"{text_of(driver, 'score')}")
            if args.screenshot:
                args.screenshot.parent.mkdir(parents=True, exist_ok=True)
                driver.save_screenshot(str(args.screenshot))
                print(f"saved {args.screenshot}")
        finally:
            driver.quit()
            server.stop()
    median, server_median = statistics.median(page), statistics.median(solve)
    print(f"click to redraw over {len(page)} drags: median {median:.3f} s, largest "
          f"{max(page):.3f} s (goal < 0.3 s); the server's share: median "
          f"{server_median:.3f} s, {server_median / median:.0%} of the median")


if __name__ == "__main__":
    main()
