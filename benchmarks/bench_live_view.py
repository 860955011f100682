"""The live Meshcat view as a pilot sees it: a real (headless) Chromium opens the page of a
``drake-vrb teleop --input keyboard`` session and flies, for N = 5, 200, 1000 and 5000 quads.

For each size the main process runs what ``drake-vrb teleop`` runs (``run_simulation`` at real
time with a ``MeshcatKeyboardSource`` and the scenario's viewer); a child process drives
Chromium with Playwright (the ``playwright`` package, the system's ``/usr/bin/chromium``,
software WebGL) and presses W every 100 ms from the moment it opens the page. Reported:

* TTI: time to interactive, from opening the page (once the simulation runs) to the first key
  press that changes the operator command (the source's own poll sees a non-neutral command);
  "bind" is when the page received its first key binding;
* page fps: ``requestAnimationFrame`` callbacks per second, over 5 s starting 1 s after TTI;
  first measured for an empty Meshcat page, the ceiling of software rasterisation (12-17 on
  the 2-core development machine at 1280x720);
* ws kB/s and msgs/s: websocket traffic that reached the page in that window;
* lag: how old the view is (a stamp sent twice a second from the simulation loop, read by
  the page), median and growth per second (a growing lag = an unbounded server queue);
* RTF: simulated / wall seconds over the same window (target 1.0);
* replay: the session's replay (MB, simulated seconds), and a 60 s synthetic flight through
  the same ``SwarmVisualizer`` (the formation morphs between two letters every 20 s while the
  VRB flies a circle): MB, and the time Chromium needs to load it and the frames per second it
  plays at;
* view ms/s: Python time the viewer takes per simulated second (live view and replay, in that
  synthetic flight paced as real time): its cost on the simulation side;
* with ``--synthetic``, rows marked * stream that synthetic flight live at real time without a
  simulation: the view alone, at sizes the simulation cannot yet fly in real time.

Run:  python benchmarks/bench_live_view.py [--sizes 5 200 1000 5000] [--window 5]
      [--replay-seconds 60] [--synthetic] [--set KEY=VALUE] [--width 1280 --height 720]
Needs ``pip install playwright`` (not Playwright's own browsers) and Chromium at
``/usr/bin/chromium`` (or ``--chromium PATH``); without them it says so and exits.
"""

import argparse
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

REPO = pathlib.Path(__file__).resolve().parent.parent
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
SHIPPED = {5: REPO / "diagrams" / "paper_exp1_five_quads.yaml", 200: REPO / "diagrams" / "paper_200_msl.yaml"}
LIBRARY = """
num_quads: {n}
safety_diameter: 0.6
transformation_duration: 10.0
formations:
  - {{name: M, generator: {{kind: text, text: M, spacing: 1.0}}}}
  - {{name: S, generator: {{kind: text, text: S, spacing: 1.0}}}}
"""
SCENARIO = """
num_quads: {n}
formations: {library}
initial_vrb: {{position: [0.0, 0.0, 3.0], yaw: 0.0}}
obstacles: [{{center: [{x}, 10.0], radius: 2.0}}, {{center: [{x}, -20.0], radius: 3.0}}]
rates: {{controller: 0.015625, planning: 0.015625}}
"""
STAMP = "/drake/__bench_stamp"

