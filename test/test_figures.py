"""The report figures, drawn from a real report folder of a pure-core run (no ROS)."""

import csv
import os
import shutil
import struct

import numpy as np
import pytest
from rmlgs_ros.core.classifier import ClassifierSystem
from rmlgs_ros.core.experiment import Experiment
from rmlgs_ros.core.reinforcement import Performance
from rmlgs_ros.core.roles import LCS_NAMES
from rmlgs_ros.core.world import move_of, walk, WorldConfig
from rmlgs_ros.report import figures
from rmlgs_ros.report.writer import RunReport

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'
NAMES = ('fig6_cumulative.png', 'fig7_last50.png', 'world_initial.png', 'world_final.png',
         'rules.png')


def write_report(folder, env_type, steps, seed, parameters_yaml=None, **world):
    """
    Run the pure core and write its report folder as the supervisor does.

    ``parameters_yaml`` is written as the folder's ``parameters.yaml`` (the run's parameter
    file, as the supervisor keeps it; default config/rmlgs.yaml); ``world`` are WorldConfig
    values. Return the records.
    """
    experiment = Experiment(WorldConfig(env_type=env_type, **world), seed=seed)
    if parameters_yaml is None:
        with open(os.path.join(ROOT, 'config', 'rmlgs.yaml')) as f:
            parameters_yaml = f.read()
    report = RunReport(str(folder), {'env_type': env_type, 'steps': steps, 'seed': seed,
                                     'mode': 'pure core'})
    records, end = [], -1
    for _ in range(steps):
        record = experiment.step()
        records.append(record)
        report.step(record)
        if 'outcome' in record:
            report.episode({'episode': experiment.program.episodes - 1,
                            'outcome': record['outcome'], 'steps': record['step'] - end,
                            'end_step': record['step']})
            end = record['step']
    for name, lcs in experiment.lcs.items():
        lcs.system.save(report.path('rules', name + '.json'))
    with open(report.path('parameters.yaml'), 'w') as f:
        f.write(parameters_yaml)
    report.finish(experiment.program.summary())
    return records


@pytest.fixture(scope='module', params=[(1, 1200), (4, 1500), (2, 4100)],
                ids=['env1', 'env4', 'env2-long'])
def run(request, tmp_path_factory):
    env_type, steps = request.param
    folder = tmp_path_factory.mktemp(f'report_env{env_type}')
    records = write_report(folder, env_type, steps, seed=3)
    return folder, records


def png_size(path):
    with open(path, 'rb') as f:
        head = f.read(24)
    assert head[:8] == PNG_SIGNATURE, f'{path} is not a PNG'
    assert head[12:16] == b'IHDR'
    return struct.unpack('>II', head[16:24])


def test_make_figures_writes_every_png(run, tmp_path):
    folder, _ = run
    paths = figures.make_figures(str(folder), str(tmp_path / 'out'))
    assert [os.path.basename(p) for p in paths] == list(NAMES)
    for path in paths:
        assert os.path.dirname(path) == str(tmp_path / 'out')
        width, height = png_size(path)
        assert 600 <= width <= 2000 and 400 <= height <= 1500, (path, width, height)
        assert os.path.getsize(path) > 10_000, path


def test_make_figures_default_folder(run):
    folder, _ = run
    paths = figures.make_figures(str(folder))
    assert all(os.path.dirname(p) == os.path.join(str(folder), 'figures') for p in paths)


def test_curves_match_the_trainers_measure(run):
    """The curves from steps.csv equal what Performance counts from the records themselves."""
    folder, records = run
    report = figures.load_report(str(folder))
    curves = figures.performance_curves(report.steps, report.block)
    measure = {name: Performance(50) for name in LCS_NAMES}
    expected = {name: ([], [], []) for name in measure}  # steps, cumulative, block values
    for record in records:
        responses = (('lcs_c', record['lcs_c_correct']), (record['lcs'], record['lcs_correct']))
        for name, ok in responses:
            before = measure[name].total
            measure[name].add(ok)
            expected[name][0].append(record['step'])
            expected[name][1].append(measure[name].cumulative)
            if measure[name].total % 50 == 0:
                expected[name][2].append((record['step'], measure[name].last_block))
            assert measure[name].total == before + 1
    for name, (steps, cumulative, blocks) in expected.items():
        curve = curves[name]
        assert curve.step.tolist() == steps, name
        assert curve.cumulative.tolist() == pytest.approx(cumulative), name
        assert curve.block_step.tolist() == [s for s, _ in blocks], name
        assert curve.block.tolist() == pytest.approx([v for _, v in blocks]), name
        assert len(steps) > 100, name
    total = len(records)
    assert curves['lcs_1'].step.size + curves['lcs_2'].step.size == total


