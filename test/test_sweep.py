"""The sweep (rmlgs_ros.sweep) and the figures over seeds (rmlgs_ros.report.figures)."""

import csv
import json
import os

import numpy as np
import pytest
from rmlgs_ros import sweep
from rmlgs_ros.core.classifier import Params, PRESETS
from rmlgs_ros.core.experiment import Experiment
from rmlgs_ros.core.reinforcement import FLAT_MEASURES, MEASURES
from rmlgs_ros.core.roles import Options
from rmlgs_ros.core.world import WorldConfig
from rmlgs_ros.report import figures

STEPS = 400


def read_table(path):
    with open(path, newline='') as f:
        return list(csv.DictReader(f))


def cell(value):
    """Return a summary value as sweep.csv writes it."""
    return '' if value is None else str(value)


@pytest.fixture(scope='module')
def swept(tmp_path_factory):
    out = tmp_path_factory.mktemp('sweep')
    code = sweep.main(['--env-types', '1', '3', '--seeds', '2', '--steps', str(STEPS),
                       '--architecture', 'hierarchy', 'flat', '--workers', '1',
                       '--no-progress', '--no-figures', '--out', str(out)])
    assert code == 0
    return out


def test_one_row_per_run(swept):
    """2 architectures x 2 env types x 2 seeds: 8 rows, 8 report folders, each named once."""
    rows = read_table(swept / 'sweep.csv')
    assert len(rows) == 8
    keys = {(r['architecture'], r['env_type'], r['seed']) for r in rows}
    assert keys == {(a, e, s) for a in ('hierarchy', 'flat') for e in '13' for s in '01'}
    assert sorted(os.path.basename(r['report']) for r in rows) == sorted(
        d for d in os.listdir(swept) if os.path.isdir(swept / d))
    assert list(rows[0]) == sweep.table_columns()


def test_rows_equal_the_run_summaries(swept):
    """Every figure of a row is the value in that run's summary.json."""
    for row in read_table(swept / 'sweep.csv'):
        with open(os.path.join(row['report'], 'summary.json')) as f:
            summary = json.load(f)
        for name in {*MEASURES, *FLAT_MEASURES}:
            p = summary['performance'].get(name)
            assert row[f'{name}_P'] == cell(p and p['cumulative'])
            assert row[f'{name}_last50'] == cell(p and p['last_block'])
            assert row[f'{name}_first_perfect'] == cell(
                summary['first_perfect_block'].get(name))
            assert row[f'{name}_mistakes'] == cell(summary['mistakes'].get(name))
            assert row[f'{name}_P@1000'] == ''  # runs shorter than 1,000 steps
        assert row['catch_rate'] == cell(summary['catch_rate'])
        assert row['episodes'] == cell(summary['episodes'])
        assert int(row['rules_total']) == sum(summary['rules'].values())
        for name, size in summary['rules'].items():
            assert row[f'rules_{name}'] == str(size)
            with open(os.path.join(row['report'], 'rules', name + '.json')) as f:
                assert len(json.load(f)['rules']) == size


def test_summaries_equal_an_independent_run(swept):
    """The run in the pool is the run of Experiment with the same seed and options."""
    for row in read_table(swept / 'sweep.csv'):
        experiment = Experiment(WorldConfig(env_type=int(row['env_type'])),
                                seed=int(row['seed']), options=Options(row['architecture']))
        expected = experiment.run(STEPS)
        with open(os.path.join(row['report'], 'summary.json')) as f:
            summary = json.load(f)
        assert summary['performance'] == expected['performance']
        assert summary['catch_rate'] == expected['catch_rate']
        mistakes = {n: p['responses'] - p['correct'] for n, p in expected['performance'].items()}
        assert summary['mistakes'] == mistakes


def test_reports_are_report_folders(swept):
    """Each run's folder is read by the figures: its steps, its population samples."""
    for row in read_table(swept / 'sweep.csv'):
        report = figures.load_report(row['report'])
        assert len(report.steps['step']) == STEPS
        population = figures.read_population(os.path.join(row['report'], 'population.csv'))
        lcs = 'flat' if row['architecture'] == 'flat' else 'lcs_c'
        assert list(population[lcs]['cycle']) == list(range(100, STEPS + 1, 100))


def test_pool_gives_the_same_runs(tmp_path):
    """Two workers run the same jobs as one (order kept; only the timings differ)."""
    jobs = sweep.make_jobs(None, [2], range(3), 300, [('hierarchy', 'holistic', 'immediate')],
                           sweep.read_params_sets(None))
    one, two = sweep.run_jobs(jobs, 1, False), sweep.run_jobs(jobs, 2, False)
    for a, b in zip(one, two):
        for key in ('performance', 'seed', 'rules', 'first_perfect_block', 'mistakes'):
            assert a[key] == b[key]


