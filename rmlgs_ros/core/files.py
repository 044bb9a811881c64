"""
Checkpoint files: atomic JSON files, binary ones (JSON and arrays), and journals of JSON lines.

Each keeps the previous whole file beside it (``<path>.prev``): a file torn anyway falls back to
it, never to nothing.
"""

import collections
import io
import json
import os
import shutil
import tempfile
import zipfile

import numpy as np

_ZIP = b'PK\x03\x04'  # how an .npz archive starts (a JSON file starts with a JSON value)


def previous(path) -> str:
    """Return the name of the previous whole version of a checkpoint file."""
    return os.fspath(path) + '.prev'


def has_checkpoint(path) -> bool:
    """Whether a checkpoint (or its previous version) exists at ``path``."""
    return os.path.exists(path) or os.path.exists(previous(path))


def write_json(path, data, fsync: bool = True, indent=None, keep_previous: bool = False) -> None:
    """Write ``data`` to ``path`` as JSON, atomically (``write_text``)."""
    write_text(path, json.dumps(data, indent=indent), fsync, keep_previous)


def write_arrays(path, data, arrays: dict, fsync: bool = True, keep_previous: bool = False):
    """Write JSON-able ``data`` and numpy ``arrays`` as one uncompressed ``.npz``, atomically."""
    buffer = io.BytesIO()
    np.savez(buffer, json=np.frombuffer(json.dumps(data).encode(), np.uint8), **arrays)
    write_text(path, buffer.getvalue(), fsync, keep_previous)


def read_data(path) -> tuple:
    """
    Return ``(data, arrays)`` of a file ``write_json`` (arrays None) or ``write_arrays`` wrote.

    ``OSError`` if it cannot be opened; ``ValueError`` in one line if it is torn or corrupt.
    """
    with open(path, 'rb') as f:
        raw = f.read()
    try:
        if not raw.startswith(_ZIP):
            return json.loads(raw), None
        with np.load(io.BytesIO(raw), allow_pickle=False) as archive:
            arrays = {name: archive[name] for name in archive.files}
        if 'json' not in arrays:
            raise ValueError('an .npz archive without its json member')
        return json.loads(arrays.pop('json').tobytes()), arrays
    except RecursionError:
        raise ValueError('JSON nested too deeply to read') from None
    # What a damaged archive raises: its directory, an entry's flags or sizes, or its data.
    except (ValueError, EOFError, MemoryError, NotImplementedError, RuntimeError,
            zipfile.BadZipFile) as e:
        raise ValueError(str(e) or type(e).__name__) from None


def check_writable(path) -> None:
    """Raise ``ValueError`` saying why, if a file cannot be written (atomically) at ``path``."""
    path = os.path.abspath(os.fspath(path))
    if os.path.isdir(path):
        raise ValueError(f'{path} is a directory')
    folder = os.path.dirname(path)
    while not os.path.exists(folder):  # write_text makes the missing folders
        folder = os.path.dirname(folder)
    if not os.path.isdir(folder):
        raise ValueError(f'{path} cannot be written: {folder} is not a directory')
    try:  # os.access says yes to root even on a read-only mount: try it
        fd, tmp = tempfile.mkstemp(prefix='.tmp-', dir=folder)
        os.close(fd)
        os.unlink(tmp)
    except OSError as e:
        raise ValueError(f'{path} cannot be written: {e.strerror or e}') from None


class Journal:
    """
    A checkpoint written every step: an append-only file of JSON lines, the last whole line wins.

    Every ``rotate`` lines (and at the first) the file is rewritten atomically with only the latest
    ``keep`` lines (``history``: the states it goes on from); the file it replaces is kept.
    """

    def __init__(self, path, rotate: int = 1000, keep: int = 1, history=()):
        self.path = os.fspath(path)
        self.rotate = max(rotate, keep)
        self._last = collections.deque((json.dumps(d) + '\n' for d in history), maxlen=keep)
        self._file = None
        self._lines = 0

    def append(self, data) -> None:
        """Add one state."""
        line = json.dumps(data) + '\n'
        self._last.append(line)
        if self._file is None or self._lines >= self.rotate:
            self.close()
            write_text(self.path, ''.join(self._last), keep_previous=True)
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


def _whole_states(path, last: int) -> list:
    """Return up to ``last`` whole states from the end of one file, newest first."""
    try:
        with open(path, 'rb') as f:
            lines = f.read().splitlines()
    except OSError:
        return []
    states = []
    for line in reversed(lines):
        try:
            state = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError, RecursionError):
            continue  # a line cut short by a kill, or garbage from a torn write
        if isinstance(state, dict):
            states.append(state)
            if len(states) == last:
                break
    return states


def read_journal(path, last: int = 1) -> list:
    """Return the last ``last`` whole states of a journal (or its previous file), oldest first."""
    for candidate in (path, previous(path)):
        states = _whole_states(candidate, last)
        if states:
            return states[::-1]
    raise ValueError(f'{path}: no whole state in it or in {previous(path)}')


def write_text(path, text, fsync: bool = False, keep_previous: bool = False) -> None:
    """Write ``text`` (str or bytes) atomically; ``keep_previous``: keep the old file too."""
    path = os.fspath(path)
    folder = os.path.dirname(path) or '.'
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix='.tmp-', dir=folder)
    mask = os.umask(0o022)  # mkstemp makes it 0600: give it the mode open() would
    os.umask(mask)
    try:
        os.fchmod(fd, 0o666 & ~mask)
        with os.fdopen(fd, 'wb') as f:
            f.write(text.encode() if isinstance(text, str) else text)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        if keep_previous and os.path.exists(path):
            _link(path, previous(path), folder)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def _link(path: str, target: str, folder: str) -> None:
    """Make ``target`` the file now at ``path`` (atomically): a hard link, or else a copy."""
    fd, tmp = tempfile.mkstemp(prefix='.tmp-', dir=folder)
    os.close(fd)
    try:
        os.unlink(tmp)
        try:
            os.link(path, tmp)
        except OSError:  # no hard links on this file system
            shutil.copyfile(path, tmp)
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
