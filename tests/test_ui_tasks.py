"""Background tasks: results, operator-facing errors and cancellation reach the GUI thread."""

from __future__ import annotations

import threading

from dresscapture.errors import LearningError
from ui.workers.tasks import Task


def test_result_and_progress_arrive_in_the_gui_thread(qtbot):
    gui = threading.get_ident()
    seen = []

    def work(report, cancel):
        for i in range(3):
            report(i / 3, f"step {i}")
        return 42

    task = Task("answer", work)
    task.progress.connect(lambda f, m: seen.append((f, m, threading.get_ident() == gui)))
    with qtbot.waitSignal(task.done, timeout=5000) as done:
        task.start()
    assert done.args == [42]
    qtbot.waitUntil(lambda: len(seen) == 3)
    assert [m for _, m, _ in seen] == ["step 0", "step 1", "step 2"]
    assert all(in_gui for *_, in_gui in seen)


def test_project_errors_keep_their_message_and_others_name_their_type(qtbot):
    def fails(report, cancel):
        raise LearningError("demonstration 3 has NaN samples; re-record it")

    task = Task("train", fails)
    with qtbot.waitSignal(task.failed, timeout=5000) as failed:
        task.start()
    assert failed.args == ["demonstration 3 has NaN samples; re-record it"]

    def bug(report, cancel):
        return {}["missing"]

    task = Task("bug", bug)
    with qtbot.waitSignal(task.failed, timeout=5000) as failed:
        task.start()
    assert failed.args[0].startswith("Unexpected KeyError")


def test_cancel_is_seen_by_the_work(qtbot):
    started = threading.Event()

    def slow(report, cancel):
        started.set()
        cancel.wait(10)
        return "not wanted"

    task = Task("slow", slow)
    with qtbot.waitSignal(task.cancelled, timeout=5000):
        task.start()
        started.wait(5)
        task.cancel()
    assert task.wait(5)
