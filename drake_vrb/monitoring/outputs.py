"""The output folder of a run: checked before the run, written atomically and in order of value
after it.

* :func:`check_output_dir` (also the command line's ``--out`` check) refuses an empty name, a
  path that exists and is not a folder (a file, ``/dev/null``) and a place where no folder can
  be made or written (``/proc/x``, a read-only file system), before anything runs.
* :class:`RunOutputs` makes the folder and removes the outputs of an earlier run there (a stale
  ``summary.json`` must not read as this run's), and the partial files a killed run left.
* :meth:`RunOutputs.write` writes each output to a temporary name in the same folder, flushes
  it to disk and renames it into place, so a file either is complete or is not there. A write
  error (disk full, quota, I/O error) is recorded and logged, never raised: the caller goes on
  with the next output, so what could be written is kept, and reports
  :attr:`RunOutputs.errors`. Write the small, valuable outputs first (the summary, then the log,
  then plots and the replay).
"""

import json
import logging
import os
import pathlib
import tempfile

logger = logging.getLogger("drake_vrb")

_PARTIAL = ".partial-"


class OutputDirError(ValueError):
    """The output folder cannot be used; the message names it and says why."""


def _nearest_existing(path):
    path = pathlib.Path(os.path.abspath(path))
    while not os.path.lexists(path):
        path = path.parent
    return path


def check_output_dir(path):
    """``pathlib.Path(path)`` if a run can write its outputs there, else OutputDirError: the
    path is empty, exists and is not a folder, or its nearest existing folder cannot be written
    (probed by creating and removing a temporary file; nothing else is created)."""
    if path is None or str(path).strip() == "":
        raise OutputDirError("the output folder name is empty")
    path = pathlib.Path(path)
    if os.path.lexists(path) and not path.is_dir():
        raise OutputDirError(f"{path}: exists and is not a folder")
    existing = _nearest_existing(path)
    if not existing.is_dir():
        raise OutputDirError(f"{path}: {existing} is not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".drake-vrb-probe-", dir=existing)
        os.close(fd)
        os.unlink(probe)
    except OSError as error:
        raise OutputDirError(f"{path}: cannot write in {existing}: {error.strerror or error}") from None
    return path


class RunOutputs:
    """The output folder of one run (module docstring).

    Args:
        out_dir: the folder (created, with its parents).
        names: the file names this run writes; those left by an earlier run are removed now.
    """

    def __init__(self, out_dir, names=()):
        self.out_dir = check_output_dir(out_dir)
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            for name in names:
                (self.out_dir / name).unlink(missing_ok=True)
            for partial in self.out_dir.glob(f".*{_PARTIAL}*"):
                partial.unlink(missing_ok=True)
        except OSError as error:
            raise OutputDirError(f"{self.out_dir}: cannot prepare the output folder: "
                                 f"{error.strerror or error}") from None
        self.written = []
        self.errors = {}

    def path(self, name):
        return self.out_dir / name

    def write(self, name, write_to):
        """Write output ``name``: ``write_to(temporary_path)`` writes the file (its suffix is
        kept, e.g. for matplotlib's format), which is then synced and renamed into place.
        Returns the final path, or None after an OSError (recorded in :attr:`errors`, the
        partial file removed)."""
        final = self.out_dir / name
        temporary = final.with_name(f".{final.stem}{_PARTIAL}{os.getpid()}{final.suffix}")
        try:
            write_to(temporary)
            with open(temporary, "rb") as f:
                os.fsync(f.fileno())
            os.replace(temporary, final)
        except OSError as error:
            try:
                temporary.unlink(missing_ok=True)
            except OSError:
                pass
            message = f"{error.strerror or error}" + (f" ({error.filename})" if error.filename else "")
            self.errors[name] = message
            logger.error("could not write %s: %s", final, message)
            return None
        except BaseException:
            temporary.unlink(missing_ok=True)
            raise
        if name not in self.written:
            self.written.append(name)
        return final

    def write_text(self, name, text):
        return self.write(name, lambda path: pathlib.Path(path).write_text(text, encoding="utf-8"))

    def write_json(self, name, data):
        """Strict JSON (no NaN or Infinity; convert them first, e.g. ``log.json_safe``)."""
        return self.write_text(name, json.dumps(data, indent=2, allow_nan=False) + "\n")