def test_variants():
    """Invalid combinations are left out; flat is run once, holistic with immediate credit."""
    assert sweep.variants(['hierarchy', 'flat'], ['holistic', 'modular'],
                          ['immediate', 'bucket_brigade']) == [
        ('hierarchy', 'holistic', 'immediate'), ('hierarchy', 'holistic', 'bucket_brigade'),
        ('hierarchy', 'modular', 'immediate'), ('flat', 'holistic', 'immediate')]
    assert sweep.variants(['flat'], ['modular'], ['immediate']) == [
        ('flat', 'holistic', 'immediate')]
    assert sweep.variants(['hierarchy'], ['modular'], ['bucket_brigade']) == []


def test_params_sets(tmp_path):
    """Common values apply to every LCS, a section named after an LCS to it alone."""
    path = tmp_path / 'sets.yaml'
    path.write_text('no_ga: {ga_period: 0}\nswitch: {lcs_c: {cover_p_hash: 0.5}, tax_bid: 0}\n')
    sets = sweep.read_params_sets(str(path))
    assert list(sets) == ['no_ga', 'switch']
    assert all(v['ga_period'] == 0 for v in sets['no_ga'].values())
    assert sets['switch']['lcs_c']['cover_p_hash'] == 0.5
    assert sets['switch']['lcs_1']['cover_p_hash'] == Params().cover_p_hash
    assert all(v['tax_bid'] == 0 for v in sets['switch'].values())
    jobs = sweep.make_jobs(None, [1], [0], 200, [('hierarchy', 'holistic', 'immediate')], sets)
    summary = sweep.run_one(jobs[0])
    assert summary['params'] == 'no_ga'


@pytest.mark.parametrize('text', ['a: {b: [1, 2}\n', '{"a": 1', '- 1\n', ''])
def test_a_malformed_params_sets_file_is_one_line(tmp_path, capsys, text):
    """Malformed YAML or JSON, a list, an empty file: one line naming the file, exit 2."""
    path = tmp_path / ('sets.json' if text.startswith('{') else 'sets.yaml')
    path.write_text(text)
    code = sweep.main(['--params-sets', str(path), '--out', str(tmp_path / 'out')])
    err = capsys.readouterr().err.strip()
    assert code == 2 and str(path) in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / 'out').exists()


def test_presets_are_a_sweep_variable(tmp_path, capsys):
    """--preset default paper: each parameter set over each preset, named in every report."""
    path = tmp_path / 'sets.yaml'
    path.write_text('defaults: {}\nfast_ga: {ga_period: 25}\n')
    out = tmp_path / 'out'
    assert sweep.main(['--env-types', '2', '--seeds', '1', '--steps', '100', '--workers', '1',
                       '--preset', 'default', 'paper', '--params-sets', str(path),
                       '--no-progress', '--no-figures', '--out', str(out)]) == 0
    rows = read_table(out / 'sweep.csv')
    assert [(r['preset'], r['params']) for r in rows] == [
        ('default', 'defaults'), ('default', 'fast_ga'), ('paper', 'defaults'),
        ('paper', 'fast_ga')]
    for row in rows:
        config = json.loads(open(os.path.join(row['report'], 'config.json')).read())
        assert config['preset'] == row['preset']
        expected = Params.preset(row['preset'], **({'ga_period': 25} if row['params'] ==
                                                   'fast_ga' else {}))
        assert all(Params(**p) == expected for p in config['lcs_params'].values())
        assert figures.variant_label(config).endswith(
            {'default': 'hierarchy', 'paper': 'hierarchy, preset paper'}[row['preset']]
            + (', fast_ga' if row['params'] == 'fast_ga' else ''))
    paper = next(r for r in rows if r['preset'] == 'paper' and r['params'] == 'defaults')
    summary = sweep.run_one(sweep.Job(2, 0, 100, params=sweep.full_params({}, 'paper')))
    own = Experiment(WorldConfig(env_type=2), seed=0, preset='paper').run(100)
    assert summary['performance'] == own['performance']
    assert paper['system_P'] == cell(own['performance']['system']['cumulative'])
    assert ', seed 0, preset paper, 100 steps' in figures._run_title(
        figures.load_report(paper['report']))
    with pytest.raises(SystemExit):
        sweep.parse_args(['--help'])
    assert ', '.join(PRESETS) in ' '.join(capsys.readouterr().out.split())


@pytest.mark.parametrize('text, words', [
    ('bad: {ga_perod: 1}\n', 'ga_perod'), ('bad: {c_bid: 7}\n', 'c_bid'),
    ('- 1\n', 'mapping'), ('bad: 3\n', 'bad')])
