"""Checkpoint files: atomic JSON files, and journals of JSON lines written every step."""

import collections
import json
import os
import tempfile


def write_json(path, data, fsync: bool = True, indent=None) -> None:
    """
    Write ``data`` to ``path`` as JSON through a temporary file in the same folder and a rename.

    ``fsync`` also survives a machine crash; without it a killed process still leaves a whole file.
    """
    write_text(path, json.dumps(data, indent=indent), fsync)


class Journal:
    """
    A checkpoint written every step: an append-only file of JSON lines, the last whole line wins.

    One ``write`` per step (no temporary file, no rename); a process killed mid-line leaves the
    lines before it whole. Every ``rotate`` lines the file is rewritten (atomically) with only the
    latest ``keep`` lines, so it stays small.
    """

    def __init__(self, path, rotate: int = 1000, keep: int = 1):
        self.path = os.fspath(path)
        self.rotate = max(rotate, keep)
        self._last = collections.deque(maxlen=keep)
        self._file = None
        self._lines = 0

    def append(self, data) -> None:
        """Add one state."""
        line = json.dumps(data) + '\n'
        self._last.append(line)
        if self._file is None or self._lines >= self.rotate:
            self.close()
            write_text(self.path, ''.join(self._last))
            self._file = open(self.path, 'a')
            self._lines = len(self._last)
            return
        self._file.write(line)
        self._file.flush()
        self._lines += 1

    def close(self) -> None:
        """Close the file (what is written stays)."""
        if self._file is not None:
            self._file.close()
            self._file = None


def read_journal(path, last: int = 1) -> list:
    """Return the last ``last`` whole states of a journal, oldest first; ``ValueError`` if none."""
    try:
        with open(path) as f:
            lines = f.read().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f'{path}: cannot be read: {e}') from None
    states = []
    for line in reversed(lines):
        try:
            states.append(json.loads(line))
        except json.JSONDecodeError:
            continue  # a line cut short by a kill
        if len(states) == last:
            break
    if not states:
        raise ValueError(f'{path}: no whole state in it')
    return states[::-1]


def write_text(path, text: str, fsync: bool = False) -> None:
    """Write ``text`` to ``path`` atomically: a temporary file beside it, then a rename."""
    folder = os.path.dirname(os.fspath(path)) or '.'
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix='.tmp-', dir=folder)
    try:
        with os.fdopen(fd, 'w') as f:
            f.write(text)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
