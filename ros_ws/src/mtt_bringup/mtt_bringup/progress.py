"""The commands' progress bar (tqdm): a team run's steps, a sweep's runs."""

from __future__ import annotations

import sys
from typing import Optional

from tqdm import tqdm


class _Bar(tqdm):
    # no monitor thread: the orchestrator forks its nodes, and the bar is redrawn at every report
    monitor_interval = 0


class ProgressBar:
    """A tqdm bar on stderr, fed ``(done, total)`` reports: work done and its rate.

    The rate counts from the first report with work done, so what comes before it (a team's
    start-up: processes, discovery, the ready barrier, reported as 0 steps done; a sweep's cells
    reused from an earlier run) does not lower it: for a team it is the stepping rate, as in the
    summary's wall time. The bar is closed at the first report of all work done, however often that
    is reported. Drawn only when the stream is a terminal, unless ``enabled`` says otherwise.

    Parameters
    ----------
    total : int
        The work of the run (steps, cells).
    unit : str, optional
        What one unit of work is called (default ``'step'``).
    enabled : bool, optional
        Draw the bar; default: only when ``stream`` is a terminal.
    stream : file, optional
        Where to draw (default ``sys.stderr``).
    """

    def __init__(self, total: int, unit: str = 'step', enabled: Optional[bool] = None, stream=None) -> None:
        stream = sys.stderr if stream is None else stream
        #: Whether the bar is drawn.
        self.enabled = bool(stream.isatty()) if enabled is None else bool(enabled)
        # smoothing=0: the rate is the mean since the clock started, not a moving average
        self._bar = _Bar(total=total, unit=unit, file=stream, disable=not self.enabled, smoothing=0,
                         dynamic_ncols=True)
        self._timed = False

    def __call__(self, done: int, total: int, note: str = '') -> None:
        """Report ``done`` of ``total`` units; ``note`` is shown after the rate (e.g. failures)."""
        bar = self._bar
        if bar.disable:
            return
        if note:
            bar.set_postfix_str(note, refresh=False)
        if not self._timed and done > 0:
            # the clock starts here, with the work done so far as the bar's initial count
            bar.reset(total)
            bar.initial = bar.last_print_n = done
            self._timed = True
        elif total != bar.total:
            bar.total = total
        bar.n = done
        if done >= total:
            bar.close()          # draws the last line once, and ends it
        else:
            bar.refresh()

    def close(self) -> None:
        """Close the bar where it is (an interrupted run; idempotent)."""
        self._bar.close()


__all__ = ['ProgressBar']