# Runs in the page before Meshcat's scripts (epoch ms, comparable with time.time() * 1000).
INIT_JS = r"""
(() => {
  const now = () => performance.timeOrigin + performance.now();
  const H = window.__h = {raf: [], buckets: [], lag: [], keydowns: [], set_control: null, bytes: 0, msgs: 0};
  const WS = window.WebSocket;
  function Wrapped(url, protocols) {
    const ws = protocols === undefined ? new WS(url) : new WS(url, protocols);
    let b0 = 0, bb = 0, bn = 0;
    ws.addEventListener('message', (e) => {
      const t = now(), n = e.data.byteLength !== undefined ? e.data.byteLength : e.data.length;
      H.bytes += n; H.msgs += 1;
      if (t - b0 >= 250) { if (b0) H.buckets.push([b0, bb, bn]); b0 = t; bb = 0; bn = 0; }
      bb += n; bn += 1;
    });
    return ws;
  }
  Wrapped.prototype = WS.prototype;
  for (const k of ['CONNECTING', 'OPEN', 'CLOSING', 'CLOSED']) Wrapped[k] = WS[k];
  window.WebSocket = Wrapped;
  window.addEventListener('keydown', () => { H.keydowns.push(now()); }, true);
  function wrap(v) {
    v.__wrapped = true;
    const hc = v.handle_command.bind(v);
    v.handle_command = (c) => {
      hc(c);
      if (c.type === 'set_control' && H.set_control === null) H.set_control = now();
      if (c.type === 'set_property' && c.path.endsWith('__bench_stamp')) H.lag.push([now(), now() - c.value]);
    };
  }
  function frame() {
    H.raf.push(now());
    if (window.viewer && !window.viewer.__wrapped) wrap(window.viewer);
    requestAnimationFrame(frame);
  }
  requestAnimationFrame(frame);
})();
"""

OPEN_JS = r"""
(() => {
  const H = window.__r = {cmds: 0, anim: null, raf: [], last: null};
  function wrap(v) {
    v.__w = true;
    const f = v.handle_command_bytearray.bind(v);
    v.handle_command_bytearray = (a) => { f(a); H.cmds += 1; H.last = performance.now(); };
    const g = v.handle_command.bind(v);
    v.handle_command = (c) => { g(c); if (c.type === 'set_animation') H.anim = performance.now(); };
  }
  function frame() {
    H.raf.push(performance.now());
    if (window.viewer && !window.viewer.__w) wrap(window.viewer);
    requestAnimationFrame(frame);
  }
  requestAnimationFrame(frame);
})();
"""


def browser_available(chromium):
    try:
        import playwright  # noqa: F401
    except ImportError:
        return "the Python package playwright is not installed (pip install playwright)"
    if not (chromium and os.access(chromium, os.X_OK)):
        return f"no Chromium at {chromium} (apt-get install chromium, or --chromium PATH)"
    return None


def launch(pw, args):
    browser = pw.chromium.launch(executable_path=args.chromium, headless=True, args=CHROMIUM_ARGS)
    return browser, browser.new_context(viewport={"width": args.width, "height": args.height})


def browser_main(args):
    """Child process: open the live page, press W until the main process saw the command
    change (the flag file), then measure for ``window`` seconds."""
    from playwright.sync_api import sync_playwright
    flag = pathlib.Path(args.flag)
    out = {}
    with sync_playwright() as pw:
        browser, context = launch(pw, args)
        context.add_init_script(INIT_JS)
        page = context.new_page()
        page.set_default_timeout(120_000)
        out["t_nav"] = time.time()
        page.goto(args.url, wait_until="commit")
        t_first, k = None, 0
        while True:
            now = time.time()
            if t_first is None and flag.exists():
                t_first = out["t_interactive"] = float(flag.read_text())
            if t_first is not None and now > t_first + 1.0 + args.window:
                break
            if t_first is None and now > out["t_nav"] + args.tti_timeout:
                out["timeout"] = True
                break
            page.keyboard.press("KeyW" if t_first is None or k % 8 else "KeyS")
            k += 1
            time.sleep(0.1 if t_first is None else 0.25)
        out["page"] = page.evaluate("window.__h")
        browser.close()
    pathlib.Path(args.result).write_text(json.dumps(out))


