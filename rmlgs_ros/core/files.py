"""Atomic JSON files: a checkpoint is either the old one or the new one, never half of each."""

import json
import os
import tempfile


def write_json(path, data, fsync: bool = True, indent=None) -> None:
    """
    Write ``data`` to ``path`` through a temporary file in the same folder and a rename.

    ``fsync`` also survives a machine crash; without it a killed process still leaves a whole file.
    """
    path = os.fspath(path)
    folder = os.path.dirname(path) or '.'
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix='.tmp-', dir=folder)
    try:
        with os.fdopen(fd, 'w') as f:
            json.dump(data, f, indent=indent)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def read_json(path):
    """Return the data in ``path``; raise ``ValueError`` if it cannot be read or parsed."""
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f'{path}: cannot be read: {e}') from None
