"""Checkpoint files: the journal keeps whole states, survives a torn line, and stays small."""

import json
import os

import numpy as np
import pytest
from rmlgs_ros.core.files import (check_writable, Journal, previous, read_data, read_journal,
                                  write_arrays, write_json)
from rmlgs_ros.core.roles import POPULATION_FIELDS
from rmlgs_ros.report.writer import new_folder, ReportWriteError, RunReport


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


def test_write_json_gives_the_mode_open_would(tmp_path):
    """An atomic write is readable like any other file: 0666 less the umask (mkstemp: 0600)."""
    mask = os.umask(0o027)
    try:
        write_json(tmp_path / 'a.json', {'x': 1})
    finally:
        os.umask(mask)
    assert (tmp_path / 'a.json').stat().st_mode & 0o777 == 0o640
    write_json(tmp_path / 'b.json', {'x': 1})
    assert (tmp_path / 'b.json').stat().st_mode & 0o777 == 0o666 & ~mask


def test_a_truncated_journal_falls_back_to_its_previous_version(tmp_path):
    """Cut to nothing (or to half a line) after a rotation: the previous file's last state."""
    path = tmp_path / 'j.jsonl'
    journal = Journal(path, rotate=5, keep=2)
    for i in range(8):  # rotated at 0 and 5: the previous file ends with state 4
        journal.append({'i': i})
    journal.close()
    assert read_journal(path, 2) == [{'i': 6}, {'i': 7}]
    path.write_text('{"i": 7')  # a torn rewrite: no whole line left
    assert read_journal(path) == [{'i': 4}]
    path.write_text('')
    assert read_journal(path, 2) == [{'i': 3}, {'i': 4}]
    path.unlink()  # a crash between the rename of the previous file and the new one
    assert read_journal(path) == [{'i': 4}]


def test_a_torn_line_in_the_middle_is_skipped(tmp_path):
    """Garbage between whole lines (a torn write, then more appends) is not a state."""
    path = tmp_path / 'j.jsonl'
    path.write_bytes(b'{"i": 1}\n{"i": 2, "ha\xff\n[1, 2]\n{"i": 3}\n{"i": 4')
    assert read_journal(path, 5) == [{'i': 1}, {'i': 3}]


def test_a_line_nested_too_deeply_is_skipped(tmp_path):
    """A line of '[' * 200000 is garbage like any other, not a RecursionError."""
    path = tmp_path / 'j.jsonl'
    path.write_text('{"i": 1}\n' + '[' * 200000 + '\n')
    assert read_journal(path) == [{'i': 1}]


def test_an_archive_keeps_its_data_and_arrays_and_the_previous_file(tmp_path):
    """write_arrays: read_data gives the JSON data and the arrays back exactly, as the JSON's."""
    path = tmp_path / 'a.npz'
    arrays = {'u': np.array([2 ** 64 - 1, 0], np.uint64), 'f': np.array([0.1, -2.5e300])}
    write_arrays(path, {'x': [1, None]}, arrays, keep_previous=True)
    write_arrays(path, {'x': 2}, {'u': arrays['u'][:1]}, keep_previous=True)
    data, got = read_data(path)
    assert data == {'x': 2} and list(got) == ['u'] and got['u'].tolist() == [2 ** 64 - 1]
    data, got = read_data(previous(path))
    assert data == {'x': [1, None]} and set(got) == set(arrays)
    assert all(got[k].dtype == arrays[k].dtype and (got[k] == arrays[k]).all() for k in arrays)
    write_json(path, {'y': 3})
    assert read_data(path) == ({'y': 3}, None)
    assert sorted(p.name for p in tmp_path.iterdir()) == ['a.npz', 'a.npz.prev']


@pytest.mark.parametrize('content', [b'[' * 200000, b'{"cut', b'PK\x03\x04garbage', b''])
def test_read_data_says_what_is_wrong_in_one_line(tmp_path, content):
    """Torn, garbled or nested too deeply: one ValueError line; a missing file: OSError."""
    path = tmp_path / 'a.json'
    path.write_bytes(content)
    with pytest.raises(ValueError) as error:
        read_data(path)
    assert str(error.value) and '\n' not in str(error.value)
    with pytest.raises(OSError):
        read_data(tmp_path / 'missing')


def test_a_journal_goes_on_with_its_history(tmp_path):
    """A journal restarted with the states it read keeps them in its first rewrite."""
    path = tmp_path / 'j.jsonl'
    journal = Journal(path, keep=3, history=[{'i': 1}, {'i': 2}])
    journal.append({'i': 3})
    journal.close()
    assert read_journal(path, 3) == [{'i': 1}, {'i': 2}, {'i': 3}]


def test_write_json_keeps_the_previous_file(tmp_path):
    """keep_previous: the replaced file stays whole beside the new one, as previous(path)."""
    path = tmp_path / 'a.json'
    write_json(path, {'x': 1}, keep_previous=True)
    assert not os.path.exists(previous(path))
    write_json(path, {'x': 2}, keep_previous=True)
    write_json(path, {'x': 3}, keep_previous=True)
    assert json.loads(path.read_text()) == {'x': 3}
    assert json.loads(open(previous(path)).read()) == {'x': 2}
    assert sorted(p.name for p in tmp_path.iterdir()) == ['a.json', 'a.json.prev']


def test_check_writable(tmp_path):
    """A new file in a new folder can be written; under a file, or a folder itself, cannot."""
    check_writable(tmp_path / 'new' / 'a.json')
    assert not (tmp_path / 'new').exists()
    (tmp_path / 'f').write_text('')
    with pytest.raises(ValueError, match='not a directory'):
        check_writable(tmp_path / 'f' / 'a.json')
    with pytest.raises(ValueError, match='is a directory'):
        check_writable(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ['f']


def test_a_report_folder_is_never_shared(tmp_path):
    """Two runs with the same folder name get two folders, each created by the run itself."""
    base = str(tmp_path / 'reports' / '20260101-000000_env4_seed1')
    first, second = new_folder(base), new_folder(base)
    assert first == base and second == base + '_2'
    assert sorted(os.listdir(tmp_path / 'reports')) == [os.path.basename(first),
                                                        os.path.basename(second)]


def test_a_table_made_at_its_first_row_that_cannot_be_written_is_a_report_error(tmp_path):
    """population.csv cannot be made (a full disk): a ReportWriteError naming it, as any row."""
    report = RunReport(str(tmp_path / 'run'), {})
    report.folder = str(tmp_path / 'gone')  # its folder went away
    with pytest.raises(ReportWriteError, match='population.csv'):
        report.population(dict.fromkeys(POPULATION_FIELDS, 0))
