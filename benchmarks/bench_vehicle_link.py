"""The vehicle link at scale: 50 simulated vehicles, one ground side streaming a target to each
at 50 Hz while they stream telemetry back (LOCAL_POSITION_NED and ATTITUDE_QUATERNION at 50 Hz,
as ``drake-vrb fly`` asks), over loopback UDP in PX4's port layout (vehicles 10..50 share one
ground port).

Prints bytes per second each way (MAVLink frames; add 28 B of IPv4/UDP header per datagram for
the wire), messages per second, losses (sequence gaps), the ground side's CPU per 50 Hz tick
and the vehicle server's CPU.

    python benchmarks/bench_vehicle_link.py [--vehicles 50] [--rate 50] [--duration 10] [--signed]
"""

import argparse
import json
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

from drake_vrb.mavlink.link import parse_udp_endpoints
from drake_vrb.mavlink.link_signing import LinkSigning, write_key_file
from drake_vrb.vehicles.ground_link import SwarmLink

KEY = bytes(range(32))


def cpu_seconds(pid):
    """User + system CPU seconds of process ``pid`` (Linux /proc)."""
    fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--vehicles", type=int, default=50)
    parser.add_argument("--rate", type=float, default=50.0)
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--base-port", type=int, default=24540)
    parser.add_argument("--signed", action="store_true", help="MAVLink 2 signing on every link")
    args = parser.parse_args()
    n, base = args.vehicles, args.base_port
    out = pathlib.Path(tempfile.mkdtemp(prefix="bench_vehicle_link_"))
    extra, signing = [], None
    if args.signed:
        extra = ["--signing-key", str(write_key_file(out / "key", KEY))]
        signing = LinkSigning(KEY)
    server = subprocess.Popen([sys.executable, "-m", "drake_vrb.apps.cli", "vehicles", "--count", str(n),
                               "--base-port", str(base), "--gcs-port", "0", "--out", str(out), *extra],
                              stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    link = SwarmLink(parse_udp_endpoints(f"udpin:127.0.0.1:{base}-{base + 9}"), signing=signing,
                     telemetry_rate=args.rate, rate=args.rate)
    try:
        start = time.monotonic()
        if not link.wait_until(lambda: len(link.vehicles) == n and all(r.home for r in link.vehicles.values()), 60):
            raise SystemExit(f"only {len(link.vehicles)} of {n} vehicles answered")
        print(f"{n} vehicles discovered in {time.monotonic() - start:.1f} s{' (signed links)' if args.signed else ''}")
        link.world_reference = link.vehicles[1].home[:3]
        ids = sorted(link.vehicles)
        targets = {i: link.world_state(i)[:3] + [0.0, 0.0, 1.0] for i in ids}
        link.wait_until(lambda: False, 2.0)  # telemetry at the requested rates
        counters = lambda: sum(np.array([c.bytes_in, c.bytes_out, c.messages_in, c.messages_out])  # noqa: E731
                               for c in (link.counters for link in link.links))
        before, lost_before = counters(), sum(r.lost for r in link.vehicles.values())
        ground_cpu, server_cpu, wall = time.process_time(), cpu_seconds(server.pid), time.monotonic()
        ticks, tick_cpu, late = 0, [], 0
        next_tick = wall
        while time.monotonic() - wall < args.duration:
            c0 = time.process_time()
            for i in ids:
                link.send_target(i, targets[i], np.zeros(3), np.zeros(3), 0.0)
            link.poll()
            tick_cpu.append(time.process_time() - c0)
            ticks += 1
            next_tick += 1.0 / args.rate
            if next_tick < time.monotonic():
                late += 1
            while time.monotonic() < next_tick:  # read telemetry until the next tick is due
                link.poll(timeout=max(next_tick - time.monotonic(), 0.0))
        elapsed = time.monotonic() - wall
        ground_cpu = time.process_time() - ground_cpu
        server_cpu = cpu_seconds(server.pid) - server_cpu
        bytes_in, bytes_out, messages_in, messages_out = (counters() - before) / elapsed
        lost = sum(r.lost for r in link.vehicles.values()) - lost_before
    finally:
        link.close()
        server.send_signal(signal.SIGTERM)
        server.wait(30)
    report = json.loads((out / "vehicles.json").read_text())
    accepted = sum(v["messages"].get("targets accepted", 0) for v in report["vehicles"])
    frame = 65 + (13 if args.signed else 0)
    print(f"ground -> vehicles: {messages_out:.0f} msg/s, {bytes_out / 1e3:.1f} kB/s of MAVLink frames "
          f"({frame} B per SET_POSITION_TARGET_LOCAL_NED; {(bytes_out + 28 * messages_out) * 8 / 1e6:.2f} Mbit/s "
          f"with IPv4/UDP headers), {ticks / elapsed:.1f} ticks/s ({late} late)")
    print(f"vehicles -> ground: {messages_in:.0f} msg/s, {bytes_in / 1e3:.1f} kB/s "
          f"({(bytes_in + 28 * messages_in) * 8 / 1e6:.2f} Mbit/s with headers), {lost} lost (sequence gaps)")
    print(f"targets accepted by the vehicles: {accepted} (sent {int(messages_out * elapsed)} in the timed part "
          f"and before)")
    print(f"ground CPU: {ground_cpu / elapsed * 100:.1f}% of a core; per tick (50 targets + reading) median "
          f"{np.median(tick_cpu) * 1e3:.2f} ms, p99 {np.percentile(tick_cpu, 99) * 1e3:.2f} ms")
    print(f"vehicle server CPU ({n} simulated vehicles, dynamics included): {server_cpu / elapsed * 100:.0f}% "
          f"of a core; it simulated {report['simulated_time']:.1f} s in {report['wall_time']:.1f} s wall "
          f"({report['simulated_time'] / report['wall_time']:.2f}x real time)")


if __name__ == "__main__":
    main()
