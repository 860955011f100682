"""Reading the project's input files with bounded cost: size-limited, regular files only, UTF-8,
YAML with bounded alias expansion and no duplicate keys.

Scenario files, formation libraries and point files come from users (and from whoever sent
them one), so reading one must fail fast with a clear message instead of hanging on a FIFO,
reading ``/dev/zero`` forever, decoding a binary file or expanding a 400-byte "billion laughs"
alias bomb into gigabytes. :func:`load_yaml` parses like Drake's ``pydrake.common.yaml.yaml_load``
(PyYAML's safe loader, root-level keys starting with ``_`` dropped so that anchors can live
there) with these differences:

* numbers in YAML 1.2 form without a decimal point, such as ``1e6`` or ``2.5E-3``, are floats
  (PyYAML's YAML 1.1 rules read them as strings; Drake's typed loader converts them);
* a key given twice in one mapping is an error naming the key and its line (PyYAML silently
  keeps the last);
* aliases may expand the document by at most :data:`MAX_ALIAS_EXPANSION` nodes, recursive
  aliases and nesting deeper than Python's recursion limit are errors.
"""

import os
import re
import stat

import yaml

MAX_YAML_BYTES = 4 * 2 ** 20  # PyYAML parses about 1 MB/s; larger point sets go in a CSV points_file
MAX_TEXT_BYTES = 64 * 2 ** 20  # CSV point files
MAX_ALIAS_EXPANSION = 1_000_000  # nodes that aliases may add to a document

_Base = yaml.CSafeLoader if getattr(yaml, "__with_libyaml__", False) else yaml.SafeLoader
_MERGE_TAG = "tag:yaml.org,2002:merge"


class InputFileError(ValueError):
    """An input file cannot be read or parsed; the message names the file and the problem."""


def read_text(path, max_bytes=MAX_TEXT_BYTES, what="file"):
    """The text of the regular file ``path`` (UTF-8, at most ``max_bytes`` bytes); raises
    InputFileError naming ``path`` for a missing file, a directory, a device or FIFO, a larger
    file or bytes that are not UTF-8 text."""
    name = os.fspath(path)
    try:
        info = os.stat(name)
    except FileNotFoundError:
        raise InputFileError(f"{name}: no such {what}") from None
    except OSError as error:
        raise InputFileError(f"{name}: cannot read: {error.strerror or error}") from None
    if stat.S_ISDIR(info.st_mode):
        raise InputFileError(f"{name}: is a directory, expected a {what}")
    if not stat.S_ISREG(info.st_mode):
        raise InputFileError(f"{name}: is not a regular file (a device, FIFO or socket), expected a {what}")
    if info.st_size > max_bytes:
        raise InputFileError(f"{name}: {info.st_size} bytes, larger than the limit of {_size(max_bytes)} "
                             f"for a {what}")
    try:
        with open(name, "rb") as f:
            raw = f.read(max_bytes + 1)  # the file may grow after stat
    except OSError as error:
        raise InputFileError(f"{name}: cannot read: {error.strerror or error}") from None
    if len(raw) > max_bytes:
        raise InputFileError(f"{name}: larger than the limit of {_size(max_bytes)} for a {what}")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as error:
        raise InputFileError(f"{name}: not a UTF-8 text file (byte 0x{raw[error.start]:02x} at offset "
                             f"{error.start}); expected a {what}") from None


def _size(num_bytes):
    return f"{num_bytes / 2 ** 20:g} MiB"


class _Loader(_Base):
    """PyYAML's safe loader with YAML 1.2 floats and duplicate keys refused."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for key_node, _ in node.value:
                if key_node.tag == _MERGE_TAG:
                    continue
                key = self.construct_object(key_node, deep=True)
                line = key_node.start_mark.line + 1
                try:
                    if key in seen:
                        raise InputFileError(f"line {line}: duplicate key {key!r} (first given on "
                                             f"line {seen[key]})")
                    seen[key] = line
                except TypeError:  # an unhashable key: the base class reports it
                    continue
        return super().construct_mapping(node, deep=deep)


# Floats written without a decimal point (1e6, -2E+3, .5e-2): YAML 1.2, and what Drake's typed
# loader accepts.
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def _check_expansion(root, limit):
    """Count the nodes of the document with every alias expanded (iteratively, memoized per
    node), so that a few bytes of nested aliases cannot unfold into billions of nodes."""
    distinct, expanded, state = 0, {}, {}
    stack = [(root, False)]
    while stack:
        node, children_done = stack.pop()
        key = id(node)
        if children_done:
            children = _children(node)
            expanded[key] = 1 + sum(expanded[id(child)] for child in children)
            state[key] = "done"
            if expanded[key] - distinct > limit:
                raise InputFileError(
                    f"line {node.start_mark.line + 1}: aliases expand the document beyond "
                    f"{limit} extra nodes (a YAML alias bomb?)")
            continue
        if state.get(key) == "done":
            continue
        if state.get(key) == "open":
            raise InputFileError(f"line {node.start_mark.line + 1}: a recursive alias (a node that contains itself)")
        state[key] = "open"
        distinct += 1
        stack.append((node, True))
        for child in _children(node):
            if state.get(id(child)) == "open":
                raise InputFileError(f"line {child.start_mark.line + 1}: a recursive alias "
                                     f"(a node that contains itself)")
            if state.get(id(child)) != "done":
                stack.append((child, False))


def _children(node):
    if isinstance(node, yaml.SequenceNode):
        return node.value
    if isinstance(node, yaml.MappingNode):
        return [part for pair in node.value for part in pair]
    return ()


def load_yaml(path=None, *, data=None, source=None, max_bytes=MAX_YAML_BYTES, what="YAML file",
              private=False):
    """Parse the YAML file ``path`` (or the string ``data``, named ``source`` in messages) with
    bounded cost (module docstring); returns plain data (dict, list, str, float, ...). Root-level
    keys starting with ``_`` are dropped unless ``private``. Raises InputFileError naming the
    file."""
    if (path is None) == (data is None):
        raise ValueError("load_yaml: give exactly one of path and data")
    where = os.fspath(path) if path is not None else (source or "<string>")
    if data is None:
        data = read_text(path, max_bytes, what)
    elif len(data.encode("utf-8", "surrogatepass")) > max_bytes:
        raise InputFileError(f"{where}: larger than the limit of {_size(max_bytes)} for a {what}")
    loader = _Loader(data)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_expansion(node, MAX_ALIAS_EXPANSION)
        result = loader.construct_document(node)
    except InputFileError as error:
        raise InputFileError(f"{where}: {error}") from None
    except yaml.YAMLError as error:
        raise InputFileError(f"{where}: not valid YAML: {' '.join(str(error).split())}") from None
    except RecursionError:
        raise InputFileError(f"{where}: YAML nested too deeply") from None
    finally:
        loader.dispose()
    if isinstance(result, dict) and not private:
        result = {key: value for key, value in result.items() if not (isinstance(key, str) and key.startswith("_"))}
    return result