def test_episode_paths_follow_the_world(run):
    """Each reconstructed move lands where the next record has the robot; endings agree."""
    folder, records = run
    report = figures.load_report(str(folder))
    spans = figures.episode_spans(report)
    outcomes = [(r['step'], r['outcome']) for r in records if 'outcome' in r]
    assert [(last, outcome) for _, last, outcome in spans if outcome] == outcomes
    assert spans[0][0] == 0 and spans[-1][1] == len(records) - 1
    for first, last, outcome in spans:
        path = figures.episode_path(report, first, last, outcome)
        for k, cells in enumerate(path.robots):
            recorded = [tuple(records[i]['robots'][k]) for i in range(first, last + 1)]
            assert cells[:-1] == recorded
        assert path.light[:last - first + 1] == [tuple(records[i]['light'])
                                                 for i in range(first, last + 1)]
        if outcome == 'goal':
            assert path.light[-1] == report.goal
        elif outcome == 'caught':
            active = records[last]['active']
            assert path.light[-1] == path.robots[active][-1]
        # The reconstructed end of every step but the last is the next record's position.
        for i in range(first, last):
            record = records[i]
            k = record['active']
            cells = 2 if record['lcs'] == 'lcs_2' else 1
            end = walk(tuple(record['robots'][k]), move_of(record['action']), cells,
                       tuple(record['light']), report.width, report.height)
            assert end == tuple(records[i + 1]['robots'][k])


def test_strongest_rules_are_sorted(run):
    folder, _ = run
    report = figures.load_report(str(folder))
    for name, data in report.rules.items():
        top = figures.strongest_rules(data, 12)
        assert len(top) == min(12, len(data['rules']))
        strengths = [s for _, _, s in top]
        assert strengths == sorted(strengths, reverse=True)
        assert strengths[0] == max(r[2] for r in data['rules'])
    assert figures.rule_meaning('lcs_c', '1') == 'to LCS-2'
    assert figures.rule_meaning('lcs_1', '1100') == 'NE'
    assert figures.rule_meaning('lcs_2', '1010') == 'stay'


