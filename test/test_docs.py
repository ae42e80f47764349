"""The README and docs/ against the repository: the results page is its stored summaries,
every path, module and launch argument they cite exists, and the README stays short."""
from __future__ import annotations

import ast
import json
import re
import shutil
from pathlib import Path

import pytest
import yaml

from twoview_servo_ros.core import params
from twoview_servo_ros.devtools import results
from twoview_servo_ros.processes import graph

pytestmark = pytest.mark.fast

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / 'twoview_servo_ros'
README_MAX_LINES = 200
#: first segments of a path the documentation may cite: the repository's top level and the
#: package's folders (cited from the package, as ``core/controllers.py``); ``tools`` is the
#: folder that is gone, so a path into it is found stale
ROOTS = {'twoview_servo_ros', 'launch', 'config', 'docs', 'test', 'resource', 'tools',
         *(p.name for p in PACKAGE.iterdir() if p.is_dir() and not p.name.startswith('_'))}
PATH = re.compile(r'(?<![\w./$~)-])((?:[\w.*-]+/)+[\w.*-]*)')
LINK = re.compile(r'\]\(([^)\s]+)\)')
#: ``twoview_servo_ros.devtools.results`` anywhere, ``core.pipeline.Pipeline`` in a code span
MODULE = re.compile(r'(?<![\w./])(twoview_servo_ros(?:\.\w+)+)|`((?:%s)(?:\.\w+)+)' % '|'.join(
    p.name for p in PACKAGE.iterdir() if p.is_dir() and not p.name.startswith('_')))
FILE_NAME = re.compile(r'\.(py|yaml|md|json|png|xml)$')  # sim.launch.py is a file, not a module
FENCE = re.compile(r'^```(\w*)\n(.*?)^```', re.M | re.S)
SPAN = re.compile(r'`([^`\n]+)`')
LAUNCH = re.compile(r'ros2 launch twoview_servo_ros (\w+)\.launch\.py')
LAUNCH_ARG = re.compile(r'(?<![\w-])(\w+):=')


def pages() -> list[Path]:
    return [ROOT / 'README.md'] + sorted((ROOT / 'docs').glob('*.md'))


def page_ids() -> list[str]:
    return [p.relative_to(ROOT).as_posix() for p in pages()]


def slugs(page: Path) -> set[str]:
    """The anchors of a page's headings, as GitHub makes them (repeats get -1, -2, ...)."""
    out: set[str] = set()
    text = FENCE.sub('', page.read_text())
    for m in re.finditer(r'^#+ (.+)$', text, re.M):
        s = results.slug(m.group(1))
        n, base = 0, s
        while s in out:
            n += 1
            s = f'{base}-{n}'
        out.add(s)
    return out


def resolves(page: Path, cited: str) -> bool:
    """Whether a cited path names something: from the page's folder, the repository's top
    or the package (a ``*`` must match at least one file)."""
    for base in (page.parent, ROOT, PACKAGE):
        if '*' in cited:
            if list(base.glob(cited)):
                return True
        elif (base / cited).exists():
            return True
    return False


def cited_paths(text: str) -> set[str]:
    return {m.group(1).rstrip('.') for m in PATH.finditer(text)
            if m.group(1).split('/', 1)[0] in ROOTS}


# ----------------------------------------------------------------------------------------------
# The results page


def test_the_results_page_is_its_stored_summaries():
    # fails when a summary or docs/results/index.yaml changed without `make docs`
    assert (ROOT / results.PAGE).read_text() == results.render(ROOT)
    assert results.main(['--check']) == 0


def test_every_stored_summary_names_the_command_that_made_it():
    summaries = results.load_summaries(ROOT)
    assert summaries, 'no docs/results/*.json'
    for name, doc in summaries.items():
        assert doc['command'].startswith('twoview-servo sweep '), name
        rep = doc['report']
        for key in ('n', 'seed', 'world', 'scene', 'success_rate', 'position_m', 'phi_deg',
                    'verdict_precision', 'verdict_recall', 'end_reasons'):
            assert key in rep, (name, key)
        assert not str(rep.get('params_file', '')).startswith('/'), name


