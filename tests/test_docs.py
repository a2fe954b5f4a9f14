"""The pages cannot go stale: every command of README.md and docs/*.md is run, every link resolved.

The convention of the pages (written down in docs/operations.md, "CI and tests"):

- A shell example is a fenced ``console`` block. A line starting with ``$ `` is a command (a
  line ending in a backslash continues it); the lines after it, up to the next command, are
  its expected standard output: trailing spaces and blank lines at either end are ignored,
  and a line ``...`` stands for any number of lines. A command with no lines after it must
  only succeed.
- Every command of a tested block is a ``gyro-errors`` command. It runs with the checkout's
  code (``python -m gyro_nodes.cli``: the installed ``gyro-errors`` would run the installed
  copy), in a temporary directory of its own, where the page's file blocks (a fenced block
  just below ``<!-- file: NAME -->``) are written first and ``bags/`` of the checkout is
  linked, so a command may read the sample bags and write anywhere.
- A block that cannot run here has the line ``*Not run by the doc test: REASON.*`` just above
  it, visible on the page; UNTESTED below is the list of those blocks, so that a new one is
  a decision, not a slip.
"""

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / 'README.md', ROOT / 'bags' / 'README.md', *sorted((ROOT / 'docs').glob('*.md'))]

#: (page, first command) of every block that the test does not run, and why not.
UNTESTED = {
    # Installs the project from PyPI into .venv (minutes, with the network); the demo
    # itself is run from its README block.
    ('README.md', 'bash scripts/demo.sh'),
    # Run the whole test suite, of which this test is a part.
    ('README.md', 'bash .ci/run'),
    ('docs/operations.md', 'bash .ci/run'),
    # Need the ros2 CLI (and launch_ros), which the PyPI wheels of this project do not have.
    (
        'docs/operations.md',
        'ros2 run gyro_nodes gyrostabilizer --ros-args --params-file '
        '<prefix>/share/gyro_nodes/config/suite.yaml',
    ),
    (
        'docs/operations.md',
        'ros2 launch gyro_nodes suite.launch.py namespace:=ship1 rate:=50.0 bag_path:=/tmp/run1',
    ),
    # A Dask cluster over several machines, with ports open to the network (tests/test_fleet.py
    # runs a scheduler and two workers on 127.0.0.1 instead).
    (
        'docs/fleet.md',
        'DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=1 dask scheduler --host 10.0.0.1 '
        '--port 8786',
    ),
    # Serve until stopped on a fixed port; need the ship's computer and an SSH login.
    (
        'docs/live.md',
        '<prefix>/lib/gyro_nodes/live_view --ros-args -p port:=8765 -p "allowed_topics:='
        "['/rivkin/*', '/roitenberg/*', '/estimator/*', '/diagnostics']\"",
    ),
    ('docs/live.md', 'ssh -N -L 8765:127.0.0.1:8765 ship'),
    # Rewrites the sample bags that other tests read (tests/test_sample_bags.py regenerates
    # one and compares it with the stored one).
    ('bags/README.md', 'scripts/make_sample_bags.sh # all three, into bags/'),
    # A ROS node playing in real time until the bag ends (tests/test_nodes_bag_player.py).
    (
        'bags/README.md',
        'bag_player --ros-args -p bag_path:=bags/harmonic -p rate:=10.0 -p publish_clock:=true',
    ),
    # Needs root and systemd, and installs a service on the machine.
    ('docs/operations.md', 'cp share/gyro_nodes/config/gyro_nodes.service /etc/systemd/system/'),
}

_FENCE = re.compile(r'^(?P<indent> *)```(?P<lang>[\w-]*)\s*$')
_UNTESTED = re.compile(r'^\s*\*Not run by the doc test: (?P<reason>\S.*)\.\*\s*$')
_FILE = re.compile(r'^\s*<!-- file: (?P<name>[\w.-]+) -->\s*$')
_HEADING = re.compile(r'^#{1,6} +(?P<title>.+?) *#*$')
_ANCHOR = re.compile(r'<a id="(?P<id>[^"]+)"></a>')
_LINK = re.compile(r'!?\[[^\]]*\]\((?P<target>[^)\s]+)\)')
_INLINE_CODE = re.compile(r'`[^`\n]*`')


def _rel(page):
    return page.relative_to(ROOT).as_posix()


def _blocks(page):
    """Fenced blocks of a page: dicts of page, line, lang, lines, untested, file."""
    lines = page.read_text(encoding='utf-8').split('\n')
    blocks = []
    i = 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        indent = len(m['indent'])
        start = i
        i += 1
        body = []
        while i < len(lines) and lines[i].strip() != '```':
            body.append(lines[i][indent:] if lines[i][:indent].strip() == '' else lines[i])
            i += 1
        assert i < len(lines), f'{_rel(page)}:{start + 1}: unclosed fence'
        i += 1
        before = next((ln for ln in reversed(lines[:start]) if ln.strip()), '')
        untested = _UNTESTED.match(before)
        file = _FILE.match(before)
        blocks.append(
            {
                'page': page,
                'line': start + 1,
                'lang': m['lang'],
                'lines': body,
                'untested': untested['reason'] if untested else None,
                'file': file['name'] if file else None,
            }
        )
    return blocks


