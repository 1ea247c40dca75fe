"""How the orchestrator stops nodes that do not stop: their threads named, their stacks dumped."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from mtt_bringup.orchestration import Child, catches_signal, stop_children, thread_states, world_finished
from mtt_runtime.node_main import STACK_DUMP_SIGNAL

#: A node stand-in whose main thread is stuck in a system call: a stop request (SIGINT) is
#: noted by StopSignal but never acted on, as in a node stuck inside the middleware.
STUCK = '''
import os
from mtt_runtime.node_main import StopSignal
stop = StopSignal()
read_end, _ = os.pipe()

def stuck_in_a_system_call():
    os.read(read_end, 1)

print('ready', flush=True)
stuck_in_a_system_call()
'''

#: A process that ignores SIGINT and has no handler for the stack-dump signal.
DEAF = '''
import signal, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
print('ready', flush=True)
time.sleep(120)
'''


def _start(code: str, tmp_path: Path, name: str) -> Child:
    log = tmp_path / f'{name}.log'
    with open(log, 'w') as fh:
        proc = subprocess.Popen([sys.executable, '-c', code], stdout=fh, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)
    deadline = time.monotonic() + 30
    while 'ready' not in log.read_text() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert 'ready' in log.read_text(), log.read_text()
    return Child(name, proc, log)


def test_a_stuck_node_is_named_with_its_threads_and_dumps_its_stacks_before_sigterm(tmp_path, capsys):
    child = _start(STUCK, tmp_path, 'stuck')
    try:
        assert catches_signal(child.proc.pid, STACK_DUMP_SIGNAL)
        stop_children([child], grace_s=1.5)
    finally:
        if child.proc.poll() is None:
            child.proc.kill()
    err = capsys.readouterr().err
    assert 'stuck (pid' in err and 'did not stop on SIGINT; its threads: python' in err, err
    assert 'sending SIGTERM' in err and 'sending SIGKILL' not in err, err
    assert 'pipe' in err, err   # the kernel function the main thread waits in (a pipe read)
    log = child.log.read_text()
    # the dump names the frame the main thread was stuck in, and comes before the SIGTERM's report
    dump = log.index('stuck_in_a_system_call')
    assert dump < log.index('stop requested earlier'), log
    assert child.proc.returncode is not None


def test_a_process_without_the_dump_handler_is_not_sent_the_dump_signal(tmp_path, capsys):
    child = _start(DEAF, tmp_path, 'deaf')
    try:
        assert not catches_signal(child.proc.pid, STACK_DUMP_SIGNAL)
        stop_children([child], grace_s=1.0)
    finally:
        if child.proc.poll() is None:
            child.proc.kill()
    # SIGUSR1's default action would have ended it with -SIGUSR1 before the SIGTERM
    assert child.proc.returncode == -signal.SIGTERM
    assert 'deaf (pid' in capsys.readouterr().err


def test_thread_states_of_a_live_and_a_finished_process():
    mine = [entry.rsplit(' ', 2) for entry in thread_states(os.getpid())]
    assert mine and all(len(entry) == 3 for entry in mine)
    assert 'R' in [state for _, state, _ in mine]   # the thread reading them is running
    proc = subprocess.Popen([sys.executable, '-c', 'pass'])
    proc.wait()
    assert thread_states(proc.pid) == []
    assert not catches_signal(proc.pid, STACK_DUMP_SIGNAL)


def test_a_world_that_finished_its_steps_and_summary_counts_as_finished(tmp_path):
    progress, summary = tmp_path / 'progress', tmp_path / 'summary.json'
    assert not world_finished(progress, summary, 20)            # nothing yet
    progress.write_text('20')
    assert not world_finished(progress, summary, 20)            # no summary
    summary.write_text('{}')
    assert world_finished(progress, summary, 20)
    progress.write_text('19')
    assert not world_finished(progress, summary, 20)            # a step short
