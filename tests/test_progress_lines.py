"""Progress output when stderr is not a terminal: plain lines a log file can hold."""

import io

from pipeline.jobs import Progress
from pipeline.progress_bars import attach_bars


def test_plain_lines_when_the_stream_is_not_a_terminal():
    stream, progress = io.StringIO(), Progress()
    attach_bars(progress, stream)
    progress.start("render", total=40)
    progress.message("render", "frame f0000")
    for k in range(40):
        progress.advance("render", cached=k < 4)
    progress.finish("render")
    text = stream.getvalue()
    lines = text.splitlines()
    assert "\r" not in text  # no bar redraws in a log file
    assert "render: started, 40 item(s)" in lines[0]
    assert "render: frame f0000" in lines[1]
    assert any("render: 4/40 (10 %)" in line for line in lines)
    assert "4 cached" in lines[-1] and "render: done (40/40 (100 %)" in lines[-1]
    # one line per 10 % (plus start, message and end), not one per item
    assert 10 <= len(lines) <= 14


def test_a_terminal_gets_tqdm_bars(monkeypatch):
    stream, progress = io.StringIO(), Progress()
    monkeypatch.setattr(stream, "isatty", lambda: True, raising=False)
    attach_bars(progress, stream)
    progress.start("compress", total=3)
    for _ in range(3):
        progress.advance("compress")
    progress.finish("compress")
    assert "compress" in stream.getvalue() and "3/3" in stream.getvalue()
    assert "started," not in stream.getvalue()