def _copy_results(tmp_path: Path) -> Path:
    shutil.copytree(ROOT / results.RESULTS, tmp_path / results.RESULTS)
    for png in (ROOT / 'docs').glob('*.png'):
        shutil.copy(png, tmp_path / 'docs' / png.name)
    return tmp_path


def test_a_summary_whose_command_is_not_its_report_s_is_refused(tmp_path):
    root = _copy_results(tmp_path)
    path = root / results.RESULTS / 'sweep-sim-harsh-rig-n20-seed1.json'
    doc = json.loads(path.read_text())
    doc['command'] = doc['command'].replace('--seed 1', '--seed 2')
    path.write_text(json.dumps(doc))
    with pytest.raises(results.ResultsError, match='seed 2 in the command, 1 in the report'):
        results.render(root)


def test_a_stale_page_is_found_and_rewritten(tmp_path, monkeypatch):
    root = _copy_results(tmp_path)
    good = results.render(root)
    assert '**18 (90 %)**' in good
    (root / results.PAGE).write_text(good.replace('**18 (90 %)**', '**19 (95 %)**'))
    monkeypatch.setattr(results, 'ROOT', root)
    assert results.main(['--check']) == 1
    assert results.main([]) == 0
    assert (root / results.PAGE).read_text() == good


def test_a_summary_the_index_does_not_name_still_gets_a_row(tmp_path):
    root = _copy_results(tmp_path)
    src = root / results.RESULTS / 'sweep-sim-planar-n8-seed3.json'
    shutil.copy(src, root / results.RESULTS / 'sweep-sim-planar-again.json')
    page = results.render(root)
    assert '## Other stored sweeps' in page
    assert '(results/sweep-sim-planar-again.json)' in page


def test_a_sweep_output_is_stored_without_its_runs_or_the_machine_s_paths(tmp_path):
    (tmp_path / results.RESULTS).mkdir(parents=True)
    doc = results.load_summaries(ROOT)['sweep-sim-planar-n8-seed3']
    report = dict(doc['report'], params_file='/somewhere/else/config/twoview_servo.yaml')
    out = tmp_path / 'sweep.json'
    out.write_text(json.dumps({'report': report, 'runs': [{'index': 0}]}))
    path = results.store(out, doc['command'], root=tmp_path)
    assert path.name == 'sweep-sim-planar-n8-seed3.json'
    stored = json.loads(path.read_text())
    assert 'runs' not in stored and stored['command'] == doc['command']
    assert stored['report'] == doc['report']
    with pytest.raises(results.ResultsError, match='scene'):
        results.store(out, doc['command'].replace('planar', 'general'), root=tmp_path)


def test_the_notes_name_the_summary_s_figures():
    f = results.fields(results.load_summaries(ROOT)['sweep-synthetic-mixed-n200-seed0'])
    assert (f['n'], f['ok'], f['converged'], f['false_verdicts']) == (200, 197, 192, 2)
    assert f['rate'] == '98.5' and f['end']['target_lost'] == 0
    assert results.num(0.0097 * 100) == '0.97' and results.num(26.45) == '26'


# ----------------------------------------------------------------------------------------------
# What the pages cite


def test_the_readme_is_short():
    n = len((ROOT / 'README.md').read_text().splitlines())
    assert n <= README_MAX_LINES, f'README.md has {n} lines: move detail to docs/'


@pytest.mark.parametrize('page', pages(), ids=page_ids())
def test_every_path_a_page_cites_exists(page):
    text = page.read_text()
    missing = sorted(p for p in cited_paths(text) if not resolves(page, p))
    assert not missing, f'{page.name} cites what is not there: {missing}'


@pytest.mark.parametrize('page', pages(), ids=page_ids())
def test_every_link_of_a_page_leads_somewhere(page):
    bad = []
    for target in LINK.findall(page.read_text()):
        if re.match(r'[a-z]+://', target):
            continue
        file, _, anchor = target.partition('#')
        dest = (page.parent / file) if file else page
        if not dest.exists():
            bad.append(target)
        elif anchor and dest.suffix == '.md' and anchor not in slugs(dest):
            bad.append(target)
    assert not bad, f'{page.name}: broken links {bad}'


def _defined(module: Path) -> set[str]:
    tree = ast.parse(module.read_text())
    names = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            for t in (node.targets if isinstance(node, ast.Assign) else [node.target]):
                names.update(n.id for n in ast.walk(t) if isinstance(n, ast.Name))
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names.update((a.asname or a.name).split('.')[0] for a in node.names)
    return names


