"""World crash: the world node killed (SIGKILL) mid-run, process per node, as a user runs it.

``start_team.py`` (n = 3, recording) is started, and once 3 steps are done the world's
process (``pids.json``) is killed. The world owns the lockstep clock, so the run cannot go on
without it. Checked:

* the orchestrator notices the death and ends the run: exit code 1 and a message naming the
  world, the signal and the steps done, and no traceback;
* the recording is finished: the mcap reader reads it without ``--recover`` (summary and
  footer in place, every message decoded through its schema), and it holds the steps the world
  published before the kill;
* no process of the run and no Fast DDS shared-memory file of the run is left.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from mtt_msgs_py import topics

ROOT = Path(__file__).resolve().parents[2]
TIMEOUT_S = 240
N, STEPS, KILL_AT = 3, 30, 3


def _progress(folder: Path) -> int:
    try:
        return int((folder / 'progress').read_text().strip() or 0)
    except (OSError, ValueError):
        return 0


def _processes_naming(marker: str) -> list:
    """PIDs of live processes whose command line mentions ``marker`` (the run folder)."""
    out = []
    for pid in filter(str.isdigit, os.listdir('/proc')):
        try:
            cmd = Path(f'/proc/{pid}/cmdline').read_bytes().replace(b'\0', b' ').decode(errors='replace')
        except OSError:
            continue
        if marker in cmd and int(pid) != os.getpid():
            out.append(int(pid))
    return out


def test_a_killed_world_ends_the_run_with_a_finished_recording_and_nothing_left(domain_id, make_scenario, tmp_path,
                                                                               leaked_shm):
    import yaml
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    cfg = tmp_path / 'scenario.yaml'
    cfg.write_text(yaml.safe_dump(make_scenario([]).to_dict()))
    out, mcap_path = tmp_path / 'team', tmp_path / 'run.mcap'
    shm_before = set(os.listdir('/dev/shm'))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    proc = subprocess.Popen([sys.executable, str(ROOT / 'scripts' / 'start_team.py'), '--robots', str(N),
                             '--steps', str(STEPS), '--config', str(cfg), '--record', str(mcap_path),
                             '--out', str(out), '--quiet'],
                            cwd=str(ROOT), env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + TIMEOUT_S
        while _progress(out) < KILL_AT and proc.poll() is None and time.monotonic() < end:
            time.sleep(0.01)
        assert proc.poll() is None, proc.communicate()
        world = json.loads((out / 'pids.json').read_text())['world']
        os.kill(world, signal.SIGKILL)
        killed_at, done = time.monotonic(), _progress(out)
        stdout, stderr = proc.communicate(timeout=TIMEOUT_S)
        took = time.monotonic() - killed_at
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 1, stdout + stderr
    assert 'Traceback' not in stderr, stderr
    assert f'start_team: the world was killed by SIGKILL after {done} of {STEPS} steps' in stderr, stderr
    assert not (out / 'summary.json').exists()
    # nothing of the run is left: no process, no Fast DDS segment nobody holds
    assert _processes_naming(str(out)) == []
    leaked = leaked_shm(shm_before)
    assert not leaked, leaked
    # the recording is finished: read as it is, with its summary, every message decoded
    counts: dict = {}
    with open(mcap_path, 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_summary() is not None
        for _, channel, _, _ in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts[topics.CLOCK] >= done and counts[topics.TRUTH] >= done
    for i in range(N):
        assert counts[topics.measurements_topic(i)] >= done
        assert counts[topics.estimate_topic(i)] >= done
    print(f'world killed after {done} steps; start_team ended {took:.1f} s later; recorded {sum(counts.values())} '
          f'messages')
