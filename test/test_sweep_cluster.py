"""The sweep on a Dask cluster (``sweep --scheduler``) runs the jobs of the local pool, alike."""

import csv
import json
import os
import sys

from helpers import timeout
import pytest
from rmlgs_ros import sweep

ARGS = ['--env-types', '1', '3', '--seeds', '2', '--steps', '300', '--architecture', 'hierarchy',
        'flat', '--credit', 'immediate', 'bucket_brigade', '--no-figures']
RUNS = 12  # (hierarchy x 2 credits + flat) x 2 env types x 2 seeds
TIMING = {'seconds', 'us_per_step', 'steps_per_second'}


@pytest.fixture(scope='module')
def scheduler():
    """Yield the address of a local cluster of two worker processes, one thread each."""
    distributed = pytest.importorskip(
        'dask.distributed', reason='dask is not installed: pip install "dask[distributed]"')
    import dask
    with dask.config.set({'distributed.comm.timeouts.connect': f'{timeout(60)}s'}):
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      host='127.0.0.1', dashboard_address=None) as cluster:
            yield cluster.scheduler_address


def untimed_table(path):
    """Return sweep.csv's lines with the timing cells blanked."""
    with open(path, newline='') as f:
        rows = list(csv.reader(f))
    timing = [i for i, name in enumerate(rows[0]) if name in TIMING]
    return [[('' if i in timing else v) for i, v in enumerate(row)] for row in rows]


def files_of(folder):
    """Return the paths of every file and folder under ``folder``, relative to it."""
    return sorted(os.path.relpath(os.path.join(root, name), folder)
                  for root, dirs, files in os.walk(folder) for name in dirs + files)


def test_cluster_runs_equal_the_local_runs(scheduler, tmp_path, capsys):
    """Same sweep.csv, report folders and files, byte for byte, but the timings; a progress bar."""
    out, local = tmp_path / 'out', tmp_path / 'local'
    assert sweep.main([*ARGS, '--workers', '1', '--no-progress', '--out', str(out)]) == 0
    os.rename(out, local)  # the same --out for both: sweep.csv names the same report folders
    capsys.readouterr()
    assert sweep.main([*ARGS, '--scheduler', scheduler, '--out', str(out)]) == 0
    printed = capsys.readouterr()
    assert f'the Dask scheduler {scheduler}' in printed.out
    assert f'{RUNS}/{RUNS}' in printed.err  # the progress bar's last state
    cluster_table, local_table = untimed_table(out / 'sweep.csv'), untimed_table(
        local / 'sweep.csv')
    assert len(cluster_table) == RUNS + 1
    assert cluster_table == local_table
    assert files_of(out) == files_of(local)
    runs = [row[-1] for row in cluster_table[1:]]
    assert sorted(os.path.join(str(out), r) for r in os.listdir(out) if r != 'sweep.csv') \
        == sorted(runs)
    for run in runs:
        name = os.path.basename(run)
        for path in files_of(out / name):
            a, b = out / name / path, local / name / path
            if a.is_dir():
                continue
            if path == 'summary.json':
                one, other = (json.loads(p.read_text()) for p in (a, b))
                assert {k: v for k, v in one.items() if k not in TIMING} == \
                    {k: v for k, v in other.items() if k not in TIMING}
            else:
                assert a.read_bytes() == b.read_bytes(), f'{name}/{path}'
        assert (out / name / 'steps.csv').read_text().count('\n') == 301


def test_without_dask_the_error_says_how_to_install_it(tmp_path, monkeypatch, capsys):
    """Without dask, --scheduler ends with exit status 2 and the line that installs it."""
    monkeypatch.setitem(sys.modules, 'dask.distributed', None)  # its import fails
    code = sweep.main([*ARGS, '--scheduler', 'tcp://127.0.0.1:1', '--out', str(tmp_path)])
    assert code == 2
    assert 'pip install "dask[distributed]"' in capsys.readouterr().err
    assert not os.listdir(tmp_path)