def open_replay(path, args):
    """Load a replay file in Chromium: seconds from opening it until the last of its commands
    ran (the animation is set and no command came for 3 s), then play it for 3 s and count
    frames."""
    from playwright.sync_api import sync_playwright
    with sync_playwright() as pw:
        browser, context = launch(pw, args)
        context.add_init_script(OPEN_JS)
        page = context.new_page()
        start = time.time()
        page.goto(pathlib.Path(path).resolve().as_uri(), wait_until="load", timeout=600_000)
        while time.time() < start + 600:
            anim, last, now = page.evaluate("[window.__r.anim, window.__r.last, performance.now()]")
            if anim is not None and last is not None and now - last > 3000:
                break
            time.sleep(0.2)
        loaded = max(anim or 0, last or 0) / 1000.0  # performance.now() counts from navigation
        page.evaluate("window.viewer.animator.reset(); window.viewer.animator.play();")
        n0 = page.evaluate("[window.__r.raf.length, performance.now()]")
        time.sleep(3.0)
        n1 = page.evaluate("[window.__r.raf.length, performance.now()]")
        browser.close()
    return loaded, (n1[0] - n0[0]) / ((n1[1] - n0[1]) / 1000.0)


def scenario_for(n, folder, overrides=()):
    """The scenario of size ``n`` (shipped, or letters generated here with two cylinders
    beyond them), with ``visualization`` keys overridden by ``key=value`` strings."""
    from pydrake.common.yaml import yaml_load

    from drake_vrb.scenario import load_scenario
    if n in SHIPPED:
        path = SHIPPED[n]
    else:
        library = folder / f"library_{n}.yaml"
        library.write_text(LIBRARY.format(n=n))
        path = folder / f"scenario_{n}.yaml"
        path.write_text(SCENARIO.format(n=n, library=library, x=1.2 * np.sqrt(n) + 10.0))
    scenario = load_scenario(path)
    for item in overrides:
        key, value = item.split("=", 1)
        setattr(scenario.config.visualization, key, yaml_load(data=f"value: {value}")["value"])
    scenario.config.visualization.__post_init__()
    return scenario


def window_rate(times, t0, t1):
    return sum(1 for x in times if t0 <= x <= t1) / (t1 - t0)


def empty_page(folder, args):
    """The reference: Meshcat's page with nothing but a key binding, redrawn 32 times a second
    (an empty path is posed; Meshcat renders a frame only after a message)."""
    from pydrake.geometry import Meshcat, MeshcatParams
    from pydrake.math import RigidTransform

    meshcat = Meshcat(MeshcatParams(host="127.0.0.1", port=0))
    meshcat.AddButton("Forward (W)", "KeyW")
    flag, result = folder / "flag_empty", folder / "browser_empty.json"
    child = subprocess.Popen([sys.executable, __file__, "--browser", "--url", meshcat.web_url(), "--flag", str(flag),
                              "--result", str(result), "--window", str(args.window), "--tti-timeout",
                              str(args.tti_timeout), "--width", str(args.width), "--height", str(args.height),
                              "--chromium", args.chromium])
    while child.poll() is None:
        if not flag.exists() and meshcat.GetButtonClicks("Forward (W)"):
            flag.write_text(repr(time.time()))
        meshcat.SetTransform("/drake/__bench_empty", RigidTransform([0.0, 0.0, time.time() % 1.0]))
        time.sleep(1.0 / 32.0)
    browser = json.loads(result.read_text())
    t_first, page = browser["t_interactive"], browser["page"]
    return {"n": 0, "view": "empty", "tti_s": t_first - browser["t_nav"],
            "page_fps": window_rate([x / 1000 for x in page["raf"]], t_first + 1.0, t_first + 1.0 + args.window)}


