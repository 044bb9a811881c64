"""
The figures of a run's report folder (the paper's Figures 6 to 9, the rules, the populations).

``make_figures(folder)`` reads the folder (``reader``), derives the series (``curves``) and
draws PNGs with matplotlib's Agg canvas (no display, no ROS); ``make_over_seeds(folders)`` draws
Figures 6 and 7 over many runs (the median and the interquartile band). The README lists the
files; ``figures REPORT_FOLDER... [--out DIR]`` is the command line.
"""

import argparse
import itertools
import os
import sys
from typing import Dict, List, Optional

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.table import Table
import numpy as np
from rmlgs_ros.core.roles import ALL_LCS, FLAT, SPECS
from rmlgs_ros.core.world import ENV_NAMES, ENV_TYPES
from rmlgs_ros.report.curves import (Band, Curve, CURVE_NAMES, episode_path, episode_spans,
                                     over_seeds_bands, Path, performance_curves,
                                     population_values, preset_of, rule_meaning,
                                     strongest_rules, TOP_RULES, variant_label)
from rmlgs_ros.report.reader import (load_report, read_population, Report, report_folders,
                                     ReportError)

NAMES = {'lcs_c': 'LCS-C (switch)', 'lcs_1': 'LCS-1 (chase, 1 cell)',
         'lcs_2': 'LCS-2 (approach, 2 cells)', 'flat': 'flat LCS (5 bits -> move + speed)',
         'system': 'system (every LCS of the step)'}
COLOURS = {'lcs_c': '#2ca02c', 'lcs_1': '#1f77b4', 'lcs_2': '#d62728', 'flat': '#9467bd',
           'system': '#7f7f7f'}
ROBOT_COLOURS = ('#1f77b4', '#9467bd', '#8c564b')
LIGHT_COLOUR = '#ff7f0e'
MOVE_STYLE = {'lcs_1': ('-', 1.6), 'lcs_2': ('--', 2.6)}
DPI = 100
ROW_SCALE, TITLES_IN = 1.35, 1.0  # the rules tables: row height, and inches above them


def _figure(width_in: float, height_in: float) -> Figure:
    fig = Figure(figsize=(width_in, height_in), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, out: str, name: str) -> str:
    path = os.path.join(out, name)
    fig.savefig(path, dpi=DPI)
    return path


def _run_title(report: Report) -> str:
    c, robots = report.config, report.steps['robots'].shape[1]
    env = c.get('env_type')
    text = f'env type {env} ({ENV_NAMES.get(env, "?")})' if env in ENV_NAMES else 'env type ?'
    if env in ENV_TYPES and ENV_TYPES[env][0] != robots:
        text += f' - but steps.csv has {robots} robot{"s" * (robots > 1)}'
    if c.get('architecture'):  # the run's variant: a flat LCS, the schedule, the credit
        text = f'{variant_label(c)}, {text}'
    return (f'{text}, seed {c.get("seed", "?")}, preset {preset_of(c)}, '
            f'{len(report.steps["step"])} steps{", " + c["mode"] if c.get("mode") else ""}')


ZOOM = 2000  # steps of the zoomed panel of a long run's Figure 6


def draw_cumulative(report: Report, curves: Dict[str, Curve], out: str) -> str:
    """Figure 6: proportion correct from the start, for each LCS, against the run's step."""
    steps = len(report.steps['step'])
    zoom = steps > 2 * ZOOM
    fig = _figure(12 if zoom else 10, 5.6)
    axes = fig.subplots(1, 2, width_ratios=(2, 1)) if zoom else [fig.add_subplot()]
    for j, ax in enumerate(axes):
        end = ZOOM if j else steps
        for name in (n for n in CURVE_NAMES if n in curves):
            c = curves[name]
            keep = c.step < end
            if not keep.any():
                continue
            label = f'{NAMES[name]}: {c.cumulative[-1]:.3f} over {len(c.step)} responses'
            ax.plot(c.step[keep], c.cumulative[keep], color=COLOURS[name], label=label,
                    linewidth=1.0 if name == 'system' else 1.8,
                    linestyle=':' if name == 'system' else '-')
        ax.set(ylim=(0, 1.02), xlim=(0, max(1, end - 1)))
        ax.grid(True, alpha=0.3)
    axes[0].set(xlabel="the run's step (each curve is plotted at the steps its LCS responded)",
                ylabel='proportion correct from the start\n(correct / responses of that LCS)')
    axes[0].legend(loc='lower right', fontsize=9)
    if zoom:
        axes[1].set_title(f'the first {ZOOM} steps', fontsize=10)
        axes[1].set(xlabel="the run's step")
    fig.suptitle('Figure 6: proportion of correct responses from the start\n'
                 + _run_title(report), fontsize=11)
    fig.tight_layout()
    return _save(fig, out, 'fig6_cumulative.png')


