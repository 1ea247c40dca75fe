"""The environment every process of a run gets: discovery, domain, logs, Fast DDS profiles.

Every run gets localhost-only discovery (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` plus the
loopback-only Fast DDS profile shipped in mtt_runtime), its own ``ROS_DOMAIN_ID`` unless the
user set one, and ``ROS_LOG_DIR`` inside the run folder.
"""

from __future__ import annotations

import os
import random
import sys
from pathlib import Path

from mtt_runtime.rejections import REJECTIONS_DIR_ENV
from mtt_bringup import blas_threads
from mtt_bringup.orchestration.description import TeamError, TeamRun, rejections_dir


def profile_path() -> str:
    """Path of the loopback-only Fast DDS profile (installed next to mtt_runtime)."""
    import mtt_runtime
    return str(Path(mtt_runtime.__file__).resolve().parent / 'fastdds_localhost.xml')


def pick_domain_id() -> int:
    """A ROS domain id for a new run: ``ROS_DOMAIN_ID`` if the user set one, else random 1..101."""
    env = os.environ.get('ROS_DOMAIN_ID')
    if env not in (None, ''):
        return int(env)
    return random.SystemRandom().randint(1, 101)


def run_environment(run: TeamRun, domain_id: int) -> dict:
    """The environment every process of the run uses (children inherit it)."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_LOG_DIR'] = str((run.out_dir / 'log').resolve())
    env.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', profile_path())
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env['PYTHONUNBUFFERED'] = '1'
    # a node's log lines reach its file as they are written, not when it exits
    env.setdefault('RCUTILS_LOGGING_BUFFERED_STREAM', '0')
    blas_threads.pin(env)  # many processes on few cores; and the same as the orchestrator's
    env[REJECTIONS_DIR_ENV] = str(rejections_dir(run))   # each node's rejected messages, at its exit
    env.update(run.extra_env)
    return env


def participant_profiles(env: dict, names: list, folder: Path) -> dict:
    """One Fast DDS profile per node, each with its own ``participantID``: ``{name: env update}``.

    Without an explicit id, Fast DDS picks a participant id (and its ports) by probing, and
    participants created at the same moment can pick the same one: the loser fails with
    ``open_and_lock_file failed`` on its shared-memory port and can stay unmatched. The
    profiles copy the run's profile (our loopback profile) and add the id; a profile the user
    set is kept as it is (empty result).
    """
    base = Path(env.get('FASTRTPS_DEFAULT_PROFILES_FILE', ''))
    if base != Path(profile_path()) or not base.is_file():
        return {}
    text = base.read_text(encoding='utf-8')
    if text.count('<rtps>') != 1:
        return {}
    folder.mkdir(parents=True, exist_ok=True)
    out = {}
    for pid, name in enumerate(names):
        path = folder / f"{name.strip('/').replace('/', '_')}.xml"
        path.write_text(text.replace('<rtps>', f'<rtps>\n        <participantID>{pid}</participantID>'),
                        encoding='utf-8')
        out[name] = {'FASTRTPS_DEFAULT_PROFILES_FILE': str(path.resolve())}
    return out


def check_rmw(env: dict) -> None:
    """Raise TeamError if ``env`` names an RMW implementation this install does not have.

    rcl would otherwise end the process with exit code 102 from inside ``rclpy.init`` (in-process,
    before any message of ours). Installed implementations are read from the ament indexes
    (``share/ament_index/resource_index/rmw_typesupport``) of the venv and of every prefix in
    ``env['AMENT_PREFIX_PATH']``; without any index nothing is checked.
    """
    name = env.get('RMW_IMPLEMENTATION')
    prefixes = [sys.prefix] + [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    indexes = [Path(p) / 'share' / 'ament_index' / 'resource_index' / 'rmw_typesupport' for p in prefixes]
    indexes = [i for i in indexes if i.is_dir()]
    if not name or not indexes:
        return
    installed = sorted({p.name for i in indexes for p in i.iterdir() if p.name != 'rmw_implementation'})
    if name not in installed:
        raise TeamError(f'RMW_IMPLEMENTATION: {name!r} is not installed here (installed: {", ".join(installed)})')

