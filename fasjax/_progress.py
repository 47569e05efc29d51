"""Progress bars that tell the truth: they count units of work (trajectory-steps, iterations,
rollouts), and their rate and time left leave compilation out.

A :class:`Progress` starts in its "compiling" phase: the bar shows the work done but no rate
and no estimate, since the first unit of work includes XLA's compilation. When the first
unit is reported done, the bar's clock restarts from that moment and from the work done so
far, so that the rate and the time left are those of the computation alone. Call
:meth:`Progress.compiling` again before a new program compiles (another controller, say).
Every command makes its bars with :class:`Progress` and turns them off with ``--quiet``.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any

#: the bar's look while XLA compiles: no rate, no estimate
COMPILING_FORMAT = ("{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} "
                    "[{elapsed}, compiling{postfix}]")
#: one trajectory advanced by one RK4 step: the unit of the simulation bars
STEP_UNIT = "traj-step"


class Progress:
    """A progress bar on stderr over ``total`` units of work (see the module docstring).

    Thread-safe: :meth:`update` may be called from worker threads.
    """

    def __init__(self, total: float, *, desc: str, unit: str, enabled: bool = True,
                 initial: float = 0, unit_scale: bool = True, compiling: bool = True,
                 file: Any = None) -> None:
        from tqdm import tqdm

        self._lock = threading.Lock()
        self._compiling = compiling
        self.bar = tqdm(total=total, initial=initial, desc=desc, unit=unit,
                        unit_scale=unit_scale, disable=not enabled, file=file or sys.stderr,
                        dynamic_ncols=True, smoothing=0.0,
                        bar_format=COMPILING_FORMAT if compiling else None)

    @property
    def n(self) -> float:
        """The work done so far (units)."""
        return self.bar.n

    def compiling(self) -> None:
        """Enter the compiling phase: no rate and no estimate until the next unit is done."""
        with self._lock:
            self._compiling = True
            self.bar.bar_format = COMPILING_FORMAT
            self.bar.refresh()

    def _restart_clock(self) -> None:
        bar = self.bar
        now = getattr(bar, "_time", time.time)()
        bar.start_t = bar.last_print_t = now
        bar.initial = bar.last_print_n = bar.n
        bar.bar_format = None

    def update(self, n: float) -> None:
        """``n`` more units of work are done (the first after compiling restarts the
        clock)."""
        if n <= 0:
            return
        with self._lock:
            if self.bar.disable:
                return
            self.bar.update(n)
            if self._compiling:
                self._compiling = False
                self._restart_clock()
                self.bar.refresh()

    def set_to(self, n: float) -> None:
        """Set the work done to ``n`` units (a count read from elsewhere, e.g. the files of
        worker processes); a rise ends the compiling phase like :meth:`update`."""
        with self._lock:
            rise = n - self.bar.n
        if rise > 0:
            self.update(rise)

    def describe(self, text: str) -> None:
        """Show ``text`` after the counts (what is being computed now)."""
        with self._lock:
            self.bar.set_postfix_str(text)

    def write(self, message: str) -> None:
        """Print a line above the bar (or alone, when the bar is off and not quiet)."""
        self.bar.write(message, file=sys.stderr)

    def close(self) -> None:
        with self._lock:
            self.bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