def live_session(n, scenario, folder, args):
    """One teleop session with the browser child; returns the row's live figures."""
    from pydrake.geometry import Meshcat, MeshcatParams

    from drake_vrb.operator_input.live_meshcat import MeshcatKeyboardSource
    from drake_vrb.operator_input.scripted import OperatorScript
    from drake_vrb.simulation import run_simulation

    scenario.config.operator = OperatorScript()  # the live source replaces the script
    meshcat = Meshcat(MeshcatParams(host="127.0.0.1", port=0))
    flag, result = folder / f"flag_{n}", folder / f"browser_{n}.json"
    samples = []  # (wall, simulated time) from the source's polls
    stamps, child = [], []
    command = [sys.executable, __file__, "--browser", "--url", meshcat.web_url(), "--flag", str(flag),
               "--result", str(result), "--window", str(args.window), "--tti-timeout", str(args.tti_timeout),
               "--width", str(args.width), "--height", str(args.height), "--chromium", args.chromium]

    class TimedKeyboard(MeshcatKeyboardSource):
        """Opens the page once the simulation runs (its first poll), marks the first poll whose
        command is not neutral, stamps the view every 0.5 s of wall clock."""

        def _poll(self, t):
            if not child:
                child.append(subprocess.Popen(command))
            elif child[0].poll() is not None:
                # The page is done: end the session as Ctrl-C does, from a discrete update (so
                # every log has the same samples).
                raise KeyboardInterrupt
            poll = super()._poll(t)
            wall = time.time()
            samples.append((wall, t))
            if poll.command is not None and np.any(poll.command != 0) and not flag.exists():
                flag.write_text(repr(wall))
            if not stamps or wall - stamps[-1] >= 0.5:
                meshcat.SetProperty(STAMP, "renderOrder", wall * 1000.0)
                stamps.append(wall)
            return poll

    source = TimedKeyboard(meshcat, scenario.library.names, period=scenario.config.rates.planning)
    out_dir = folder / f"session_{n}"
    try:
        summary = run_simulation(scenario, out_dir, meshcat=meshcat, realtime=True, duration=1e6,
                                 operator_source=source, progress=False)
    finally:
        source.close()
    row = page_row(result, samples, args, n=n, view=summary["replay"]["plan"])
    return row, summary, out_dir


def page_row(result, samples, args, **row):
    """The page's figures from the browser child's ``result`` file; ``samples`` are ``(wall,
    simulated time)`` pairs of the stream."""
    browser = json.loads(result.read_text()) if result.exists() else {}
    page = browser.get("page") or {}
    t_nav, t_first = browser.get("t_nav"), browser.get("t_interactive")
    if not t_first:
        row["tti_s"] = None
        return row
    w0, w1 = t_first + 1.0, t_first + 1.0 + args.window
    row["tti_s"] = t_first - t_nav
    row["bind_s"] = page["set_control"] / 1000 - t_nav if page.get("set_control") else None
    row["page_fps"] = window_rate([x / 1000 for x in page["raf"]], w0, w1)
    buckets = [(b[0] / 1000, b[1], b[2]) for b in page["buckets"] if w0 <= b[0] / 1000 <= w1]
    row["ws_kB_s"] = sum(b[1] for b in buckets) / args.window / 1000
    row["ws_msgs_s"] = sum(b[2] for b in buckets) / args.window
    lag = [(x[0] / 1000, x[1] / 1000) for x in page["lag"] if w0 <= x[0] / 1000 <= w1]
    row["lag_s"] = float(np.median([x[1] for x in lag])) if lag else None
    row["lag_growth"] = (lag[-1][1] - lag[0][1]) / (lag[-1][0] - lag[0][0]) if len(lag) > 2 else None
    inside = [s for s in samples if w0 <= s[0] <= w1]
    row["rtf"] = (inside[-1][1] - inside[0][1]) / (inside[-1][0] - inside[0][0]) if len(inside) > 2 else None
    return row