def test_bad_params_sets(tmp_path, capsys, text, words):
    """A bad parameter set is one line naming it, exit 2, and no run."""
    path = tmp_path / 'sets.yaml'
    path.write_text(text)
    out = tmp_path / 'out'
    assert sweep.main(['--params-sets', str(path), '--out', str(out), '--no-progress']) == 2
    assert words in capsys.readouterr().err
    assert not out.exists()


# --- figures over seeds ----------------------------------------------------------------------

def own_series(folder, name, kind, length):
    """One run's curve at each step, recomputed from steps.csv by a plain loop."""
    with open(os.path.join(folder, 'steps.csv'), newline='') as f:
        rows = list(csv.DictReader(f))
    total = correct = block_correct = 0
    value, last = float('nan'), float('nan')
    series = []
    for row in rows[:length]:
        if name == 'lcs_c':
            responded, ok = row['lcs_c_action'] != '', row['lcs_c_correct'] == '1'
        elif name == 'system':
            responded = True
            ok = row['lcs_c_correct'] == '1' and row['lcs_correct'] == '1'
        elif name == 'flat':
            responded, ok = True, row['lcs_correct'] == '1'
        else:
            responded, ok = row['lcs'] == name, row['lcs_correct'] == '1'
        if responded:
            total += 1
            correct += ok
            block_correct += ok
            value = correct / total
            if total % 50 == 0:
                last, block_correct = block_correct / 50, 0
        series.append(value if kind == 'fig6' else last)
    return np.array(series)


def test_bands_equal_the_runs_curves(swept):
    """Median and quartiles at each step are those of the runs' own curves."""
    rows = read_table(swept / 'sweep.csv')
    folders = [r['report'] for r in rows]
    bands = figures.over_seeds_bands([figures.load_report(f) for f in folders])
    assert set(bands) == {1, 3}
    for env, variants in bands.items():
        assert set(variants) == {'hierarchy', 'flat (one LCS)'}
        for variant, kinds in variants.items():
            arch = 'flat' if variant.startswith('flat') else 'hierarchy'
            runs = [r['report'] for r in rows
                    if r['architecture'] == arch and r['env_type'] == str(env)]
            names = FLAT_MEASURES if arch == 'flat' else MEASURES
            for kind in ('fig6', 'fig7'):
                assert set(kinds[kind]) == set(names)
                for name in names:
                    b = kinds[kind][name]
                    assert b.runs == 2 and len(b.step) == STEPS
                    own = np.vstack([own_series(f, name, kind, STEPS) for f in runs])
                    known = ~np.all(np.isnan(own), axis=0)
                    q = np.nanpercentile(own[:, known], (25, 50, 75), axis=0)
                    np.testing.assert_allclose(b.q25[known], q[0], atol=1e-12)
                    np.testing.assert_allclose(b.median[known], q[1], atol=1e-12)
                    np.testing.assert_allclose(b.q75[known], q[2], atol=1e-12)
                    assert np.all(np.isnan(b.median[~known]))


def test_one_run_band_is_its_curve(swept):
    """Over one run the band collapses onto the run's own curve."""
    row = read_table(swept / 'sweep.csv')[0]
    bands = figures.over_seeds_bands([figures.load_report(row['report'])])
    ((variant, kinds),) = bands[int(row['env_type'])].items()
    b = kinds['fig6']['lcs_1']
    own = own_series(row['report'], 'lcs_1', 'fig6', STEPS)
    np.testing.assert_array_equal(b.median, own)
    np.testing.assert_array_equal(b.q25, own)
    np.testing.assert_array_equal(b.q75, own)


def test_figures_command_over_a_sweep_folder(swept, tmp_path, capsys):
    """`figures SWEEP_FOLDER` draws Figures 6 and 7 over seeds for each env type."""
    out = tmp_path / 'over'
    assert figures.main([str(swept), '--out', str(out)]) == 0
    names = sorted(os.listdir(out))
    assert names == [f'over_seeds_env{e}_{k}.png' for e in (1, 3) for k in ('fig6', 'fig7')]
    for name in names:
        assert os.path.getsize(out / name) > 10_000
    printed = capsys.readouterr().out.split()
    assert sorted(os.path.basename(p) for p in printed) == names


def test_flat_run_figures(swept, tmp_path):
    """A flat run's own figures: Figures 6-9, its rules and its population."""
    row = next(r for r in read_table(swept / 'sweep.csv') if r['architecture'] == 'flat')
    paths = figures.make_figures(row['report'], str(tmp_path))
    assert [os.path.basename(p) for p in paths] == [
        'fig6_cumulative.png', 'fig7_last50.png', 'world_initial.png', 'world_final.png',
        'rules.png', 'population.png']