def draw_blocks(report: Report, curves: Dict[str, Curve], out: str) -> str:
    """Figure 7: proportion correct in each block of 50 responses, for each LCS."""
    fig = _figure(10, 7.2)
    names = [n for n in CURVE_NAMES[:-1] if n in curves]
    axes = np.atleast_1d(fig.subplots(len(names), 1, sharex=True))
    for ax, name in zip(axes, names):
        c = curves[name]
        if len(c.block):
            ax.step(c.block_step, c.block, where='post', color=COLOURS[name], linewidth=1.4)
            ax.plot(c.block_step, c.block, '.', color=COLOURS[name], markersize=3)
            perfect = np.flatnonzero(c.block == 1.0)
            first = f'first perfect block ends at step {c.block_step[perfect[0]]}' \
                if len(perfect) else 'no perfect block'
            text = f'{len(c.block)} blocks; last {c.block[-1]:.2f}; {first}'
        else:
            text = f'fewer than {report.block} responses: no complete block'
        ax.text(0.99, 0.06, text, transform=ax.transAxes, ha='right', fontsize=9,
                bbox={'facecolor': 'white', 'alpha': 0.8, 'edgecolor': 'none'})
        ax.set(ylim=(-0.02, 1.05), ylabel=NAMES[name].split(' (')[0] + '\nlast fifty')
        ax.axhline(1.0, color='black', linewidth=0.6, alpha=0.4)
        ax.grid(True, alpha=0.3)
    axes[-1].set(xlim=(0, max(1, len(report.steps['step']) - 1)),
                 xlabel=f"the run's step at which each block of {report.block} responses of "
                 'that LCS completed')
    fig.suptitle(f'Figure 7: proportion correct in each block of the last {report.block} '
                 f'responses\n{_run_title(report)}', fontsize=11)
    fig.tight_layout()
    return _save(fig, out, 'fig7_last50.png')


