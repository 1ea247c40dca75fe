"""ProgressBar (tqdm): the rate without what came before the first unit of work, one final line, quiet off a terminal."""

import io

import pytest

from mtt_bringup.progress import ProgressBar


@pytest.fixture
def clock(monkeypatch):
    """tqdm's clock, set by the test: ``clock[0]`` seconds."""
    import tqdm.std
    now = [0.0]
    monkeypatch.setattr(tqdm.std, 'time', lambda: now[0])
    return now


def _last_line(out: io.StringIO) -> str:
    return out.getvalue().split('\r')[-1]


def test_the_rate_starts_at_the_first_unit_done_and_the_last_line_is_written_once(clock):
    out = io.StringIO()
    bar = ProgressBar(10, enabled=True, stream=out)
    bar(0, 10)                       # the orchestrators report 0 steps at start-up
    assert '0/10' in _last_line(out)
    clock[0] = 100.0                 # 100 s of start-up before the first step is done
    bar(1, 10)
    assert '1/10' in _last_line(out) and '?step/s' in _last_line(out)   # one report: no rate
    for done in range(2, 11):
        clock[0] += 0.5              # 2 steps/s from then on
        bar(done, 10)
    bar(10, 10)                      # the orchestrator reports the end once more
    assert _last_line(out).startswith('100%') and '10/10 [00:04<00:00,  2.00step/s]' in _last_line(out)
    assert _last_line(out).endswith('\n') and out.getvalue().count('\n') == 1


def test_a_run_done_within_one_report_ends_without_a_made_up_rate(clock):
    out = io.StringIO()
    bar = ProgressBar(5, enabled=True, stream=out)
    bar(0, 5)
    bar(5, 5)
    assert '5/5 [00:00<?, ?step/s]' in _last_line(out) and out.getvalue().count('\n') == 1


def test_reused_work_does_not_count_in_the_rate_and_a_note_follows_it(clock):
    out = io.StringIO()
    bar = ProgressBar(8, unit='run', enabled=True, stream=out)
    bar(4, 8, '0 failed')            # a sweep's cells found from an earlier run
    clock[0] = 3.0
    bar(5, 8, '1 failed')            # one run in 3 s
    assert '5/8 [00:03<00:09,  3.00s/run, 1 failed]' in _last_line(out)
    bar.close()                      # interrupted: the bar stays where it was
    bar.close()
    bar(6, 8)
    assert out.getvalue().count('\n') == 1 and '5/8' in _last_line(out)


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_bar_is_drawn_only_on_a_terminal_unless_told():
    out = io.StringIO()
    bar = ProgressBar(3, stream=out)     # not a terminal
    assert bar.enabled is False
    bar(1, 3)
    bar(3, 3)
    assert out.getvalue() == ''
    assert ProgressBar(3, enabled=False, stream=_Terminal()).enabled is False
    term = _Terminal()
    bar = ProgressBar(3, stream=term)
    assert bar.enabled is True
    bar(3, 3)
    assert '3/3' in term.getvalue()