def test_main_prints_the_paths(run, tmp_path, capsys):
    folder, _ = run
    assert figures.main([str(folder), '--out', str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == [str(tmp_path / name) for name in NAMES]


@pytest.mark.parametrize('make', ['missing', 'empty', 'no_steps', 'bad_header'])
def test_not_a_report_exits_2_with_one_line(tmp_path, capsys, make):
    folder = tmp_path / 'folder'
    if make != 'missing':
        folder.mkdir()
    if make in ('no_steps', 'bad_header'):
        (folder / 'config.json').write_text('{}')
    if make == 'bad_header':
        (folder / 'steps.csv').write_text('a,b,c\n1,2,3\n')
    assert figures.main([str(folder)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ''
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith('figures: error: ')
    assert 'not a report folder' in lines[0]


def test_a_run_without_a_complete_episode(tmp_path):
    """A run too short to end an episode still gets every figure."""
    records = write_report(tmp_path / 'short', 1, 3, seed=0)
    assert not any('outcome' in r for r in records)
    paths = figures.make_figures(str(tmp_path / 'short'))
    assert len(paths) == len(NAMES) and all(os.path.getsize(p) > 0 for p in paths)


def test_a_report_that_starts_late_with_extra_columns(run, tmp_path):
    """Steps from 100 on, one row twice, one column more: the figures still follow the steps."""
    folder, records = run
    copy = tmp_path / 'copy'
    shutil.copytree(folder, copy, ignore=shutil.ignore_patterns('figures'))
    with open(copy / 'steps.csv', newline='') as f:
        rows = list(csv.reader(f))
    rows = [rows[0] + ['extra']] + [r + ['x'] for r in rows[101:]]
    rows.insert(5, rows[5])
    with open(copy / 'steps.csv', 'w', newline='') as f:
        csv.writer(f).writerows(rows)
    report = figures.load_report(str(copy))
    assert report.steps['step'].tolist() == list(range(100, len(records)))
    spans = figures.episode_spans(report)
    assert spans[0][0] == 100 and all(a <= b for a, b, _ in spans)
    path = figures.episode_path(report, *spans[-1])
    assert path.light[0] == tuple(records[spans[-1][0]]['light'])
    assert len(figures.make_figures(str(copy))) == len(NAMES)


def test_a_killed_runs_cut_last_lines_are_dropped(run, tmp_path):
    """A run killed while writing a line of steps.csv and of episodes.csv: drawn without them."""
    folder, records = run
    copy = tmp_path / 'copy'
    shutil.copytree(folder, copy, ignore=shutil.ignore_patterns('figures'))
    for name in ('steps.csv', 'episodes.csv'):
        text = (copy / name).read_text().rstrip('\n')
        (copy / name).write_text(text[:text.rfind(',')])  # the last line lost its last field
    report = figures.load_report(str(copy))
    assert report.steps['step'].tolist() == list(range(len(records) - 1))
    ended = [r['step'] for r in records if 'outcome' in r]
    assert [e['end_step'] for e in report.episodes] == ended[:-1]
    assert len(figures.make_figures(str(copy))) == len(NAMES)


def test_a_killed_runs_binary_rule_stores_are_read_and_a_deep_one_is_one_line(run, tmp_path):
    """
    A run killed after a periodic checkpoint leaves rules/<lcs>.json as arrays: read as JSON.

    A rules file of '[' * 200000 makes the folder unreadable in one line, not a RecursionError.
    """
    folder, _ = run
    copy = tmp_path / 'copy'
    shutil.copytree(folder, copy, ignore=shutil.ignore_patterns('figures'))
    for name in LCS_NAMES:
        path = str(copy / 'rules' / f'{name}.json')
        ClassifierSystem.from_file(path).save(path, binary=True)
    assert figures.load_report(str(copy)).rules == figures.load_report(str(folder)).rules
    (copy / 'rules' / 'lcs_1.json').write_text('[' * 200000)
    with pytest.raises(figures.ReportError, match='lcs_1.json is unreadable: .*nested too deep'):
        figures.load_report(str(copy))


SMALL_WORLD = """/**:
  ros__parameters:
    seed: 0
/**/world:
  ros__parameters:
    world.env_type: 3
    world.width: 12
    world.height: 8
    world.goal:
    - 3
    - 4
    world.emergency_distance: 2
    world.robot_starts: [0, 0, 11, 0, 0, 7]
/**/trainer:
  ros__parameters:
    trainer.block: 50
"""


def test_the_grid_comes_from_the_runs_parameter_file(tmp_path):
    """A 12 x 8 grid with the goal at (3, 4): every path stays on it, the goal is its own."""
    folder = tmp_path / 'small'
    records = write_report(folder, 3, 600, 1, SMALL_WORLD, width=12, height=8, goal=(3, 4),
                           emergency_distance=2, robot_starts=((0, 0), (11, 0), (0, 7)))
    report = figures.load_report(str(folder))
    assert (report.width, report.height, report.goal, report.emergency_distance) == \
        (12, 8, (3, 4), 2)
    for span in figures.episode_spans(report):
        path = figures.episode_path(report, *span)
        cells = path.light + [c for robot in path.robots for c in robot]
        assert all(0 <= x < 12 and 0 <= y < 8 for x, y in cells)
        if span[2] == 'goal':
            assert path.light[-1] == (3, 4)
    assert any(r.get('outcome') == 'goal' for r in records)
    assert len(figures.make_figures(str(folder))) == len(NAMES)


@pytest.fixture(scope='module')
def drawn(run, tmp_path_factory):
    """Return {file name: Figure} of the run's figures, as they were saved."""
    figs, save = {}, figures._save

    def keep(fig, out, name):
        figs[name] = fig
        return save(fig, out, name)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(figures, '_save', keep)
        figures.make_figures(str(run[0]), str(tmp_path_factory.mktemp('drawn')))
    return figs


def test_the_world_legend_shows_what_the_plot_draws(drawn):
    """The robots' end markers: in the legend in the robot's colour; no label needs the paper."""
    for name in ('world_initial.png', 'world_final.png'):
        ax = drawn[name].axes[0]
        legend = ax.get_legend()
        labels = [t.get_text() for t in legend.get_texts()]
        assert not any('paper' in label for label in labels), labels
        ends = {label: handle for label, handle in zip(labels, legend.legend_handles)
                if 'at the end' in label}
        assert ends, labels
        drawn_ends = {line.get_label(): line for line in ax.get_lines()
                      if 'at the end' in line.get_label() and len(line.get_xdata())}
        assert set(drawn_ends) == set(ends)
        for label, handle in ends.items():
            assert handle.get_markerfacecolor() == drawn_ends[label].get_markerfacecolor()
            assert handle.get_markerfacecolor() in figures.ROBOT_COLOURS


def test_the_rules_tables_name_each_bit_once_and_fill_the_figure(drawn):
    """Each column header names a bit once (Em: the emergency bit); no empty band below."""
    fig = drawn['rules.png']
    fig.canvas.draw()
    tables = [t for ax in fig.axes for t in ax.tables]
    for table in tables:
        for (row, _), cell in table.get_celld().items():
            bits = cell.get_text().get_text().split('\n')[-1].replace('|', ' ').split()
            if row == 0 and len(bits) > 1:
                assert len(bits) == len(set(bits)), bits
    bottom = min(t.get_window_extent().y0 for t in tables) / fig.dpi
    assert 0 < bottom < 0.5, bottom  # inches below the lowest table


def test_the_offspring_winners_panel_counts_the_cycles_won(run, tmp_path, monkeypatch):
    """The panel shows the cycles won by a GA offspring so far: a count, not a tiny fraction."""
    drawn = {}
    monkeypatch.setattr(figures, '_save', lambda fig, out, name: drawn.setdefault(name, fig))
    report = figures.load_report(str(run[0]))
    population = {'lcs_c': {'step': np.array([99.0, 199.0, 299.0]),
                            'cycle': np.array([100.0, 200.0, 300.0]),
                            **{k: np.array([0.0, 1.0, 3.0]) for k in
                               ('size', 'distinct', 'mean_specificity', 'covered', 'offspring',
                                'offspring_winners', 'removed')}}}
    figures.draw_population(report, population, str(tmp_path))
    (panel,) = [ax for ax in drawn['population.png'].axes
                if 'GA offspring' in ax.get_ylabel() and 'won' in ax.get_ylabel()]
    assert list(panel.get_lines()[0].get_ydata()) == [0.0, 1.0, 3.0]