def draw_world(report: Report, path: Path, figure: str, which: str, out: str,
               name: str) -> str:
    """Figure 8 or 9: the grid, the goal, and the light's and robots' paths of one episode."""
    w, h, goal = report.width, report.height, report.goal
    # The grid's own shape: cells are square, the grid at most 5.8 in wide and 6.6 in high.
    cell = min(5.8 / w, 6.6 / h)
    grid_w, grid_h = cell * w, cell * h
    fig_h = max(grid_h, 4.2) + 1.5
    fig = _figure(9.6, fig_h)
    ax = fig.add_axes((0.7 / 9.6, 0.6 / fig_h, grid_w / 9.6, grid_h / fig_h))
    ax.set(xlim=(-0.5, w - 0.5), ylim=(-0.5, h - 0.5), aspect='equal', xlabel='x (east)',
           ylabel='y (north)', xticks=range(0, w, 2 if w > 12 else 1),
           yticks=range(0, h, 2 if h > 12 else 1))
    ax.set_xticks(np.arange(-0.5, w, 1), minor=True)
    ax.set_yticks(np.arange(-0.5, h, 1), minor=True)
    ax.grid(True, which='minor', color='#dddddd', linewidth=0.6)
    ax.tick_params(which='minor', length=0)
    d = report.emergency_distance
    ax.add_patch(Rectangle((goal[0] - d - 0.5, goal[1] - d - 0.5), 2 * d + 1, 2 * d + 1,
                           fill=True, facecolor='#fff3c4', edgecolor='#d4a017', linestyle='--',
                           linewidth=1.0, zorder=0, label=f'emergency: light within {d} of G'))
    ax.plot(*goal, marker='s', markersize=16, color='#d4a017', zorder=2, linestyle='none',
            label='goal G')
    ax.text(*goal, 'G', ha='center', va='center', fontsize=10, fontweight='bold', zorder=3)
    lx, ly = zip(*path.light)
    ax.plot(lx, ly, color=LIGHT_COLOUR, marker='+', markersize=9, markeredgewidth=1.6,
            linewidth=1.0, zorder=4, label="light's path")
    ax.plot(lx[0], ly[0], marker='o', markersize=11, markerfacecolor='none',
            markeredgecolor=LIGHT_COLOUR, markeredgewidth=2, linestyle='none', zorder=4,
            label='light at the start')
    for lcs, (style, width) in MOVE_STYLE.items():
        ax.plot([], [], color='black', linestyle=style, linewidth=width,
                label=('LCS-1 move (chase, 1 cell)' if lcs == 'lcs_1'
                       else 'LCS-2 move (approach, 2 cells)'))
    for k, lcs, start, end in path.moves:
        style, width = MOVE_STYLE.get(lcs, ('-', 1.6))
        ax.annotate('', xy=end, xytext=start, zorder=5,
                    arrowprops={'arrowstyle': '-|>', 'color': ROBOT_COLOURS[k % 3],
                                'linestyle': style, 'linewidth': width,
                                'shrinkA': 0, 'shrinkB': 0, 'mutation_scale': 12})
    many = len(path.robots) > 1
    for k, cells in enumerate(path.robots):
        colour = ROBOT_COLOURS[k % 3]
        label = f'robot {k + 1} start' if many else 'robot R start'
        ax.plot(*cells[0], marker='s', markersize=13, color=colour, linestyle='none', zorder=6,
                label=label)
        ax.text(*cells[0], str(k + 1) if many else 'R', ha='center', va='center',
                color='white', fontsize=8, fontweight='bold', zorder=7)
        if cells[-1] != cells[0]:
            ax.plot(*cells[-1], marker='o', markersize=9, color=colour, linestyle='none',
                    zorder=6, markeredgecolor='black', label=label.replace('start', 'at the end'))
    if path.outcome == 'caught':
        ax.plot(*path.light[-1], marker='x', markersize=16, markeredgewidth=3, color='black',
                linestyle='none', zorder=8, label='light caught here')
    elif path.outcome == 'goal':
        ax.plot(*path.light[-1], marker='*', markersize=18, color=LIGHT_COLOUR,
                markeredgecolor='black', linestyle='none', zorder=8,
                label='light reached the goal')
    ax.legend(loc='upper left', bbox_to_anchor=(1.02, 1.0), fontsize=9, frameon=False,
              borderaxespad=0.0)
    steps = path.last_step - path.first_step + 1
    ending = {'caught': 'the light was caught', 'goal': 'the light reached the goal',
              None: 'the run stopped before the episode ended'}[path.outcome]
    counts = {lcs: sum(1 for m in path.moves if m[1] == lcs) for lcs in MOVE_STYLE}
    fig.text((0.9 + grid_w) / 9.6, 0.6 / fig_h,
             f'steps {path.first_step} to {path.last_step} ({steps} steps)\n{ending}\n'
             f'robot moves: {counts["lcs_1"]} by LCS-1, {counts["lcs_2"]} by LCS-2',
             fontsize=9, va='bottom')
    fig.suptitle(f'{figure}: the {which} state of the world\n{_run_title(report)}',
                 fontsize=11)
    return _save(fig, out, name)


def draw_rules(report: Report, out: str) -> str:
    """Draw the strongest rules of each LCS as tables."""
    names = [FLAT] if FLAT in report.rules else list(SPECS)
    rows = max([len(strongest_rules(report.rules[n])) for n in names if n in report.rules] or [1])
    # As high as the tables: a row is 1.2 lines of the table's font, scaled by ROW_SCALE; the
    # header 1.5 rows; above them the titles (TITLES_IN).
    height = TITLES_IN + (rows + 1.5) * 1.2 * Table.FONTSIZE / 72 * ROW_SCALE + 0.3
    fig = _figure(14, height)
    axes = np.atleast_1d(fig.subplots(1, len(names)))
    emergency = {'lcs_c', FLAT}  # their condition: the emergency bit, then N E S W
    for ax, name in zip(axes, names):
        ax.axis('off')
        data = report.rules.get(name)
        title = NAMES[name]
        if data is None:
            ax.set_title(f'{title}\n(no rules/{name}.json)', fontsize=10)
            continue
        top = strongest_rules(data)
        cells = [[str(i + 1), f'{c[0]} | {" ".join(c[1:])}' if name in emergency
                  else ' '.join(c), ' '.join(a), rule_meaning(name, a), f'{s:.1f}']
                 for i, (c, a, s) in enumerate(top)]
        table = ax.table(cellText=cells or [['', '', '', '', '']],
                         colLabels=['#', 'condition\n' + ('Em | N E S W' if name in emergency
                                                          else 'N E S W'),
                                    'action\n' + {'lcs_c': 'to', FLAT: 'N E S W V'}.get(
                                        name, 'N E S W'),
                                    'meaning', 'strength'],
                         loc='upper center', cellLoc='center',
                         colWidths=[0.08, 0.32, 0.22, 0.2, 0.18])
        table.auto_set_font_size(False)
        table.set_fontsize(9)
        table.scale(1.0, ROW_SCALE)
        for (row, _), cell in table.get_celld().items():
            if row == 0:
                cell.set_facecolor('#e8e8e8')
                cell.set_height(cell.get_height() * 1.5)
        counters = data.get('counters', {})
        ax.set_title(f'{title}\n{len(data["rules"])} rules; {counters.get("cycles", "?")} '
                     f'cycles, {counters.get("ga_runs", "?")} GA runs', fontsize=10)
    fig.suptitle(f'The {TOP_RULES} strongest rules of each LCS at the end of the run '
                 '(# = any bit; Em = the emergency bit)\n' + _run_title(report), fontsize=11)
    fig.subplots_adjust(left=0.02, right=0.98, top=1 - TITLES_IN / height, bottom=0.02,
                        wspace=0.12)
    return _save(fig, out, 'rules.png')


