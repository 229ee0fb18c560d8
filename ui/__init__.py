"""The dresscapture desktop app (PySide6 + pyqtgraph).

A view over the core: widgets observe core objects through Qt signals and call the same functions
the CLI calls. It holds no robot, learning or storage logic of its own.
"""