def synthetic_frames(scenario, seconds, period):
    """A synthetic flight of the scenario's swarm: the VRB circles at 1 m/s and yaws with its
    heading, the formation morphs between the library's first two formations over 4 s every
    20 s, each quad wobbles 3 cm (so the shape changes all the time: the worst case for the
    replay's size). Yields ``(t, positions, euler, vrb jet, formation index)``."""
    library, n = scenario.library, scenario.num_quads
    a, b = (library[name].positions for name in library.names[:2])
    rng = np.random.default_rng(0)
    phase, frequency = rng.uniform(0, 2 * np.pi, (n, 3)), rng.uniform(0.3, 0.7, (n, 3))
    radius = 20.0 + float(np.abs(a).max())
    for k in range(int(round(seconds / period)) + 1):
        t = k * period
        cycle, local = divmod(t, 20.0)
        s = float(np.clip((local - 16.0) / 4.0, 0.0, 1.0))
        s = s * s * (3 - 2 * s)
        start, end = (a, b) if int(cycle) % 2 == 0 else (b, a)
        relative = (1 - s) * start + s * end + 0.03 * np.sin(2 * np.pi * frequency * t + phase)
        angle = t / radius
        yaw = angle + np.pi / 2
        R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        center = np.array([radius * np.cos(angle), radius * np.sin(angle), 3.0])
        jet = np.zeros((2, 5, 3))
        jet[0, 0], jet[0, 1] = center, [-np.sin(angle), np.cos(angle), 0.0]
        jet[1, 0, 2], jet[1, 1, 2] = yaw, 1.0 / radius
        euler = np.zeros((n, 3))
        euler[:, 2] = yaw
        formation = (0 if s < 0.5 else 1) if int(cycle) % 2 == 0 else (1 if s < 0.5 else 0)
        yield t, center + relative @ R.T, euler, jet, formation


def synthetic_visualizer(scenario, meshcat):
    from drake_vrb.monitoring.visualizer import SwarmVisualizer
    return SwarmVisualizer(meshcat, scenario.num_quads, scenario.params, scenario.obstacles,
                           config=scenario.config.visualization, library=scenario.library,
                           transformation_duration=4.0)


def synthetic_replay(scenario, folder, seconds):
    """``seconds`` of :func:`synthetic_frames` through the scenario's SwarmVisualizer, live view
    and replay as in teleop; returns the replay's path, its counters and the viewer's cost (ms
    of Python per simulated second, the live view paced as if in real time)."""
    from drake_vrb.monitoring.visualizer import private_meshcat

    n = scenario.num_quads
    visualizer = synthetic_visualizer(scenario, private_meshcat())
    now = [0.0]
    visualizer.clock = lambda: now[0]
    visualizer.start_recording(live=True)
    cost = 0.0
    for t, positions, euler, jet, formation in synthetic_frames(scenario, seconds, visualizer.period):
        now[0] = t
        start = time.perf_counter()
        visualizer.draw(positions, euler, t, vrb=jet, formation=formation, assignment=np.arange(n))
        cost += time.perf_counter() - start
    path = visualizer.finish_recording(folder / f"synthetic_{n}.html")
    return path, visualizer.replay_stats, 1e3 * cost / seconds


def synthetic_session(n, scenario, folder, args):
    """The live page of :func:`synthetic_frames` streamed at real time (no simulation): the
    view alone, at any size, whatever the simulation's own speed."""
    from pydrake.geometry import Meshcat, MeshcatParams

    meshcat = Meshcat(MeshcatParams(host="127.0.0.1", port=0))
    meshcat.AddButton("Forward (W)", "KeyW")
    visualizer = synthetic_visualizer(scenario, meshcat)
    visualizer.set_target_realtime_rate(1.0)
    flag, result = folder / f"flag_synthetic_{n}", folder / f"browser_synthetic_{n}.json"
    child = subprocess.Popen([sys.executable, __file__, "--browser", "--url", meshcat.web_url(), "--flag", str(flag),
                              "--result", str(result), "--window", str(args.window), "--tti-timeout",
                              str(args.tti_timeout), "--width", str(args.width), "--height", str(args.height),
                              "--chromium", args.chromium])
    samples, stamps = [], []
    start = time.time()
    for t, positions, euler, jet, formation in synthetic_frames(scenario, 1e6, visualizer.period):
        wait = start + t - time.time()
        if wait > 0:
            time.sleep(wait)
        if child.poll() is not None:
            break
        visualizer.draw(positions, euler, t, vrb=jet, formation=formation, assignment=np.arange(n))
        wall = time.time()
        samples.append((wall, t))
        if not flag.exists() and meshcat.GetButtonClicks("Forward (W)"):
            flag.write_text(repr(wall))
        if not stamps or wall - stamps[-1] >= 0.5:
            meshcat.SetProperty(STAMP, "renderOrder", wall * 1000.0)
            stamps.append(wall)
    return page_row(result, samples, args, n=n, view=visualizer.plan.representation + "*")


