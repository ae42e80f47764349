"""Write the results page, docs/results.md, from the stored sweep summaries.

``python -m twoview_servo_ros.devtools.results`` (``make docs``) rewrites the page; ``--check``
only compares and exits 1 when the committed page differs (``test/test_docs.py``). So a
figure on the page is never copied by hand: it is read from a summary. ``--add SWEEP_JSON
--command '...'`` stores a new summary first (:func:`store`).

A stored summary, ``docs/results/<name>.json``, is the ``report`` of one ``twoview-servo
sweep --json`` output (its per-run ``runs`` left out) beside the ``command`` that produced
it and, optionally, ``reported_in``: the commit that first reported it. The command's facts
(runs, seed, world, scene, rig, front, noise) must be the report's, or the page is refused.
``docs/results/index.yaml`` says how the page presents them: its prose, the groups, each
summary's group, title and notes (analysis beside the table, with ``{field}`` placeholders
filled from the summary: :func:`fields`), the success maps and the measurements that have
no stored summary yet. A summary the index does not name still gets a row, under
:data:`OTHER`; a success map ``docs/results/<name>.png`` is linked to its summary by name.
"""
from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any, Mapping

import yaml

ROOT = Path(__file__).resolve().parents[2]
RESULTS = Path('docs') / 'results'
PAGE = Path('docs') / 'results.md'
INDEX = RESULTS / 'index.yaml'
#: the group of a summary the index does not name
OTHER = {'id': 'other', 'title': 'Other stored sweeps', 'text': ''}
HEADER = ('<!-- Written by `python -m twoview_servo_ros.devtools.results` (make docs) from '
          'docs/results/*.json and docs/results/index.yaml: edit those, not this page. -->')
QUANTILES = ('p50', 'p90', 'p99', 'max')
#: success, as ``core.metrics.success`` has it (the report's ``success_rate``)
SUCCESS = 'within 5 cm / 1 deg'


class ResultsError(ValueError):
    """A stored summary or the index is inconsistent; the message names the file."""


def load_summaries(root: Path = ROOT) -> dict[str, dict[str, Any]]:
    """``name -> {'command', 'report', ...}`` for every ``docs/results/*.json``, by name."""
    out = {}
    for path in sorted((root / RESULTS).glob('*.json')):
        doc = json.loads(path.read_text())
        for key in ('command', 'report'):
            if key not in doc:
                raise ResultsError(f'{RESULTS / path.name}: no {key!r}')
        if 'runs' in doc:
            raise ResultsError(f'{RESULTS / path.name}: store the report only, not the runs')
        check_command(path.stem, doc)
        out[path.stem] = doc
    return out


def load_index(root: Path = ROOT) -> dict[str, Any]:
    path = root / INDEX
    return yaml.safe_load(path.read_text()) if path.exists() else {}


def command_args(command: str) -> argparse.Namespace:
    """The ``twoview-servo sweep`` command line parsed by the CLI's own parser (its defaults)."""
    from ..cli import build_parser
    words = shlex.split(command)
    if words[:2] != ['twoview-servo', 'sweep']:
        raise ResultsError(f'{command!r}: not a twoview-servo sweep command')
    return build_parser().parse_args(words[1:])


def check_command(name: str, doc: Mapping[str, Any]) -> None:
    """ResultsError naming the summary when its command's facts are not its report's."""
    args = command_args(doc['command'])
    rep = doc['report']
    want = {'n': args.n, 'seed': args.seed, 'world': args.world, 'scene': args.scene}
    if args.world == 'sim':
        want.update(rig=args.rig or 'ideal', front=args.front)
        if args.image_profile:
            want['image_profile'] = args.image_profile
    else:
        want['noise_px'] = args.noise_px
    bad = {k: (v, rep.get(k)) for k, v in want.items() if rep.get(k) != v}
    if bad:
        raise ResultsError(f'{RESULTS / name}.json: the command and the report disagree: ' +
                           ', '.join(f'{k} {c!r} in the command, {r!r} in the report'
                                     for k, (c, r) in bad.items()))