POPULATION_PANELS = (('size', 'rules in the store (solid)\nand distinct rules (dashed)', False),
                     ('mean_specificity', 'mean specificity\n(non-# positions / bits)', False),
                     ('covered', 'rules made by covering\n(per sample interval)', True),
                     ('offspring', 'GA offspring added\n(per sample interval)', True),
                     ('offspring_winners', 'cycles won by a GA offspring\n(so far)', False),
                     ('removed', 'rules removed\n(per sample interval)', True))


def draw_population(report: Report, population, out: str) -> str:
    """Each LCS's population every 100 of its cycles, against the run's step."""
    fig = _figure(13, 7)
    axes = fig.subplots(2, 3, sharex=True).ravel()
    for ax, (key, label, increments) in zip(axes, POPULATION_PANELS):
        for lcs in (n for n in ALL_LCS if n in population):
            data = population[lcs]
            ax.plot(data['step'], population_values(data, key, increments), color=COLOURS[lcs],
                    linewidth=1.3,
                    label=NAMES[lcs].split(' (')[0])
            if key == 'size':
                ax.plot(data['step'], data['distinct'], color=COLOURS[lcs], linewidth=1.0,
                        linestyle='--')
        ax.set_ylabel(label, fontsize=9)
        ax.grid(True, alpha=0.3)
    for ax in axes[3:]:
        ax.set_xlabel("the run's step")
    axes[0].legend(fontsize=9)
    fig.suptitle('The populations: a sample every 100 cycles of each LCS\n' + _run_title(report),
                 fontsize=11)
    fig.tight_layout()
    return _save(fig, out, 'population.png')


VARIANT_COLOURS = ('#1f77b4', '#9467bd', '#2ca02c', '#d62728', '#ff7f0e', '#8c564b', '#e377c2',
                   '#7f7f7f')