def fmt(value, spec):
    return "-" if value is None else format(value, spec)


def print_row(row, json_path):
    session = (f"{row['session_replay_mb']:>6.1f} MB {row['session_s']:>5.1f} s" if "session_s" in row
               else f"{'-':>16}")
    print(f"{row['n']:>5} {row['view']:>6} {fmt(row['tti_s'], '6.2f')} {fmt(row.get('bind_s'), '6.2f')} "
          f"{fmt(row.get('page_fps'), '8.1f')} {fmt(row.get('ws_kB_s'), '8.1f')} {fmt(row.get('ws_msgs_s'), '6.0f')} "
          f"{fmt(row.get('lag_s'), '6.2f')} {fmt(row.get('lag_growth'), '7.2f')} {fmt(row.get('rtf'), '5.2f')} | "
          f"{session} | {fmt(row.get('replay_mb'), '9.1f')} {fmt(row.get('replay_load_s'), '6.1f')} "
          f"{fmt(row.get('replay_play_fps'), '8.1f')} {fmt(row.get('view_ms_per_s'), '9.1f')}", flush=True)
    if json_path:
        with open(json_path, "a") as f:
            f.write(json.dumps(row, default=float) + "\n")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[5, 200, 1000, 5000])
    parser.add_argument("--window", type=float, default=5.0)
    parser.add_argument("--tti-timeout", type=float, default=90.0)
    parser.add_argument("--replay-seconds", type=float, default=60.0, help="synthetic replay length (0: none)")
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    parser.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    parser.add_argument("--synthetic", action="store_true",
                        help="also stream a synthetic flight at real time (the view alone, rows marked *)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a visualization key, e.g. --set representation=full")
    parser.add_argument("--json", help="also append the rows to this JSON-lines file")
    parser.add_argument("--browser", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--url", help=argparse.SUPPRESS)
    parser.add_argument("--flag", help=argparse.SUPPRESS)
    parser.add_argument("--result", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.browser:
        return browser_main(args)
    missing = browser_available(args.chromium)
    if missing:
        print(f"bench_live_view: skipped: {missing}")
        return 0
    print(f"{'N':>5} {'view':>6} {'TTI s':>6} {'bind s':>6} {'page fps':>8} {'ws kB/s':>8} {'msgs/s':>6} {'lag s':>6} "
          f"{'lag s/s':>7} {'RTF':>5} | {'session replay':>16} | {'replay MB':>9} {'load s':>6} {'play fps':>8} "
          f"{'view ms/s':>9}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = pathlib.Path(tmp)
        empty = empty_page(folder, args)
        print(f"empty page (reference): TTI {empty['tti_s']:.2f} s, {empty['page_fps']:.1f} fps", flush=True)
        if args.json:
            with open(args.json, "a") as f:
                f.write(json.dumps(empty) + "\n")
        for n in args.sizes:
            row, summary, out_dir = live_session(n, scenario_for(n, folder, args.set), folder, args)
            html = out_dir / "replay.html"
            row["session_replay_mb"] = html.stat().st_size / 1e6
            row["session_s"] = summary["simulated_time"]
            if args.replay_seconds > 0:
                path, stats, row["view_ms_per_s"] = synthetic_replay(scenario_for(n, folder, args.set), folder,
                                                                     args.replay_seconds)
                row["replay_mb"] = path.stat().st_size / 1e6
                row["replay_load_s"], row["replay_play_fps"] = open_replay(path, args)
                row["replay_stats"] = stats
                path.unlink()
            print_row(row, args.json)
            if args.synthetic:
                print_row(synthetic_session(n, scenario_for(n, folder, args.set), folder, args), args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
