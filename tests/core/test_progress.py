"""core.progress: a bar on a terminal, a few plain lines (no carriage returns) anywhere else."""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from mucaslam.core.progress import PlainProgress, is_terminal, progress_bar


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_long_loop_writes_a_line_per_quarter_and_one_at_the_end() -> None:
    out, clock = io.StringIO(), FakeClock()
    bar: PlainProgress[int] = PlainProgress(total=1000, desc="labels", unit="frame", file=out, clock=clock)
    with bar:
        for _ in range(1000):
            clock.now += 0.01  # 10 s in all
            bar.update(1)
    lines = out.getvalue().splitlines()
    assert len(lines) == 4
    assert [line.split()[1] for line in lines] == ["250/1000", "500/1000", "750/1000", "1000/1000"]
    assert "\r" not in out.getvalue()
    assert lines[-1].startswith("labels: 1000/1000 frame done in 10.0 s")


def test_a_short_loop_writes_only_its_final_line_and_disable_writes_nothing() -> None:
    out = io.StringIO()
    assert list(progress_bar(range(50), desc="quick", file=out)) == list(range(50))
    assert out.getvalue().splitlines() == [out.getvalue().splitlines()[0]]
    assert out.getvalue().startswith("quick: 50/50 it done in")
    silent = io.StringIO()
    with progress_bar(total=5, disable=True, file=silent) as bar:
        bar.update(5)
    assert silent.getvalue() == ""


def test_a_terminal_gets_the_tqdm_bar() -> None:
    tty = Tty()
    assert is_terminal(tty) and not is_terminal(io.StringIO())
    bar = progress_bar(range(3), desc="bar", file=tty)
    assert type(bar).__name__ == "tqdm"
    list(bar)
    assert "\r" in tty.getvalue()


def test_a_stage_off_a_terminal_logs_one_line_per_sequence(synth_test_root: Path, tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    from mucaslam.select.stage import SelectConfig, run

    run(SelectConfig(dataset=synth_test_root, out=tmp_path / "choices.parquet", stream=False))
    err = capsys.readouterr().err
    ours = [line for line in err.splitlines() if line.startswith("select seq")]
    finals = [line for line in ours if " 10/10 set done in " in line]
    assert [line.split(":")[0] for line in finals] == ["select seq1", "select seq2", "select seq3"], err
    # a loaded machine may take longer than QUIET_S per sequence: then at most 3 quarter lines come before each
    assert len(ours) <= 3 * 4, err
    assert "\r" not in err
