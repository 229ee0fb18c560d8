"""Starting the app: ``dresscapture gui [--backend sim|real] [--store DIR]``.

Nothing is built at import time: :func:`run` makes the ``QApplication``, styles it, opens the
main window and runs the event loop. Exceptions that reach the event loop (a bug in a slot) are
shown in the window and logged instead of killing the app or vanishing.
"""

from __future__ import annotations

import logging
import signal
import sys
from collections.abc import Sequence
from types import TracebackType

from PySide6 import QtCore, QtWidgets

from dresscapture.stopsignals import STOP_SIGNALS
from ui import style
from ui.main_window import AppConfig, MainWindow
from ui.workers.tasks import describe_error

_log = logging.getLogger(__name__)

#: The interpreter's thread switch interval while the app runs, s. With Python's default 5 ms a
#: busy thread (the twin's physics, the session writer) holds the interpreter lock for whole
#: slices while the render thread and the GUI thread queue behind it: measured here, the twin's
#: 640×480 frame took 0.9–1.1 s at 5 ms and 0.14–0.23 s at 1 ms, and the GUI thread's longest
#: wait fell from 55–126 ms to 16–37 ms.
SWITCH_INTERVAL_S = 0.001


def install_exception_hook(window: MainWindow) -> None:
    """Route uncaught exceptions of the GUI thread to the window's error banner."""

    def hook(kind: type[BaseException], error: BaseException, tb: TracebackType | None) -> None:
        _log.error("uncaught exception", exc_info=(kind, error, tb))
        if isinstance(error, KeyboardInterrupt):
            QtWidgets.QApplication.quit()
            return
        window.errors.show_error(describe_error(error))

    sys.excepthook = hook


def make_application(argv: Sequence[str] | None = None) -> QtWidgets.QApplication:
    """The app's ``QApplication`` (the existing one if there is one), styled."""
    existing = QtWidgets.QApplication.instance()
    app = existing if isinstance(existing, QtWidgets.QApplication) else None
    if app is None:
        app = QtWidgets.QApplication(list(argv or sys.argv[:1]))
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    app.setApplicationName("dresscapture")
    app.setOrganizationName("dresscapture")
    style.apply(app)
    return app


def run(config: AppConfig, argv: Sequence[str] | None = None) -> int:
    """Open the main window with ``config`` and run until it closes; returns the exit status."""
    app = make_application(argv)
    window = MainWindow(config)
    install_exception_hook(window)
    # Ctrl+C in the terminal, SIGTERM and SIGHUP (a closed terminal) close the window, and with
    # it finish any recording cleanly: only SIGKILL leaves a file that needs recovering.
    for signum in STOP_SIGNALS:
        signal.signal(signum, lambda *_: window.close())
    heartbeat = QtCore.QTimer()
    heartbeat.start(200)  # wakes the interpreter so the signal handlers run
    heartbeat.timeout.connect(lambda: None)
    window.show()
    window.start()
    status = app.exec()
    sys.excepthook = sys.__excepthook__
    return int(status)