def draw_over_seeds(env, variants: Dict[str, Dict[str, Dict[str, Band]]], kind: str,
                    out: str, block: int = 50, presets=('default',)) -> str:
    """Figure 6 or 7 over seeds for one env type: one panel per LCS, one line per variant."""
    names = [n for n in CURVE_NAMES if any(n in v[kind] for v in variants.values())]
    cols = min(3, len(names))
    rows = -(-len(names) // cols)
    fig = _figure(4.6 * cols, 3.6 * rows + 1.0)
    axes = np.atleast_1d(fig.subplots(rows, cols, sharey=True, squeeze=False)).ravel()
    # The paper's hierarchy first and blue, the flat LCS next, then the others by name.
    order = sorted(variants, key=lambda v: (v != 'hierarchy', not v.startswith('flat'), v))
    variants = {v: variants[v] for v in order}
    colours = dict(zip(order, itertools.cycle(VARIANT_COLOURS)))
    for ax, name in zip(axes, names):
        for variant, kinds in variants.items():
            b = kinds[kind].get(name)
            if b is None:
                continue
            ax.fill_between(b.step, b.q25, b.q75, color=colours[variant], alpha=0.22,
                            linewidth=0)
            last = b.median[np.isfinite(b.median)]
            ax.plot(b.step, b.median, color=colours[variant], linewidth=1.5,
                    label=f'{variant}, {b.runs} runs: {last[-1]:.3f}' if len(last)
                    else variant)
        ax.set_title(NAMES[name], fontsize=10)
        ax.set(ylim=(0, 1.02), xlabel="the run's step")
        ax.grid(True, alpha=0.3)
        ax.legend(loc='lower right', fontsize=7)
    for ax in axes[len(names):]:
        ax.axis('off')
    what = ('proportion correct from the start' if kind == 'fig6'
            else f'proportion correct in the last completed block of {block}')
    steps = max(len(b.step) for v in variants.values() for b in v[kind].values())
    fig.suptitle(f'Figure {6 if kind == "fig6" else 7} over seeds: {what}, median (line) and '
                 f'interquartile range (band)\nenv type {env} ({ENV_NAMES.get(env, "?")}), '
                 f'{steps} steps, preset {", ".join(presets)}', fontsize=11)
    fig.tight_layout()
    return _save(fig, out, f'over_seeds_env{env}_{kind}.png')


def make_over_seeds(folders: List[str], out: str) -> List[str]:
    """Draw Figures 6 and 7 over the runs of ``folders``, per env type; return the PNG paths."""
    reports = []
    for folder in folders:
        try:
            reports.append(load_report(folder))
        except ReportError as e:
            raise ReportError(f'{folder}: {e}') from None
    if not reports:
        raise ReportError('no report folders')
    os.makedirs(out, exist_ok=True)
    paths, presets = [], sorted({preset_of(r.config) for r in reports})
    for env, variants in sorted(over_seeds_bands(reports).items(), key=lambda kv: str(kv[0])):
        for kind in ('fig6', 'fig7'):
            paths.append(draw_over_seeds(env, variants, kind, out, reports[0].block, presets))
    return paths


def make_figures(folder: str, out: Optional[str] = None) -> List[str]:
    """
    Draw every figure of a report folder into ``out`` (default ``<folder>/figures``); return paths.

    Raises ``ReportError`` if ``folder`` is not a report folder or has no steps.
    """
    report = load_report(folder)
    out = out or os.path.join(folder, 'figures')
    os.makedirs(out, exist_ok=True)
    curves = performance_curves(report.steps, report.block)
    paths = [draw_cumulative(report, curves, out), draw_blocks(report, curves, out)]
    spans = episode_spans(report)
    figure = 'Figure 9' if report.steps['robots'].shape[1] == 1 else 'Figure 8'
    first = episode_path(report, *spans[0])
    complete = [s for s in spans if s[2] is not None]
    last = episode_path(report, *(complete[-1] if complete else spans[-1]))
    paths.append(draw_world(report, first, f'{figure}-a', 'initial (first episode)', out,
                            'world_initial.png'))
    paths.append(draw_world(report, last, f'{figure}-b',
                            'final (last complete episode)' if complete
                            else 'final (no episode completed)', out, 'world_final.png'))
    paths.append(draw_rules(report, out))
    population = read_population(os.path.join(folder, 'population.csv'))
    if population:
        paths.append(draw_population(report, population, out))
    return paths


def main(argv=None) -> int:
    """Draw the figures of a report folder, or over many (``figures FOLDER... [--out DIR]``)."""
    parser = argparse.ArgumentParser(
        prog='figures', description="Draw a run's figures (the paper's Figures 6 to 9, the "
        'strongest rules and the populations) from its report folder, as PNG files. With '
        'several folders, or a sweep folder, draw Figures 6 and 7 over the runs instead: the '
        'median over seeds and the interquartile band, per env type and variant.')
    parser.add_argument('folders', metavar='REPORT_FOLDER', nargs='+',
                        help='report folders written by the supervisor or the sweep, or a '
                        'sweep folder')
    parser.add_argument('--out', metavar='DIR',
                        help='where the PNGs go (default REPORT_FOLDER/figures; over many: '
                        "the first folder's parent, figures/)")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    folders = report_folders(args.folders)
    try:
        if len(folders) == 1 and folders[0] == args.folders[0]:
            paths = make_figures(folders[0], args.out)
        else:
            base = args.folders[0] if len(args.folders) == 1 else os.path.dirname(
                os.path.abspath(args.folders[0]))
            paths = make_over_seeds(folders, args.out or os.path.join(base, 'figures'))
    except ReportError as e:
        where = args.folders[0] + ' is not a report folder' if len(folders) == 1 \
            else 'a folder is not a report folder'
        print(f'figures: error: {where}: {e}', file=sys.stderr)
        return 2
    except OSError as e:
        print(f'figures: error: cannot write the figures: {e}', file=sys.stderr)
        return 1
    for path in paths:
        print(path)
    return 0


if __name__ == '__main__':
    sys.exit(main())
