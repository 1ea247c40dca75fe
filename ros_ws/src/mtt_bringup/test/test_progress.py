"""ProgressBar: the stepping rate without the start-up, and one final line."""

import io

from mtt_bringup.cli import ProgressBar


def test_the_rate_starts_at_the_first_update_and_the_last_line_is_written_once():
    t = [0.0]
    out = io.StringIO()
    bar = ProgressBar(10, enabled=True, stream=out, clock=lambda: t[0])
    bar(0, 10)                       # the orchestrators report 0 steps at start-up
    assert out.getvalue().endswith('0/10 steps, -- steps/s')
    t[0] = 100.0                     # 100 s of start-up before the first step is done
    bar(1, 10)
    assert out.getvalue().endswith('1/10 steps, -- steps/s')
    for done in range(2, 11):
        t[0] += 0.5                  # 2 steps/s from then on
        bar(done, 10)
    bar(10, 10)                      # the orchestrator reports the end once more
    lines = out.getvalue().split('\r')
    assert lines[-1] == '[' + '#' * 30 + '] 10/10 steps, 2.0 steps/s\n'
    assert out.getvalue().count('\n') == 1


def test_a_disabled_bar_writes_nothing():
    out = io.StringIO()
    bar = ProgressBar(3, enabled=False, stream=out)
    bar(1, 3)
    bar(3, 3)
    assert out.getvalue() == ''
    assert ProgressBar(3, stream=out).enabled is False      # not a terminal


def test_a_run_done_within_one_report_ends_without_a_made_up_rate():
    out = io.StringIO()
    bar = ProgressBar(5, enabled=True, stream=out, clock=lambda: 1.0)
    bar(0, 5)
    bar(5, 5)
    assert out.getvalue().split('\r')[-1] == '[' + '#' * 30 + '] 5/5 steps\n'