def _module_exists(dotted: str) -> bool:
    """``core.pipeline.Pipeline``, ``twoview_servo_ros.experiments.feature_probe``: the longest
    prefix that is a module, and the name after it (at most one) defined in it."""
    parts = dotted.removeprefix('twoview_servo_ros.').split('.')
    for i in range(len(parts), 0, -1):
        base = PACKAGE.joinpath(*parts[:i])
        mod = base.with_suffix('.py') if base.with_suffix('.py').exists() else (
            base / '__init__.py' if (base / '__init__.py').exists() else None)
        if mod is None:
            continue
        rest = parts[i:]
        return not rest or (len(rest) == 1 and rest[0] in _defined(mod)) or (
            len(rest) == 2 and rest[0] in _defined(mod))  # a method: its class is there
    return False


@pytest.mark.parametrize('page', pages(), ids=page_ids())
def test_every_module_a_page_names_exists(page):
    names = {a or b for a, b in MODULE.findall(page.read_text())}
    names = {m for m in names if not FILE_NAME.search(m)}
    missing = sorted(m for m in names if not _module_exists(m))
    assert not missing, f'{page.name} names modules that are not there: {missing}'


@pytest.mark.parametrize('page', pages(), ids=page_ids())
def test_launch_commands_use_the_launch_files_arguments(page):
    text = page.read_text()
    every = {a.name for args in graph.LAUNCH_ARGUMENTS.values() for a in args}
    bad = []
    for block in [m.group(2) for m in FENCE.finditer(text)] + SPAN.findall(text):
        files = LAUNCH.findall(block)
        if files:
            known = {a.name for f in files for a in graph.LAUNCH_ARGUMENTS[f]}
            bad += [a for a in LAUNCH_ARG.findall(block) if a not in known]
        elif re.fullmatch(r'\w+:=\S+', block.strip()):  # a bare `name:=value`
            bad += [a for a in LAUNCH_ARG.findall(block) if a not in every]
    assert not bad, f'{page.name}: not launch arguments: {bad}'


@pytest.mark.parametrize('page', pages(), ids=page_ids())
def test_a_params_file_a_page_shows_loads(page):
    for lang, body in FENCE.findall(page.read_text()):
        if lang != 'yaml':
            continue
        doc = yaml.safe_load(body)
        if isinstance(doc, dict) and all(str(k).startswith('/') for k in doc):
            params.read_params_document(doc)  # ParamsError names what is wrong


# ----------------------------------------------------------------------------------------------
# What the code cites


def _sources() -> list[Path]:
    out = [ROOT / 'Makefile', ROOT / 'setup.py', ROOT / 'package.xml']
    for base in (PACKAGE, ROOT / 'test', ROOT / 'launch', ROOT / 'config'):
        out += [p for p in base.rglob('*') if p.suffix in ('.py', '.yaml', '.xml', '.urdf')
                and '__pycache__' not in p.parts]
    return out


def test_the_design_reference_is_the_package_s_own():
    old = 'DESIGN' + '.md'  # the team's reference outside the repository
    citing = [p.relative_to(ROOT).as_posix() for p in _sources() + pages()
              if old in p.read_text()]
    assert not citing, f'{citing} cite {old}: the design is docs/design.md'


def test_the_docs_pages_the_code_cites_exist():
    missing = set()
    for src in _sources():
        for cited in re.findall(r'docs/[\w./-]*\w', src.read_text()):
            if not (ROOT / cited).exists():
                missing.add(f'{src.relative_to(ROOT).as_posix()}: {cited}')
    assert not missing, sorted(missing)


def test_the_code_cites_no_readme_section():
    """The README is short now: analysis and figures live in docs/, so a comment that names
    a section of the README (its Results, its Limitations, a quoted title) is stale."""
    pattern = re.compile(r'README[,:]? *(?:"|Results|Limitations|section)')
    citing = sorted(f'{p.relative_to(ROOT).as_posix()}:{i}'
                    for p in _sources()
                    for i, line in enumerate(p.read_text().splitlines(), 1)
                    if pattern.search(line))
    assert not citing, citing
