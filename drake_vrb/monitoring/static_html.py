"""Meshcat files and instances around the replay: a private Meshcat to record into, the
self-contained StaticHtml file, and decoding such a file (for tests and checks)."""

import base64
import logging
import pathlib
import re

from pydrake.geometry import Meshcat, MeshcatParams


def private_meshcat():
    """A Meshcat on loopback and a free port that nobody is meant to connect to (its
    "listening at" message is not logged)."""
    drake_logger = logging.getLogger("drake")
    level = drake_logger.level
    drake_logger.setLevel(logging.WARNING)
    try:
        return Meshcat(MeshcatParams(host="127.0.0.1", port=0))
    finally:
        drake_logger.setLevel(level)


def write_static_html(meshcat, html_path):
    """Write ``meshcat.StaticHtml()`` to ``html_path`` (parent directories created); returns the
    path. Drake inlines the viewer JavaScript and the scene, so the file replays offline."""
    path = pathlib.Path(html_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(meshcat.StaticHtml(), encoding="utf-8")
    return path


def static_html_commands(html):
    """The Meshcat commands embedded in a ``Meshcat.StaticHtml()`` page, decoded.

    Drake embeds each scene command as a base64 msgpack ``data:`` URL, so paths such as
    ``quads/3`` never appear in the page as plain text; this returns them as dicts (``type``,
    ``path`` -- prefixed ``/drake/`` --, ``object``, ``matrix``, ``animations``, ...), e.g. to
    check a replay in a test. Needs ``msgpack`` (a test dependency, so imported here).
    """
    import msgpack
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return [msgpack.unpackb(base64.b64decode(blob), raw=False, strict_map_key=False) for blob in blobs]


def static_html_paths(html):
    """``(object_paths, animated_paths)``: sets of Meshcat paths with an object, and with an
    animation track, in a StaticHtml page (see :func:`static_html_commands`)."""
    commands = static_html_commands(html)
    objects = {c["path"] for c in commands if c.get("type") == "set_object"}
    animated = {entry["path"] for c in commands if c.get("type") == "set_animation"
                for entry in c["animations"]}
    return objects, animated
