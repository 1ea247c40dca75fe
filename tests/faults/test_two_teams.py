"""Two teams at once on one machine, each on its own ROS domain, give the summaries they give alone.

Team A runs in-process (this process, main thread), team B process per node (its orchestrator
in a thread); n = 3, 30 steps, one sensor degradation each, so each base station decides and
changes the graph. The seeds and degradations differ, so the two runs differ, and a message
that crossed from one domain to the other would change a result. "Alone" is the headless
engine: a ROS run alone equals it to 1e-9 (``tests/test_ros_team.py``), so only the two
concurrent ROS runs are started here.

Team A is held before its ready barrier until every node of team B is started, then at each
step it reports until team B has done as many: it trails team B, so the two lockstep teams
step at the same time. Checked: at least three of A's progress reports found both teams
between their first and last step. A reports its progress once a spin slice (50 ms), and a
fast machine does several of these steps in one, so the reports are fewer than the steps. Both start discovery, create shared-memory segments and run
Fast DDS's clean-up (team B, before and after) while the other is alive.

Checked for each team: its summary equals its headless run, key by key, to 1e-9 (the per-step
OSPA and cardinality, each decision with its status, edges, weights and epochs, the final
graph, the means), except the wall-time fields and the fields only a ROS run has (``runner``
and the rejection counts, which must be zero).
"""

from __future__ import annotations

import random
import threading
import time
from pathlib import Path

from mtt_bringup.engine import HeadlessTeam
from mtt_bringup.orchestration import InProcessTeam, TeamRun, run_team

N, STEPS, TIMEOUT_S = 3, 30, 180
#: (layout, seed, degradation (step, robot)) of each team; each decision adds the edge 0-2.
TEAMS = {'A': ('in-process', 4, (6, 0)), 'B': ('process-per-node', 6, (8, 2))}
#: Fields that are not the run's result: wall times, and what only a ROS run reports.
WALL_TIME_KEYS = {'wall_s', 'solve_s', 'formation_s', 'incumbent_s'}
ROS_ONLY_KEYS = {'runner', 'rejected_messages', 'rejected_total', 'first_step_unix'}
#: Longest hold of team A before its ready barrier while team B starts [s] (below its start timeout).
START_HOLD_S = 100.0
#: Longest hold of team A at a step while team B catches up [s] (below the step timeout).
HOLD_S = 50.0


def _progress(folder: Path) -> int:
    try:
        return int((folder / 'progress').read_text().strip() or 0)
    except (OSError, ValueError):
        return 0