def _commands(block):
    """(command, expected output lines) of a console block."""
    commands = []
    lines = iter(block['lines'])
    for line in lines:
        if line.startswith('$ '):
            command = line[2:]
            while command.endswith('\\'):
                command = command[:-1] + ' ' + next(lines).strip()
            commands.append((' '.join(command.split()), []))
        else:
            assert commands, (
                f'{_rel(block["page"])}:{block["line"]}: output before the first `$ ` command'
            )
            commands[-1][1].append(line)
    return commands


def _all_blocks():
    return [b for page in PAGES for b in _blocks(page)]


def _tested_console_blocks():
    return [b for b in _all_blocks() if b['lang'] == 'console' and b['untested'] is None]


def _trim(lines):
    lines = [ln.rstrip() for ln in lines]
    while lines and not lines[0]:
        lines.pop(0)
    while lines and not lines[-1]:
        lines.pop()
    return lines


def _matches(expected, actual):
    """Whether actual lines match expected ones, where a line '...' matches any lines."""
    if not expected:
        return not actual
    if expected[0] == '...':
        return any(_matches(expected[1:], actual[k:]) for k in range(len(actual) + 1))
    return bool(actual) and expected[0] == actual[0] and _matches(expected[1:], actual[1:])


def _slug(title):
    """The anchor GitHub gives a heading."""
    title = title.strip().lower()
    title = re.sub(r'[^\w\- ]', '', title)
    return title.replace(' ', '-')


def _prose(page, inline_code=False):
    """A page's text without its fenced blocks (and, unless asked, its inline code)."""
    out, fenced = [], False
    for line in page.read_text(encoding='utf-8').split('\n'):
        if _FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            out.append(line)
    text = '\n'.join(out)
    return text if inline_code else _INLINE_CODE.sub('', text)


def _anchors(page):
    text = _prose(page, inline_code=True)
    anchors = {_slug(m['title']) for ln in text.split('\n') if (m := _HEADING.match(ln))}
    return anchors | set(_ANCHOR.findall(text))


def test_readme_is_short():
    n = len((ROOT / 'README.md').read_text(encoding='utf-8').splitlines())
    assert n < 250, f'README.md has {n} lines; the reference belongs in docs/'


def test_the_untested_blocks_are_the_known_ones():
    found = set()
    for block in _all_blocks():
        if block['untested'] is None:
            continue
        assert block['lang'] == 'console', (
            f'{_rel(block["page"])}:{block["line"]}: only console blocks are marked untested'
        )
        found.add((_rel(block['page']), _commands(block)[0][0]))
    assert found == UNTESTED


def test_every_shell_example_is_a_console_block():
    """No shell example hides in a block the test does not read."""
    for block in _all_blocks():
        where = f'{_rel(block["page"])}:{block["line"]}'
        assert block['lang'] not in {'sh', 'bash', 'shell', 'zsh'}, (
            f'{where}: write shell examples as ```console blocks with `$ ` prompts'
        )
        if block['lang'] != 'console':
            assert not any(ln.startswith(('$ ', 'gyro-errors ')) for ln in block['lines']), (
                f'{where}: a command in a ```{block["lang"]} block'
            )
        else:
            assert _commands(block), f'{where}: a console block without a `$ ` command'
    for page in PAGES:
        for n, line in enumerate(page.read_text(encoding='utf-8').split('\n'), 1):
            assert not re.match(r'^ {4,}(\$ |gyro-errors |bash |python |ros2 )', line), (
                f'{_rel(page)}:{n}: an indented code block; use a ```console block'
            )


def test_links_resolve():
    for page in PAGES:
        for m in _LINK.finditer(_prose(page)):
            target = m['target']
            if re.match(r'[a-z]+:', target):
                continue
            path, _, anchor = target.partition('#')
            dest = (page.parent / path).resolve() if path else page
            assert dest.exists(), f'{_rel(page)}: link to {target}: no such file'
            if anchor:
                assert dest.suffix == '.md', f'{_rel(page)}: anchor {target} of a non-page'
                assert anchor in _anchors(dest), f'{_rel(page)}: link to {target}: no such heading'


# The pages show floats as the commands print them (4 to 6 digits).
@pytest.mark.numerics
@pytest.mark.parametrize(
    'block',
    _tested_console_blocks(),
    ids=lambda b: f'{_rel(b["page"])}:{b["line"]}',
)
def test_command_block(block, tmp_path):
    where = f'{_rel(block["page"])}:{block["line"]}'
    for other in _blocks(block['page']):
        if other['file']:
            (tmp_path / other['file']).write_text('\n'.join(other['lines']) + '\n')
    (tmp_path / 'bags').symlink_to(ROOT / 'bags')
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(p for p in [str(ROOT), env.get('PYTHONPATH', '')] if p)
    for command, expected in _commands(block):
        argv = shlex.split(command)
        assert argv[0] == 'gyro-errors', (
            f'{where}: {command!r}: only gyro-errors commands run here; mark the block '
            'untested with its reason if it cannot run'
        )
        run = subprocess.run(
            [sys.executable, '-m', 'gyro_nodes.cli', *argv[1:]],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert run.returncode == 0, f'{where}: {command!r} exited {run.returncode}:\n{run.stderr}'
        expected = _trim(expected)
        if expected:
            actual = _trim(run.stdout.split('\n'))
            assert _matches(expected, actual), (
                f'{where}: {command!r} printed\n' + '\n'.join(actual) + '\nnot as the page shows'
            )
