"""``gyro-errors fleet``: a fleet's bags on Dask (issue 21).

A fleet of 13 generated bags of 3 ships (different rolls and days; two with a new roll
stream mid-run, i.e. a new ``roll/params`` record; one corrupted; one too short for the
identification) runs on a ``LocalCluster`` of 2 worker processes; its table is compared row
by row with ``gyro-errors replay --json`` and ``identify --json`` of each bag. Then a worker
is killed (SIGKILL) under a task, a rerun with one new bag, and the same run through
``--scheduler`` on a separately started ``dask scheduler`` and two ``dask worker``
processes on 127.0.0.1.

Cost: about 125 s of wall time on the shared 2-core machine (load 4-6; the module is one
xdist group): 13 identifications of 3000 samples, K = 1, in the fleet and again for the
reference (70 s of the wall time), 4 replays of the fleet at 0.1-0.3 s a bag and one of a
30-minute bag, two cluster start-ups of 2-6 s (the module's LocalCluster and the separate
scheduler with its two workers). The bags are 300 s at 10 Hz (40 dominant periods of 7.5 s, the
identification's minimum being 20), and one of 20 s (refused: 2.7 periods).
"""

import contextlib
import csv
import html
import io
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from gyro_nodes import __version__
from gyro_nodes.cli import main as cli_main
from gyro_nodes.core.roll import RollGenerator, RollProcess
from gyro_nodes.fleet import FleetOptions, expand_inputs, open_client, run_fleet
from gyro_nodes.fleet.table import read_table
from gyro_nodes.offline.records import DEFAULT_T0_NS, write_roll_bag

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group('fleet')]

RATE_HZ = 10.0
DURATION_S = 300.0
DAY_NS = 86_400 * 1_000_000_000
SHIPS = ('/aurora', '/borealis', '/cassiopeia')
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _roll(i):
    """A different roll for each bag: variance, damping and frequency (periods 6.3-9 s)."""
    return RollProcess.from_params(form='angle', variance=0.01 + 0.005 * i,
                                   mu=0.08 + 0.01 * (i % 4), lam=0.7 + 0.03 * (i % 5))


def _changed_bag(path, ns, t0_ns, seed):
    """A roll bag whose generator started a new stream with new parameters halfway: a second
    ``roll/params`` record at the new stream's first sample (as tests/test_replay.py's
    two-stream bags; the replay restarts the instruments there with the new theory). The
    variance changes by 20 % only, so that the record stays stationary enough for the
    identification (which refuses halves whose variances differ by more than 1.5 times)."""
    from std_msgs.msg import String

    from gyro_nodes.pipeline import roll_info_json
    from msgs_util import BagWriter, roll_to_imu_batch, serialize_message

    n = int(RATE_HZ * DURATION_S) // 2
    dt_ns = int(1e9 / RATE_HZ)
    first = _roll(seed % 10)
    rolls = (first, RollProcess.from_params(form='angle', variance=1.2 * first.variance,
                                            mu=0.12, lam=0.8))
    with BagWriter(path, fsync=False) as bag:
        bag.add_topic(f'{ns}/roll/imu', 'sensor_msgs/msg/Imu')
        bag.add_topic(f'{ns}/roll/params', 'std_msgs/msg/String')
        for epoch, roll in enumerate(rolls):
            t0 = t0_ns + epoch * n * dt_ns
            gen = RollGenerator(roll, 1 / RATE_HZ, np.random.default_rng(seed * 10 + epoch))
            _, x, angle = gen.next_measured(n)
            t = t0 + np.arange(n, dtype=np.int64) * dt_ns
            text = roll_info_json(roll, RATE_HZ, seed, epoch, t0, 'base_link', False,
                                  f'{ns}/roll_generator')
            bag.write(f'{ns}/roll/params', serialize_message(String(data=text)), t0)
            bag.write_many([(f'{ns}/roll/imu', t, roll_to_imu_batch(t, angle, x[:, 1],
                                                                    'base_link'))])


