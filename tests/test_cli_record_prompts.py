"""``record --backend real``'s questions at the terminal (the arms' part is in test_franka_cli)."""

from __future__ import annotations

import queue
import threading
import time

import pytest
from tqdm import tqdm

from dresscapture.cli.record import TerminalPrompts
from dresscapture.errors import BackendError

CLOSED = None


class Terminal:
    """A terminal the test types into: :meth:`type` adds a line (``CLOSED`` closes it); what
    the command prints is kept, and each printed question can answer itself with ``answers``."""

    def __init__(self, monkeypatch, answers: list[str | None] | None = None) -> None:
        self.typed: queue.Queue[str | None] = queue.Queue()
        self.printed: list[str] = []
        self.answers = list(answers or [])
        monkeypatch.setattr("sys.stdin", self)
        monkeypatch.setattr(tqdm, "write", self._write)

    def type(self, line: str | None) -> None:
        self.typed.put(line)

    def _write(self, text: str, file=None) -> None:
        self.printed.append(text)
        if self.answers:  # the operator answers only once the question is there
            self.type(self.answers.pop(0))

    def __iter__(self):
        while (line := self.typed.get()) is not CLOSED:
            yield line


@pytest.fixture
def terminal(monkeypatch):
    """Make the terminal with ``terminal(answers)``; each is closed after the test (which ends
    the prompts' reader thread)."""
    made: list[Terminal] = []

    def make(answers: list[str | None] | None = None) -> Terminal:
        made.append(Terminal(monkeypatch, answers))
        return made[-1]

    yield make
    for each in made:
        each.type(CLOSED)


def test_enter_answers_each_question_and_a_closed_terminal_is_a_clear_error(terminal):
    terminal = terminal(answers=["\n", CLOSED])
    prompts = TerminalPrompts()
    prompts.ask(None, "wrist", "hold the tool tip on the wrist")
    assert terminal.printed == ["hold the tool tip on the wrist, then press Enter"]
    with pytest.raises(BackendError, match=r"the terminal closed .* run it in a terminal"):
        prompts.ask(None, "elbow", "hold the tool tip on the elbow")
    with pytest.raises(BackendError, match="the terminal closed"):  # and stays closed
        prompts.ask(None, "shoulder", "hold the tool tip on the shoulder")


def test_an_enter_typed_before_the_question_does_not_answer_it(terminal):
    terminal = terminal(answers=["\n"])
    prompts = TerminalPrompts()
    prompts.ask(None, "wrist", "hold the tool tip on the wrist")
    # The demonstration ends by itself (the recording ended) while nobody typed; then the
    # operator presses Enter late, before the next question.
    prompts.until_done(None, "demonstrate", lambda wait: True)
    terminal.type("late\n")
    deadline = time.monotonic() + 30.0
    while prompts._lines.qsize() < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert prompts._lines.qsize() == 1  # the late Enter reached the prompts' reader
    # That Enter is thrown away: the next question takes the line typed after it.
    terminal.answers = ["answer\n"]
    prompts.ask(None, "elbow", "hold the tool tip on the elbow")
    assert terminal.printed[-1] == "hold the tool tip on the elbow, then press Enter"
    terminal.type("next\n")  # lines arrive in order: the answer was used if this comes first
    assert prompts._lines.get(timeout=30.0) == "next\n"


def test_the_demonstration_ends_at_enter_or_when_the_recording_ends(terminal):
    terminal = terminal(answers=["\n"])
    prompts = TerminalPrompts()
    waits = []
    prompts.until_done(None, "demonstrate", lambda wait: waits.append(wait) or False)
    assert terminal.printed == ["demonstrate; press Enter when done"] and waits
    # Nobody types: it ends when the recording does.
    ended = threading.Event()
    threading.Timer(0.2, ended.set).start()
    prompts.until_done(None, "demonstrate", lambda wait: ended.is_set())
    assert ended.is_set()
