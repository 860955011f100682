"""Faults as a scenario names them: ``faults`` (what fails, when) and ``fault_detection`` (how a
failure is seen and how far a failed quad is kept out).

=============  ==============================================================================
``kind``       what the quad does from ``time`` on
=============  ==============================================================================
motor_loss     the ``rotors`` listed stop; ``termination_delay`` s later its failure detector
               cuts every motor (a flight termination, as PX4's FD_FAIL_R / FD_FAIL_P does on
               an attitude failure) and it falls
frozen         it holds where its reference was (a vehicle whose link froze: position hold)
unresponsive   it flies on at its last reference velocity for ``duration`` s, then holds (a
               stale setpoint, as ArduPilot's GUID_TIMEOUT ends one)
drifting       it drifts at ``drift_speed`` m/s along ``drift_direction`` (a failed estimator)
=============  ==============================================================================
"""

import dataclasses
import math

import numpy as np

KINDS = ("motor_loss", "frozen", "unresponsive", "drifting")
GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))   # rad: distinct drift headings for quads 0, 1, 2, ...


@dataclasses.dataclass
class Fault:
    """One quad's failure (module docstring): ``quad`` (its index), ``time`` (s), ``kind`` and
    that kind's settings."""

    quad: int = -1
    time: float = 0.0
    kind: str = ""
    rotors: list[int] = dataclasses.field(default_factory=lambda: [0])
    termination_delay: float = 0.5
    duration: float = 3.0
    drift_speed: float = 0.3
    drift_direction: list[float] = dataclasses.field(default_factory=list)

    def direction(self):
        """The unit drift direction (world): as given, else a horizontal heading of its own."""
        if self.drift_direction:
            d = np.asarray(self.drift_direction, float)
            return d / np.linalg.norm(d)
        angle = GOLDEN_ANGLE * self.quad
        return np.array([math.cos(angle), math.sin(angle), 0.0])


MIN_ERROR = 0.5  # m, the default fault_detection.error where the tracking tube is narrower


@dataclasses.dataclass
class FaultDetection:
    """How a failure is seen and kept out (``fault_detection``).

    Attributes:
        error: m; a quad farther than this from its commanded reference ...
        velocity_error: m/s ... or off its reference's velocity by more than this ...
        time: s ... for this long (or whose link is lost) has failed: from then on it is not
            part of the swarm but an obstacle of it (a falling or frozen quad is off its
            velocity within a tick or two, long before it is off its position).
        acceleration_error: m/s^2, how far a failed quad's acceleration may depart from the one
            measured when its keep-out is placed (its reach over the safety layer's horizon).
        keep_outs: rows held for failed quads at once (0: one per scheduled fault, at least 2).
    """

    error: float = 0.0   # 0: the larger of MIN_ERROR and the tracking tube's (scenario resolution)
    velocity_error: float = 0.6
    time: float = 0.1
    acceleration_error: float = 2.0
    keep_outs: int = 0

    def rows(self, faults):
        return self.keep_outs or max(2, len(faults))


def check_faults(faults, detection, num_quads, duration):
    """ValueError naming ``faults[k].key`` (or ``fault_detection.key``) and what was expected."""
    seen = set()
    for k, fault in enumerate(faults):
        where = f"faults[{k}]"
        if fault.kind not in KINDS:
            raise ValueError(f"{where}.kind: expected one of {list(KINDS)}, got {fault.kind!r}")
        if not 0 <= fault.quad < num_quads:
            raise ValueError(f"{where}.quad: expected a quad of the swarm (0..{num_quads - 1}), got {fault.quad}")
        if fault.quad in seen:
            raise ValueError(f"{where}.quad: quad {fault.quad} already fails in an earlier entry")
        seen.add(fault.quad)
        if not 0.0 <= fault.time <= duration:
            raise ValueError(f"{where}.time: expected a time within the run (0..{duration:g} s), got {fault.time}")
        if fault.kind == "motor_loss" and (not fault.rotors or not set(fault.rotors) <= {0, 1, 2, 3}):
            raise ValueError(f"{where}.rotors: expected rotor indices 0..3, got {fault.rotors}")
        if fault.termination_delay < 0 or fault.duration < 0 or fault.drift_speed < 0:
            raise ValueError(f"{where}: termination_delay, duration and drift_speed must be >= 0")
        if fault.drift_direction and (len(fault.drift_direction) != 3 or np.linalg.norm(fault.drift_direction) == 0):
            raise ValueError(f"{where}.drift_direction: expected a nonzero [x, y, z], got {fault.drift_direction}")
    if not detection.error >= 0:
        raise ValueError(f"fault_detection.error: expected a number >= 0 (0: automatic), got {detection.error}")
    for name in ("velocity_error", "time", "acceleration_error"):
        if not getattr(detection, name) > 0:
            raise ValueError(f"fault_detection.{name}: expected a positive number, got {getattr(detection, name)}")
    if detection.keep_outs < 0:
        raise ValueError(f"fault_detection.keep_outs: expected >= 0, got {detection.keep_outs}")
