"""drake-vrb: fly a quadrotor swarm as one Virtual Rigid Body, built on Drake's systems framework.

The paper: Zhou, Wang, Schwager, "Agile Coordination and Assistive Collision Avoidance for
Quadrotor Swarms Using Virtual Structures".
"""

from drake_vrb.params import QuadrotorParams

_LAZY = {
    "SwarmQuadrotorPlant": "drake_vrb.plant",
    "FlatnessController": "drake_vrb.controller",
    "ControllerGains": "drake_vrb.control",
    "build_swarm_diagram": "drake_vrb.diagram",
}


def __getattr__(name):
    # pydrake-heavy names load on first use so that `import drake_vrb` stays fast.
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'drake_vrb' has no attribute {name!r}")


__all__ = ["QuadrotorParams", *_LAZY]
