"""Helpers of the visualizer tests: a Meshcat that counts what it sends, replay decoding, a
two-formation library of any size and a synthetic flight."""

import functools

import msgpack
import numpy as np
import pytest

from drake_vrb.formations import FormationLibrary
from drake_vrb.formations.formation import from_points, grid
from drake_vrb.monitoring.visualizer import static_html_commands

SENDS = {"SetObject", "SetTransform", "SetProperty", "SetLineSegments", "SetLine", "AddButton",
         "DeleteButton", "Delete", "SetCamera", "SetCameraPose"}


class CountingMeshcat:
    """Forwards to a real Meshcat and records every call that sends a message: ``(clock(),
    method, path, bytes)``, bytes as packed by Drake (objects, transforms, properties; 100 for
    controls). ``SetSimulationTime`` sends Drake's real-time rate at most every
    ``realtime_rate_period`` (0.25 s) of wall clock: counted as such."""

    def __init__(self, meshcat, clock):
        self._meshcat, self._clock = meshcat, clock
        self.sent = []
        self._rate_sent = -np.inf

    def __getattr__(self, name):
        attr = getattr(self._meshcat, name)
        if name == "SetSimulationTime":
            def set_time(t):
                attr(t)
                if self._clock() - self._rate_sent >= 0.25:
                    self._rate_sent = self._clock()
                    self.sent.append((self._clock(), name, "", 30))
            return set_time
        if name not in SENDS:
            return attr

        def send(*args, **kwargs):
            attr(*args, **kwargs)
            path = args[0] if args and isinstance(args[0], str) else ""
            size = 100
            if name in ("SetObject", "SetLineSegments", "SetLine"):
                size = len(self._meshcat._GetPackedObject(path))
            elif name == "SetTransform":
                size = len(self._meshcat._GetPackedTransform(path))
            elif name == "SetProperty":
                size = len(self._meshcat._GetPackedProperty(path, args[1]))
            self.sent.append((self._clock(), name, path, size))
        return send

    def rates(self, start, stop):
        """(messages per second, bytes per second) sent in [start, stop) of the clock."""
        inside = [s for s in self.sent if start <= s[0] < stop]
        return len(inside) / (stop - start), sum(s[3] for s in inside) / (stop - start)


class Clock:
    """A settable clock for the visualizer's wall-clock rate limits."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


@pytest.fixture
def clock():
    return Clock()


@pytest.fixture
def counting_meshcat():
    """``counting_meshcat(meshcat, clock)``: a :class:`CountingMeshcat`."""
    return CountingMeshcat


def ext_array(value):
    """A msgpack float32 extension (type 23) as a numpy array."""
    assert isinstance(value, msgpack.ExtType) and value.code == 23
    return np.frombuffer(value.data, dtype=np.float32)


def animation_tracks(commands):
    """``{path: {track: (times (s), values)}}`` of the set_animation command."""
    (animation,) = [c for c in commands if c["type"] == "set_animation"]
    tracks = {}
    for entry in animation["animations"]:
        clip = entry["clip"]
        tracks[entry["path"]] = {
            track["name"]: (np.array([key["time"] for key in track["keys"]]) / clip["fps"],
                            [key["value"] for key in track["keys"]])
            for track in clip["tracks"]}
    return tracks


def replay_objects(commands):
    """``{path: object}`` of the set_object commands (the last one per path)."""
    return {c["path"]: c["object"] for c in commands if c["type"] == "set_object"}


def cloud_points(obj):
    """``(points (M, 3), colours (M, 3))`` of a packed point cloud or line-segments object."""
    attributes = obj["geometries"][0]["data"]["attributes"]
    points = ext_array(attributes["position"]["array"]).reshape(-1, 3)
    colors = ext_array(attributes["color"]["array"]).reshape(-1, 3) if "color" in attributes else None
    return points, colors


@pytest.fixture(scope="session")
def points_of():
    """``points_of(obj)``: :func:`cloud_points` (the points and colours of a packed cloud)."""
    return cloud_points


@pytest.fixture(scope="session")
def decode_replay():
    """``decode_replay(html) -> (tracks, objects)``."""
    def decode(html):
        commands = static_html_commands(html)
        return animation_tracks(commands), replay_objects(commands)
    return decode


@functools.cache
def grid_and_disk(num_quads, spacing=1.0):
    """A library of two formations of ``num_quads``: a square grid and a sunflower disk."""
    k = np.arange(num_quads) + 0.5
    radius = 1.1 * spacing * np.sqrt(k / np.pi)
    theta = k * np.pi * (3.0 - np.sqrt(5.0))
    disk = np.column_stack([radius * np.cos(theta), radius * np.sin(theta), np.zeros(num_quads)])
    return FormationLibrary([grid(num_quads, spacing, name="Grid"), from_points("Disk", disk, 0.6 * spacing)],
                            transformation_duration=2.0)


@pytest.fixture(scope="session")
def library_of():
    return grid_and_disk


def flight(library, duration, period, morph=(1.0, 2.0), speed=1.0, yaw_rate=0.2):
    """Frames of a synthetic flight: the VRB flies along +x while it yaws, the formation goes
    from the library's first formation to its second during ``morph`` (s); yields ``(t,
    positions (N, 3), euler (N, 3), vrb jet (2, 5, 3), formation index, relative (N, 3))``."""
    a, b = library[0].positions, library[1].positions
    for k in range(int(round(duration / period)) + 1):
        t = k * period
        s = float(np.clip((t - morph[0]) / (morph[1] - morph[0]), 0.0, 1.0))
        relative = (1.0 - s) * a + s * b
        yaw = yaw_rate * t
        R = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
        jet = np.zeros((2, 5, 3))
        jet[0, 0], jet[0, 1] = [speed * t, 0.0, 2.0], [speed, 0.0, 0.0]
        jet[1, 0, 2], jet[1, 1, 2] = yaw, yaw_rate
        euler = np.zeros((len(a), 3))
        euler[:, 2] = yaw
        yield t, jet[0, 0] + relative @ R.T, euler, jet, (0 if t < morph[0] else 1), relative


@pytest.fixture(scope="session")
def synthetic_flight():
    return flight