def num(x: float | None) -> str:
    """A figure with the digits it deserves: 0.97, 1.8, 23; a missing one as a dash."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return '-'
    a = abs(x)
    return f'{x:.0f}' if a >= 10 else f'{x:.1f}' if a >= 1 else f'{x:.2f}'


def pct(rate: float) -> str:
    """A rate as a percentage with at most one decimal: 90, 98.5."""
    return f'{100.0 * rate:.1f}'.removesuffix('.0')


def share(x: float | None) -> str:
    """A precision or a recall: 1.00, 0.94; a missing one (no run to count) as a dash."""
    return '-' if x is None or math.isnan(x) else f'{x:.2f}'


def fields(doc: Mapping[str, Any]) -> dict[str, Any]:
    """What the notes of a summary may name (``{ok}``, ``{pos_cm[p90]}``, ``{end[timed_out]}``).

    ``n`` runs, ``ok`` within 5 cm / 1 deg, ``rate`` (%), ``converged``, ``precision``,
    ``recall``, ``false_verdicts`` (converged, not there), ``unclaimed`` (there, not
    converged), ``pos_cm`` and ``phi_deg`` (``p50 p90 p99 max``, formatted), ``end`` (count per
    end reason, 0 for one that did not occur), ``reapproached`` (runs that backed off at least
    once; '-' where the report predates it), ``wall_min``, ``command``.
    """
    r = doc['report']
    n = int(r['n'])
    end: defaultdict[str, int] = defaultdict(int, r.get('end_reasons', {}))
    ok = round(r['success_rate'] * n)
    converged = round(r['converged_rate'] * n)
    claimed_ok = round(r['verdict_recall'] * ok) if ok else 0
    return {
        'n': n, 'ok': ok, 'rate': pct(r['success_rate']),
        'converged': converged, 'false_verdicts': converged - claimed_ok,
        'unclaimed': ok - claimed_ok,
        'precision': share(r.get('verdict_precision')),
        'recall': share(r.get('verdict_recall')),
        'pos_cm': {q: num(100.0 * r['position_m'][q]) for q in QUANTILES},
        'phi_deg': {q: num(r['phi_deg'][q]) for q in QUANTILES},
        'end': end, 'reapproached': r.get('reapproached', '-'),
        'wall_min': num(r['wall_s'] / 60.0) if 'wall_s' in r else '-',
        'command': doc['command'],
    }


def _row(name: str, doc: Mapping[str, Any], title: str) -> str:
    f = fields(doc)
    reasons = doc['report'].get('end_reasons', {})
    by_count = sorted(reasons.items(), key=lambda kv: (-kv[1], kv[0]))
    ends = ', '.join(f'{k} {v}' for k, v in by_count)
    pos = ' / '.join(f['pos_cm'][q] for q in QUANTILES)
    phi = ' / '.join(f['phi_deg'][q] for q in QUANTILES)
    return (f"| [{title}](#{slug(title)}) | {f['n']} | **{f['ok']} ({f['rate']} %)** | "
            f"{f['converged']} | {f['precision']} / {f['recall']} | {pos} | {phi} | {ends} | "
            f"[json](results/{name}.json) |")


TABLE_HEAD = (f'| sweep | runs | {SUCCESS} | converged | verdict precision / recall | '
              'position error p50 / p90 / p99 / max (cm) | heading error p50 / p90 / p99 / '
              'max (deg) | ends | summary |\n|---|---|---|---|---|---|---|---|---|')


def slug(heading: str) -> str:
    """The anchor GitHub gives a heading (lower case, punctuation dropped, spaces to -)."""
    keep = (c for c in heading.strip().lower() if c.isalnum() or c in ' -_')
    return ''.join(keep).replace(' ', '-')


def _facts(doc: Mapping[str, Any]) -> str:
    r = doc['report']
    parts = [f"{r['world']} world", f"{r['scene']} scene"]
    if r['world'] == 'sim':
        parts += [f"rig `{r.get('rig', 'ideal')}`", f"{r.get('image_profile', 'clean')} images",
                  f"front `{r.get('front', 'ours')}`", r.get('through', '')]
    else:
        parts.append(f"image noise {num(r.get('noise_px'))} px")
    parts.append(f"params `{r.get('params_file', 'config/twoview_servo.yaml')}`")
    if r.get('wall_s'):
        parts.append(f"{num(r['wall_s'] / 60.0)} min of wall time")
    if doc.get('reported_in'):
        parts.append(f"first reported in commit {doc['reported_in']}")
    return '; '.join(p for p in parts if p)


def _entry(name: str, doc: Mapping[str, Any], meta: Mapping[str, Any], root: Path) -> str:
    out = [f"### {meta['title']}", '', '```', doc['command'], '```', '', _facts(doc) + '.']
    notes = meta.get('notes', '').strip()
    if notes:
        try:
            out += ['', notes.format_map(fields(doc))]
        except (KeyError, IndexError, ValueError) as exc:
            raise ResultsError(f'{INDEX}: the notes of {name} name {exc}') from exc
    png = meta.get('success_map') or (RESULTS / f'{name}.png').as_posix()
    if (root / png).exists():
        rel = Path(png).relative_to('docs').as_posix()
        out += ['', f"![success map: {meta['title']}]({rel})"]
    elif meta.get('success_map'):
        raise ResultsError(f'{INDEX}: the success map of {name}, {png}, does not exist')
    return '\n'.join(out)


def render(root: Path = ROOT) -> str:
    """The page, from the summaries and the index under ``root``."""
    summaries = load_summaries(root)
    index = load_index(root)
    groups = list(index.get('groups', [])) + [OTHER]
    ids = {g['id'] for g in groups}
    metas = dict(index.get('summaries', {}))
    for name, meta in metas.items():
        if name not in summaries:
            raise ResultsError(f'{INDEX}: {name} has no docs/results/{name}.json')
        if meta.get('group') not in ids:
            raise ResultsError(f"{INDEX}: {name}'s group {meta.get('group')!r} is not a group")
    for name, doc in summaries.items():
        if name not in metas:
            r = doc['report']
            metas[name] = {'group': OTHER['id'], 'title': (
                f"{r['world']}, {r['scene']}, rig {r.get('rig', '-')}, {r['n']} runs, "
                f"seed {r['seed']}")}
    out = [HEADER, '', f"# {index.get('title', 'Results')}", '']
    if index.get('intro'):
        out += [index['intro'].strip(), '']
    for g in groups:
        names = [n for n in metas if metas[n]['group'] == g['id']]
        if not names:
            continue
        out += [f"## {g['title']}", '']
        if g.get('text'):
            out += [g['text'].strip(), '']
        out += [TABLE_HEAD] + [_row(n, summaries[n], metas[n]['title']) for n in names] + ['']
        for n in names:
            out += [_entry(n, summaries[n], metas[n], root), '']
    out += _maps(index.get('maps', []), root)
    out += _unstored(index.get('unstored', []))
    return '\n'.join(out).rstrip() + '\n'


def _maps(maps: list[Mapping[str, Any]], root: Path) -> list[str]:
    if not maps:
        return []
    out = ['## Success maps of sweeps with no stored summary', '',
           'Drawn by `--plot` of the command named, on the code of the commit named; not '
           'redrawn by `make docs`. Each start on the floor plan, its heading, its final error '
           'as the colour and its end as the marker.', '']
    for m in maps:
        if not (root / m['png']).exists():
            raise ResultsError(f"{INDEX}: the map {m['png']} does not exist")
        rel = Path(m['png']).relative_to('docs').as_posix()
        out += [f"### {m['title']}", '', f"`{m['command']}` (commit {m['commit']})", '',
                f"![{m['title']}]({rel})", '']
    return out


def _unstored(rows: list[Mapping[str, Any]]) -> list[str]:
    if not rows:
        return []
    out = ['## Measured before, with no stored summary', '',
           'These were measured on earlier code and reported by hand; their figures are not '
           'kept here. Rerun the command (with `--json`) and store the report to bring one back.',
           '', '| what | command |', '|---|---|']
    out += [f"| {_cell(r['what'])} | `{_cell(r['command'])}` |" for r in rows]
    return out + ['']


def default_name(report: Mapping[str, Any]) -> str:
    """``sweep-sim-harsh-rig-n20-seed1``, ``sweep-synthetic-mixed-n200-seed0``: what it is."""
    rig = report.get('rig', 'ideal')
    what = f'{rig}-rig' if report['world'] == 'sim' and rig != 'ideal' else report['scene']
    return f"sweep-{report['world']}-{what}-n{report['n']}-seed{report['seed']}"


def store(sweep_json: Path, command: str, name: str | None = None,
          reported_in: str | None = None, root: Path = ROOT) -> Path:
    """Keep the report of a ``sweep --json`` output as ``docs/results/<name>.json``.

    The runs are left out, and the params file is named as the command gave it (the package
    defaults as ``config/twoview_servo.yaml``), not by the machine's path. ResultsError when
    the command's facts are not the report's.
    """
    report = dict(json.loads(Path(sweep_json).read_text())['report'])
    pf = report.get('params_file')
    if pf:
        p = Path(pf)
        report['params_file'] = ('config/twoview_servo.yaml' if p.parts[-2:] ==
                                 ('config', 'twoview_servo.yaml') else p.name)
    doc: dict[str, Any] = {'command': command}
    if reported_in:
        doc['reported_in'] = reported_in
    doc['report'] = report
    name = name or default_name(report)
    check_command(name, doc)
    path = root / RESULTS / f'{name}.json'
    path.write_text(json.dumps(doc, indent=1) + '\n')
    return path


def _cell(text: str) -> str:
    """Text for a table cell: a bare ``|`` would end the cell, even in a code span."""
    return text.replace('|', '\\|')


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--check', action='store_true', help='compare only; exit 1 on a difference')
    ap.add_argument('--add', metavar='SWEEP_JSON', type=Path,
                    help="store this sweep's report (not its runs) in docs/results/, then "
                    'write the page; needs --command')
    ap.add_argument('--command', help="with --add: the exact command that wrote SWEEP_JSON "
                    "('twoview-servo sweep ...')")
    ap.add_argument('--name', help='with --add: the stored name (default: what it is, e.g. '
                    'sweep-sim-harsh-rig-n20-seed1)')
    ap.add_argument('--reported-in', metavar='COMMIT', help='with --add: the commit measured')
    args = ap.parse_args(argv)
    if args.add and not args.command:
        ap.error('--add needs --command')
    try:
        if args.add:
            print(store(args.add, args.command, args.name, args.reported_in, ROOT))
        new = render(ROOT)
    except ResultsError as exc:
        print(exc, file=sys.stderr)
        return 2
    page = ROOT / PAGE
    old = page.read_text() if page.exists() else ''
    if new == old:
        return 0
    if args.check:
        print(f'{PAGE} is out of date with {RESULTS} (run python -m '
              'twoview_servo_ros.devtools.results)', file=sys.stderr)
        return 1
    page.write_text(new)
    return 0


if __name__ == '__main__':
    sys.exit(main())