@pytest.fixture(scope='module')
def fleet(tmp_path_factory):
    """``(good, corrupt, refused, extra)``: 11 bags that give rows, a corrupted one, one too
    short to identify, and a 14th bag for the incremental rerun."""
    d = tmp_path_factory.mktemp('fleet')
    good = []
    for i in range(9):
        ns = SHIPS[i % 3]
        path = d / f'{ns[1:]}_day{i // 3}'
        write_roll_bag(path, _roll(i), RATE_HZ, DURATION_S, seed=100 + i,
                       t0_ns=DEFAULT_T0_NS + (i // 3) * DAY_NS, namespace=ns)
        good.append(str(path))
    for j, ns in enumerate(SHIPS[:2]):
        path = d / f'{ns[1:]}_day3_changed'
        _changed_bag(path, ns, DEFAULT_T0_NS + 3 * DAY_NS, seed=20 + j)
        good.append(str(path))
    corrupt = d / 'cassiopeia_day3_corrupt'
    shutil.copytree(good[2], corrupt)
    mcap = next(corrupt.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) * 2 // 3])     # a recorder killed mid-file: no summary
    refused = d / 'cassiopeia_day4_short'
    write_roll_bag(refused, _roll(3), RATE_HZ, 20.0, seed=7,
                   t0_ns=DEFAULT_T0_NS + 4 * DAY_NS, namespace=SHIPS[2])
    extra = d / 'aurora_day5'
    write_roll_bag(extra, _roll(5), RATE_HZ, DURATION_S, seed=55,
                   t0_ns=DEFAULT_T0_NS + 5 * DAY_NS, namespace=SHIPS[0])
    return good, str(corrupt), str(refused), str(extra)


@pytest.fixture(scope='module')
def client():
    with open_client(workers=2) as c:
        yield c


def _cli_json(argv):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert cli_main(argv) == 0
    return json.loads(buf.getvalue())


def _close(a, b):
    """Equal, or floats within 1e-12 relative (the same code on the same samples: the last
    digits only, should a BLAS kernel differ between the worker and this process)."""
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-300)
    return a == b


MEASURED = ('samples', 'rejected', 'restarts', 'mean', 'std', 'variance', 'ci95_variance_low',
            'ci95_variance_high', 'n_eff', 'theory_mean', 'theory_std', 'std_ratio',
            'theory_source', 'predicted_std', 'predicted_std_ci95_low',
            'predicted_std_ci95_high', 'level', 'batches', 'batch_s', 'sampled_theory_std')


@pytest.fixture(scope='module')
def identified_run(fleet, client, tmp_path_factory):
    good, corrupt, refused, _ = fleet
    out = tmp_path_factory.mktemp('out') / 'fleet'
    opts = FleetOptions(replay=True, identify=True, max_components=1)
    return run_fleet(good + [corrupt, refused], out, opts, client=client, stream=None)


# Not marked numerics: both sides run the same code on the same BLAS (one thread; the worker
# inherits the environment, OPENBLAS_CORETYPE included), so another kernel moves both alike.
def test_table_equals_replay_and_identify_json(fleet, identified_run, tmp_path):
    good, corrupt, refused, _ = fleet
    res = identified_run
    assert (res.inputs, res.done, res.failed, res.skipped) == (13, 11, 2, 0)
    rows = read_table(res.out)
    assert rows == res.rows or len(rows) == len(res.rows)
    ok = [r for r in rows if r['status'] == 'ok']
    assert {r['input'] for r in ok} == set(good)
    assert {r['ship'] for r in ok} == set(SHIPS)
    for bag in good:
        mine = {(r['ship'], r['model'], r['channel']): r for r in ok if r['input'] == bag}
        rep = _cli_json(['replay', bag, '--out', str(tmp_path / os.path.basename(bag)),
                         '--json'])
        with threadpool_limits(limits=1, user_api='blas'):     # as the task runs it
            ident = _cli_json(['identify', bag, '--json', '--max-components', '1'])
        ns = '/' + os.path.basename(bag).split('_')[0]
        assert len(mine) == 8                         # the four instruments' channels
        for name, summ in rep['summaries'].items():
            model, channel = name.split('/')[-2:]
            row = mine[(ns, model, channel)]
            for k in MEASURED:
                assert _close(row[k], summ.get(k)), (bag, name, k, row[k], summ.get(k))
            assert json.loads(row['replay_params']) == rep['params']
            pred = ident['predicted'][model][channel]
            for k in ('mean', 'std', 'std_ci95_low', 'std_ci95_high'):
                assert _close(row[f'ident_predicted_{k}'], pred[k]), (bag, name, k)
            assert row['ident_K'] == ident['K'] == 1
            assert _close(row['ident_variance'], ident['variance'])
        assert len(rep['summaries']) == 8
        for (_, model, channel), row in mine.items():
            # a std without an interval is marked beside it, and so is a std of a channel
            # the sampling does not resolve (replay's sampling_note), and only those
            short = row['std'] is not None and row['ci95_variance_low'] is None
            note = rep['summaries'][f'{ns[1:]}/{model}/{channel}']['sampling_note']
            want = ([f'no 95% interval: record too short for this channel (needs 10 batches '
                     f'of {row["batch_s"]:.0f} s, has {row["batches"]})'] if short else [])
            want += [note] if note else []
            assert row['measured_note'] == ('; '.join(want) or None), row
        r0 = next(iter(mine.values()))
        assert r0['version'] == __version__ and len(r0['content_hash']) == 64
        assert json.loads(r0['params'])['identify'] is True
        assert r0['t_end_ns'] > r0['t_start_ns'] and r0['span_s'] > 290
    # 300 s is shorter than 10 batches of the slow channels (the compass's deviation)
    # and longer than those of the fast ones: both kinds are in the table
    notes = {r['measured_note'] is None for r in ok}
    assert notes == {True, False}
    changed = [r for r in ok if r['input'].endswith('_changed')]
    # the new stream halfway: fresh statistics from its first sample, the second half only
    assert len(changed) == 16 and all(r['samples'] == 1500 for r in changed)
    errors = {r['input']: r for r in rows if r['status'] == 'error'}
    assert set(errors) == {corrupt, refused}
    assert errors[corrupt]['stage'] == 'read' or errors[corrupt]['stage'] == 'replay'
    assert 'corrupt:' in errors[corrupt]['reason'] and 'is corrupted' in errors[corrupt]['reason']
    assert errors[refused]['stage'] == 'identify'
    assert errors[refused]['reason'].startswith("refused: record = 'too_short'")
    assert all(e['error_kind'] == 'input' for e in errors.values())
    with open(os.path.join(res.out, 'fleet.csv'), encoding='utf-8', newline='') as f:
        copy = list(csv.DictReader(f))
    assert len(copy) == len(rows)
    assert all(float(c['std']) == r['std'] for c, r in zip(copy, rows) if r['std'] is not None)
    with open(os.path.join(res.out, 'index.html'), encoding='utf-8') as f:
        page = f.read()
    assert page.count('<img src="data:image/png;base64,') == 3
    assert 'too_short' in page


def _processing_pid(client, prefix, pids, deadline_s=20.0):
    """The pid of the worker that is running the task whose key starts with ``prefix``,
    polled until it runs."""
    t_end = time.monotonic() + deadline_s
    while time.monotonic() < t_end:
        for addr, keys in client.processing().items():
            if any(str(k).startswith(prefix) for k in keys):
                return pids[addr]
        time.sleep(0.01)
    raise AssertionError(f'{prefix}... never ran')


@pytest.fixture(scope='module')
def killed_run(fleet, client, tmp_path_factory):
    """The replay of the fleet, with one long bag first whose worker is SIGKILLed while it
    replays it (36 000 samples, about 1 s; the others take 0.1-0.3 s)."""
    good, corrupt, refused, _ = fleet
    d = tmp_path_factory.mktemp('long')
    slow = str(d / 'borealis_long')
    write_roll_bag(slow, _roll(1), 20.0, 1800.0, seed=9, t0_ns=DEFAULT_T0_NS - DAY_NS,
                   namespace=SHIPS[1])
    inputs = [slow] + good + [corrupt, refused]
    killed = {}

    def on_result(client, res):
        if killed:
            return
        pids = client.run(os.getpid)
        pid = _processing_pid(client, 'fleet-0-', pids)
        os.kill(pid, signal.SIGKILL)
        killed['pid'] = pid

    out = tmp_path_factory.mktemp('out') / 'killed'
    res = run_fleet(inputs, out, FleetOptions(replay=True), client=client, stream=None,
                    on_result=on_result)
    return res, killed['pid'], slow, inputs


def test_a_killed_worker_has_its_task_rerun(killed_run):
    res, pid, slow, inputs = killed_run
    # the long bag's task, and any the scheduler had queued on that worker beside it
    assert slow in res.reran and set(res.reran) <= set(inputs)
    assert (res.inputs, res.done, res.failed) == (14, 13, 1)      # the corrupt bag
    ok = [r for r in res.rows if r['status'] == 'ok']
    assert {r['input'] for r in ok} == set(inputs) - {inputs[-2]}
    slow_rows = [r for r in ok if r['input'] == slow]
    assert len(slow_rows) == 8 and all(r['worker_pid'] != pid for r in slow_rows)
    assert all(r['samples'] == 36_000 for r in slow_rows)


def test_rerun_does_only_the_new_bag(fleet, killed_run, client, tmp_path):
    good, corrupt, refused, extra = fleet
    res, _, slow, inputs = killed_run
    out = tmp_path / 'again'
    shutil.copytree(res.out, out)
    listing = tmp_path / 'bags.txt'
    listing.write_text('# the fleet, one bag a line\n' + '\n'.join(inputs + [extra]) + '\n')
    again = run_fleet([str(listing)], out, FleetOptions(replay=True), client=client,
                      stream=None)
    assert (again.inputs, again.done, again.skipped, again.failed) == (15, 1, 14, 0)
    rows = read_table(out)
    assert len(rows) == len(res.rows) + 8
    assert {r['input'] for r in rows} == set(inputs) | {extra}
    # other parameters are another run: nothing skipped
    other = run_fleet([extra], out, FleetOptions(replay=True, models=['gyrostabilizer']),
                      client=client, stream=None)
    assert (other.done, other.skipped) == (1, 0)
    assert len(read_table(out)) == len(rows) + 2


def test_expand_inputs(fleet, tmp_path):
    good, _, _, extra = fleet
    d = os.path.dirname(good[0])
    listing = tmp_path / 'l.txt'
    listing.write_text(f'{extra}\n\n# a comment\n')
    got = expand_inputs([os.path.join(d, 'aurora_day*'), good[0], '@' + str(listing)])
    aurora = sorted(p for p in good + [extra] if os.path.basename(p).startswith('aurora_day'))
    assert len(aurora) == 5 and got == aurora            # each once, in the glob's order
    nothing = os.path.join(d, 'nothing_*')
    assert expand_inputs([nothing]) == [nothing]         # its task says so in an error row


def _free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


@pytest.fixture
def cluster():
    """A ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, killed after."""
    dask = os.path.join(os.path.dirname(sys.executable), 'dask')
    port = _free_port()
    env = {**os.environ, 'PYTHONPATH': REPO + os.pathsep + os.environ.get('PYTHONPATH', ''),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
           'DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES': '1'}
    addr = f'tcp://127.0.0.1:{port}'
    procs = [subprocess.Popen([dask, 'scheduler', '--host', '127.0.0.1', '--port', str(port),
                               '--dashboard-address', f'127.0.0.1:{_free_port()}'],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen(
                [dask, 'worker', addr, '--host', '127.0.0.1', '--nthreads', '1',
                 '--nworkers', '1', '--no-dashboard', '--no-nanny'], cwd=REPO, env=env,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(addr, timeout=60) as c:
            c.wait_for_workers(2, timeout=60)
        yield addr
    finally:
        for p in reversed(procs):
            p.kill()
            p.wait(timeout=30)


def _by_channel(rows):
    """``{(input, ship, model, channel): row without the task's pid and time}``."""
    return {(r['input'], r['ship'], r['model'], r['channel']):
            {k: v for k, v in r.items() if k not in ('worker_pid', 'task_s')} for r in rows}


def test_the_same_run_through_a_scheduler(killed_run, cluster, tmp_path, capsys):
    res, _, _, inputs = killed_run
    out = tmp_path / 'remote'
    assert cli_main(['fleet', *inputs, '--out', str(out), '--replay', '--scheduler', cluster,
                     '--quiet']) == 3
    text = capsys.readouterr().out
    assert '14 input(s): 13 done, 0 skipped' in text and 'time: ' in text
    assert 'error: ' + inputs[-2] in text
    got, want = _by_channel(read_table(out)), _by_channel(res.rows)
    assert set(got) == set(want)
    for key, row in got.items():
        diff = {k: (v, want[key][k]) for k, v in row.items() if v != want[key][k]}
        assert not diff, (key, diff)


def test_an_fsspec_url_gives_the_rows_of_its_local_copy(fleet):
    """A bag given by URL (fsspec's in-memory file system here, in this process: the task run
    without Dask) is copied in blocks and gives the rows of the same bag on disk, with the
    same content hash."""
    import fsspec

    from gyro_nodes.fleet import content_hash
    from gyro_nodes.fleet.task import run_input

    good = fleet[0][0]
    fs = fsspec.filesystem('memory')
    fs.put(good, '/fleet/bag', recursive=True)
    try:
        url = 'memory:///fleet/bag'
        assert expand_inputs(['memory:///fleet/b*']) == [url]
        assert content_hash(url) == content_hash(good)
        opts = FleetOptions(replay=True, models=['gyrostabilizer']).task_options()
        remote, local = run_input(url, opts), run_input(good, opts)
        assert remote['ok'] and len(remote['rows']) == 2
        for a, b in zip(remote['rows'], local['rows'], strict=True):
            diff = {k for k in a if a[k] != b[k]} - {'input', 'task_s'}
            assert not diff and a['input'] == url
    finally:
        fs.rm('/fleet', recursive=True)


def test_recorded_statistics_are_the_last_published(fleet, tmp_path):
    """Without --replay or --identify, the rows are the bag's own estimator statistics (here a
    replay's bag: the last message of each /estimator topic holds the final summary's
    fields, tests/test_replay.py); a bag without them is an error row that says so. In
    process, without Dask (the task alone)."""
    from gyro_nodes.fleet.task import run_input
    from gyro_nodes.pipeline import STAT_FIELDS
    from gyro_nodes.pipeline.identified import PREDICTED_FIELDS

    good = fleet[0][1]
    rep = _cli_json(['replay', good, '--out', str(tmp_path / 'rep'), '--json'])
    opts = FleetOptions().task_options()
    res = run_input(str(tmp_path / 'rep'), opts)
    assert res['ok'] and len(res['rows']) == 8
    for row in res['rows']:
        assert row['ship'] == '/borealis' and row['measured_source'] == 'recorded'
        summ = rep['summaries'][f'borealis/{row["model"]}/{row["channel"]}']
        # the predicted_* of replay --json come from its theory (replay_theory: the declared
        # roll's theory std), which the estimator does not publish (nan for a declared roll)
        for k in (set(STAT_FIELDS) & set(MEASURED)) - set(PREDICTED_FIELDS):
            assert _close(row[k], summ[k]), (row['channel'], k)
        # the fields the statistics topics do not carry come from /diagnostics, whose
        # values are floats to 9 significant digits (msgs_util.diagnostics): 5e-9 relative
        assert row['batches'] == summ['batches']
        for k in ('batch_s', 'sampled_theory_std'):
            if summ[k] is None or math.isnan(summ[k]):
                assert row[k] is None, (row['channel'], k)
            else:
                assert math.isclose(row[k], summ[k], rel_tol=5e-9), (row['channel'], k)
        short = row['std'] is not None and row['ci95_variance_low'] is None
        assert (row['measured_note'] is not None) == (short or bool(summ['sampling_note']))
    assert any(row['measured_note'] for row in res['rows'])
    bare = run_input(good, opts)
    assert not bare['ok'] and bare['rows'][0]['stage'] == 'recorded'
    assert 'has no estimator statistics' in bare['rows'][0]['reason']


def test_report_pages_of_the_inputs(fleet, tmp_path):
    """``--report``: each input's page (``gyro-errors report`` of the replay's bag, its roll
    read from the input), linked from the fleet's page. In process, without Dask."""
    from gyro_nodes.fleet.page import write_index
    from gyro_nodes.fleet.task import run_input

    good = fleet[0][0]
    opts = FleetOptions(replay=True, models=['gyrostabilizer'], report=True).task_options()
    opts['report_dir'] = str(tmp_path / 'reports')
    res = run_input(good, opts)
    page = res['rows'][0]['report_page']
    name = f'aurora_day0-{res["content_hash"][:12]}'
    assert res['ok'] and page == str(tmp_path / 'reports' / name / 'index.html')
    with open(page, encoding='utf-8') as f:
        assert 'gyrostabilizer' in f.read()
    with open(write_index(str(tmp_path), res['rows']), encoding='utf-8') as f:
        text = f.read()
    assert f'href="reports/{name}/index.html"' in text
    # the too-short channels' stds are marked on the page as in the table
    notes = [r['measured_note'] for r in res['rows'] if r['measured_note']]
    assert notes and all(html.escape(n) in text for n in notes)


def test_a_scheduler_not_reached_is_one_line(tmp_path, capsys):
    import dask

    port = _free_port()                      # nothing listens there
    with dask.config.set({'distributed.comm.timeouts.connect': '2s'}):
        assert cli_main(['fleet', 'x', '--out', str(tmp_path / 'o'), '--scheduler',
                         f'tcp://127.0.0.1:{port}']) == 2
    err = capsys.readouterr().err
    assert err.startswith(f'gyro-errors: fleet (scheduler tcp://127.0.0.1:{port}): ')
    assert 'Timed out' in err and 'Traceback' not in err
