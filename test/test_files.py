"""Checkpoint files: the journal keeps whole states, survives a torn line, and stays small."""

import pytest
from rmlgs_ros.core.files import Journal, read_journal, write_json


def test_journal_returns_the_last_whole_states(tmp_path):
    """The last lines come back oldest first; a line cut short by a kill is skipped."""
    path = tmp_path / 'j.jsonl'
    journal = Journal(path)
    for i in range(5):
        journal.append({'i': i})
    journal.close()
    with open(path, 'a') as f:
        f.write('{"i": 5, "half')  # killed mid-line
    assert read_journal(path) == [{'i': 4}]
    assert read_journal(path, 3) == [{'i': 2}, {'i': 3}, {'i': 4}]


def test_journal_rotation_keeps_the_last_lines(tmp_path):
    """Rotation rewrites the file with only the last ``keep`` states."""
    path = tmp_path / 'j.jsonl'
    journal = Journal(path, rotate=10, keep=3)
    for i in range(25):
        journal.append({'i': i})
    journal.close()
    lines = path.read_text().splitlines()
    assert len(lines) < 10
    assert read_journal(path, 3) == [{'i': 22}, {'i': 23}, {'i': 24}]


def test_bad_journal_is_a_value_error(tmp_path):
    """A missing file or one with no whole state raises ValueError."""
    with pytest.raises(ValueError):
        read_journal(tmp_path / 'none')
    (tmp_path / 'bad').write_text('{"cut')
    with pytest.raises(ValueError, match='no whole state'):
        read_journal(tmp_path / 'bad')


def test_write_json_leaves_no_temporary_file(tmp_path):
    """An atomic write leaves the file and nothing else."""
    write_json(tmp_path / 'a.json', {'x': 1})
    assert [p.name for p in tmp_path.iterdir()] == ['a.json']
