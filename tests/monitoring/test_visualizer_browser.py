"""The view in a real browser: headless Chromium driven by Playwright opens a replay and the
live page. Skipped where the ``playwright`` package or Chromium is missing (CI installs
neither; ``pip install playwright`` and Debian's ``chromium`` run it)."""

import os
import shutil
import time

import numpy as np
import pytest
from pydrake.geometry import Meshcat, MeshcatParams

from drake_vrb.monitoring.visualizer import SwarmVisualizer
from drake_vrb.quadrotor.params import QuadrotorParams

sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright package is not installed")
CHROMIUM = os.environ.get("CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
if not os.access(CHROMIUM, os.X_OK):
    pytest.skip(f"no Chromium at {CHROMIUM}", allow_module_level=True)

pytestmark = pytest.mark.slow
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking"]
# A node's world position (three.js is y-up: Meshcat turns z-up Drake coordinates by -90 deg
# about x, so three.js [x, y, z] = Drake [x, z, -y]) and whether it is visible.
NODE = """(p) => { const n = window.viewer.scene_tree.find(p.split('/').filter(x => x)).object;
  const v = new n.position.constructor(); n.getWorldPosition(v); return [v.x, v.y, v.z, n.visible]; }"""


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        yield browser
        browser.close()


def wait_for(page, expression, timeout=60.0):
    deadline = time.time() + timeout
    while not page.evaluate(expression):
        assert time.time() < deadline, expression
        time.sleep(0.1)


def test_cloud_replay_animates_in_chromium(browser, tmp_path, library_of, synthetic_flight):
    library = library_of(300)
    visualizer = SwarmVisualizer(Meshcat(MeshcatParams(host="127.0.0.1", port=0)), 300,
                                 QuadrotorParams.drake_default(), library=library)
    visualizer.start_recording(live=False)
    for t, positions, euler, jet, formation, _ in synthetic_flight(library, 3.0, visualizer.period, morph=(1.0, 2.0)):
        visualizer.draw(positions, euler, t, vrb=jet, formation=formation, assignment=np.arange(300))
    path = visualizer.finish_recording(tmp_path / "replay.html")
    page = browser.new_page()
    page.goto(path.resolve().as_uri(), wait_until="load")
    wait_for(page, "window.viewer && window.viewer.animator && window.viewer.animator.duration > 0")
    snapshots = visualizer.replay_stats["cloud_updates"]
    shown = {}
    for t in (0.5, 2.9):
        page.evaluate(f"window.viewer.animator.pause(); window.viewer.animator.seek({t})")
        shown[t] = [k for k in range(snapshots)
                    if page.evaluate(NODE, f"/drake/drake_vrb/vrb/cloud_snapshots/{k}")[3]]
        shown[f"vrb {t}"] = page.evaluate(NODE, "/drake/drake_vrb/vrb")[:3]
    assert len(shown[0.5]) == 1 and len(shown[2.9]) == 1 and shown[0.5] != shown[2.9]
    np.testing.assert_allclose(shown["vrb 0.5"], [0.5, 2.0, 0.0], atol=1e-6)  # the flight's VRB: x = t
    np.testing.assert_allclose(shown["vrb 2.9"], [2.9, 2.0, 0.0], atol=1e-6)
    page.close()


def test_live_page_takes_a_key_and_lists_the_status_lines_in_order(browser, library_of):
    library = library_of(300)
    meshcat = Meshcat(MeshcatParams(host="127.0.0.1", port=0))
    meshcat.AddButton("Forward (W)", "KeyW")
    visualizer = SwarmVisualizer(meshcat, 300, QuadrotorParams.drake_default(), library=library)
    positions = library[0].positions + [0.0, 0.0, 2.0]
    page = browser.new_page()
    page.goto(meshcat.web_url(), wait_until="commit")
    start = time.time()
    while meshcat.GetButtonClicks("Forward (W)") == 0:
        assert time.time() < start + 30.0, "the page never took a key press"
        visualizer.draw(positions, np.zeros((300, 3)), time.time() - start, formation=0,
                        assignment=np.arange(300), request=[1.0, 1.0])
        page.keyboard.press("KeyW")
        time.sleep(0.05)
    time.sleep(0.6)
    visualizer.draw(positions, np.zeros((300, 3)), time.time() - start, formation=0, assignment=np.arange(300),
                    request=[1.0, 1.0])
    time.sleep(0.5)
    labels = page.evaluate("Array.from(document.querySelectorAll('.dg .property-name')).map(e => e.textContent)")
    status = [label for label in labels if label.startswith(("View:", "Formation:", "Requested:", "Margin"))]
    assert status == ["View: cloud, 300 quads", "Formation: Grid", "Requested: Disk (pending)",
                      "Margin: min 0.55 m"]
    assert labels.index("Forward (W)") < labels.index("View: cloud, 300 quads")
    page.close()