def _differences(a, b, path: str = '', tol: float = 1e-9) -> list:
    """Where ``a`` and ``b`` (JSON-like) differ: numbers beyond ``tol``, anything else at all."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f'{path}/{k}: only in one' for k in sorted(set(a) ^ set(b))]
        for k in sorted(set(a) & set(b)):
            out += _differences(a[k], b[k], f'{path}/{k}', tol)
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f'{path}: {len(a)} against {len(b)} items']
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _differences(x, y, f'{path}[{i}]', tol)]
    numbers = (int, float)
    if isinstance(a, numbers) and isinstance(b, numbers) and not isinstance(a, bool) and not isinstance(b, bool):
        return [] if abs(a - b) <= tol else [f'{path}: {a!r} against {b!r}']
    return [] if a == b else [f'{path}: {a!r} against {b!r}']


def _result(summary: dict) -> dict:
    """``summary`` without the wall-time and ROS-only fields, at any depth."""
    if isinstance(summary, dict):
        return {k: _result(v) for k, v in summary.items() if k not in WALL_TIME_KEYS | ROS_ONLY_KEYS}
    if isinstance(summary, list):
        return [_result(v) for v in summary]
    return summary


def test_the_comparison_sees_a_changed_number_and_ignores_wall_times():
    a = {'wall_s': 1.0, 'per_step': [{'ospa': [0.5, 1.0]}], 'reconfigurations': [{'solve_s': 0.1, 'added': [[0, 2]]}]}
    b = {'wall_s': 9.0, 'per_step': [{'ospa': [0.5, 1.0 + 2e-9]}], 'reconfigurations': [{'solve_s': 7.0, 'added': [[0, 2]]}]}
    assert _differences(_result(a), _result(b)) == ['/per_step[0]/ospa[1]: 1.0 against 1.000000002']
    b['per_step'][0]['ospa'][1] = 1.0 + 5e-10
    b['reconfigurations'][0]['added'] = [[0, 1]]
    assert _differences(_result(a), _result(b)) == ['/reconfigurations[0]/added[0][1]: 2 against 1']


def test_two_teams_on_two_domains_at_once_give_the_summaries_they_give_alone(domain_id, make_scenario, tmp_path):
    other = random.SystemRandom().choice([d for d in range(1, 102) if d != domain_id])
    runs = {}
    for (name, (layout, seed, event)), domain in zip(TEAMS.items(), (domain_id, other)):
        runs[name] = TeamRun(scenario=make_scenario([event]), robots=N, steps=STEPS, seed=seed, strategy='greedy',
                             layout=layout, out_dir=tmp_path / name, domain_id=domain, log_level='error',
                             start_timeout_s=START_HOLD_S + 60.0)
    b_dir = runs['B'].out_dir
    b_steps: list = []          # (time, steps done) as team B's orchestrator reports them
    b_out: dict = {}

    def run_b() -> None:
        try:
            b_out['summary'] = run_team(runs['B'], progress=lambda done, total: b_steps.append((time.monotonic(), done)),
                                        timeout_s=TIMEOUT_S)
        except BaseException as exc:  # noqa: BLE001 - re-raised in the test's thread
            b_out['error'] = exc

    thread_b = threading.Thread(target=run_b, daemon=True)
    thread_b.start()
    # the references while team B starts
    alone = {name: HeadlessTeam(run.scenario, N, run.seed, strategy=run.strategy).run(STEPS).summary
             for name, run in runs.items()}
    a_steps: list = []          # (steps done by A, steps done by B at that moment)

    def trail_b(done: int, total: int) -> None:
        """Hold team A (its spin): before its barrier until team B's nodes are all started
        (``pids.json``), then at each step until team B has done at least as many."""
        if done == 0:
            end = time.monotonic() + START_HOLD_S
            while not (b_dir / 'pids.json').exists() and thread_b.is_alive() and time.monotonic() < end:
                time.sleep(0.01)
        end = time.monotonic() + HOLD_S
        while done >= 1 and _progress(b_dir) < done and thread_b.is_alive() and time.monotonic() < end:
            time.sleep(0.002)
        a_steps.append((done, _progress(b_dir)))

    try:
        with InProcessTeam(runs['A']) as team:
            summary_a = team.run(progress=trail_b, timeout_s=TIMEOUT_S)
    finally:
        thread_b.join(TIMEOUT_S)
    assert not thread_b.is_alive(), 'team B did not finish'
    if 'error' in b_out:
        raise b_out['error']
    summary_b = b_out['summary']

    # the teams stepped at the same time
    concurrent = [a for a, b in a_steps if 1 <= a < STEPS and 1 <= b < STEPS]
    assert len(concurrent) >= 3, (a_steps, b_steps)
    assert summary_a['runner'] == 'ros-in-process' and summary_b['runner'] == 'ros-process-per-node'
    for name, summary in (('A', summary_a), ('B', summary_b)):
        assert summary['lockstep_kept'], (name, summary['late_steps'], summary['lost_packet_steps'])
        assert summary['rejected_total'] == 0, (name, summary['rejected_messages'])
        assert [r['epoch'] for r in summary['reconfigurations']] == [1], name   # the station decided
        diff = _differences(_result(summary), _result(alone[name]))
        assert not diff, (name, diff[:10])
    assert _differences(_result(alone['A']), _result(alone['B']))        # the two runs are not the same run
