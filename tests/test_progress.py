"""Progress bars: the rate and the time left leave compilation out (a clock under the test's
control), the counts are units of work, and --quiet turns every bar off."""

import io

import pytest

from fasjax._progress import Progress


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def _bar(total, **kw):
    clock = Clock()
    p = Progress(total, desc="test", unit="traj-step", file=io.StringIO(), **kw)
    p.bar._time = clock
    p.bar.start_t = p.bar.last_print_t = clock.t
    p.bar.mininterval = 0.0
    p.bar.miniters = 0
    return p, clock


def _rate_and_left(p):
    d = p.bar.format_dict
    rate = (d["n"] - d["initial"]) / d["elapsed"]
    return rate, (d["total"] - d["n"]) / rate


def test_the_clock_starts_after_compiling():
    p, clock = _bar(100)
    clock.t += 60.0  # compiling: a minute without any finished work
    p.update(10)  # the first block: compilation and its own work
    assert p.bar.initial == 10 and p.bar.format_dict["elapsed"] == 0
    clock.t += 1.0
    p.update(10)
    rate, left = _rate_and_left(p)
    # 10 units in 1 s after the compile: 10 units/s and 8 s left for the 80 still to do
    # (counting the compile minute would give 20 / 61 s and four minutes left)
    assert rate == pytest.approx(10.0) and left == pytest.approx(8.0)
    p.compiling()  # another program compiles: no estimate until its first unit is done
    assert "compiling" in p.bar.bar_format
    clock.t += 30.0
    p.update(20)
    clock.t += 2.0
    p.update(20)
    assert _rate_and_left(p) == (pytest.approx(10.0), pytest.approx(4.0))
    p.close()


def test_set_to_counts_work_read_from_elsewhere():
    p, clock = _bar(1000, initial=200)  # 200 units finished by an earlier run
    p.set_to(200)
    assert p.n == 200 and "compiling" in p.bar.bar_format
    clock.t += 5.0
    p.set_to(300)
    clock.t += 1.0
    p.set_to(450)
    assert p.n == 450 and _rate_and_left(p)[0] == pytest.approx(150.0)
    p.set_to(400)  # a count never goes back
    assert p.n == 450
    p.close()


def test_a_disabled_bar_prints_nothing():
    out = io.StringIO()
    p = Progress(10, desc="quiet", unit="iteration", enabled=False, file=out)
    p.update(3)
    p.describe("compiling")
    p.close()
    assert out.getvalue() == ""


@pytest.mark.parametrize("command", ["reproduce", "sweep", "tune", "compare", "falsify"])
def test_every_command_takes_quiet(command):
    from fasjax.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    options = {s for a in sub.choices[command]._actions for s in a.option_strings}
    assert "--quiet" in options
