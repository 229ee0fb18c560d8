"""A study's unit of work: a task named by its full parameter key, and its result.

A :class:`Task` is a function (``"module:function"``), JSON parameters and the tasks whose
results it takes as inputs. Its :attr:`Task.key` hashes all of that, recursively through the
inputs' keys, with the software and cache versions: two tasks with the same key compute the same
result, which is what lets a killed study resume from its cache and lets any executor run any
task. A task function must therefore be a pure function of its parameters and inputs: every
random draw comes from a seed in its parameters (:func:`derive_seed`), and it runs with one
BLAS/OpenMP thread (:func:`execute`), so no result depends on the process, the machine's core
count or the order in which workers finish.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from dresscapture import __version__

#: Bumped when a change to the study code changes what a cached result means.
CACHE_VERSION = 2  # 2: the GP policy's kernel with each demonstration's own term


def canonical_json(value: Any) -> str:
    """JSON with sorted keys and no whitespace: the same text for the same value."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def derive_seed(seed: int, *labels: Any) -> int:
    """A seed in ``[1, 2**31)`` for one draw of a study, from its seed and JSON labels.

    Pure: the same labels give the same seed on every machine and in every process, and a
    subset of a study's tasks (fewer trials) keeps the seeds the full study gives them.
    """
    digest = hashlib.sha256(canonical_json([int(seed), *labels]).encode()).digest()
    return 1 + int.from_bytes(digest[:4], "big") % (2**31 - 1)


@dataclass(frozen=True)
class TaskResult:
    """What a task produced.

    Attributes
    ----------
    row : dict
        JSON values: the task's measurements (a trial's row, a training's facts).
    blob : bytes
        Optional binary output for the tasks that take this one as input (a policy file, a
        recorded demonstration), as an ``.npz`` without pickle.
    seconds : float
        Wall-clock time the task took where it ran (informative only; not in the key).
    """

    row: dict[str, Any]
    blob: bytes = b""
    seconds: float = 0.0


@dataclass(frozen=True, eq=False)
class Task:
    """One unit of work (see the module docstring).

    Attributes
    ----------
    fn : str
        ``"package.module:function"``; the function is called as ``fn(params, inputs)`` with the
        results of ``needs`` in order and returns ``(row, blob)``.
    params : mapping
        JSON parameters.
    needs : tuple of Task
        Tasks whose results are this one's inputs.
    label : str
        What the progress bar shows while it runs.
    """

    fn: str
    params: Mapping[str, Any]
    needs: tuple[Task, ...] = ()
    label: str = ""
    key: str = field(init=False)

    def __post_init__(self) -> None:
        body = {
            "fn": self.fn,
            "params": self.params,
            "needs": [n.key for n in self.needs],
            "cache_version": CACHE_VERSION,
            "software_version": __version__,
        }
        object.__setattr__(self, "key", hashlib.sha256(canonical_json(body).encode()).hexdigest())


def all_tasks(tasks: Sequence[Task]) -> list[Task]:
    """``tasks`` and everything they need, each once, every task after its needs."""
    out: list[Task] = []
    seen: set[str] = set()

    def visit(task: Task) -> None:
        if task.key in seen:
            return
        for need in task.needs:
            visit(need)
        seen.add(task.key)
        out.append(task)

    for task in tasks:
        visit(task)
    return out


def resolve(fn: str) -> Callable[[dict[str, Any], list[TaskResult]], tuple[dict[str, Any], bytes]]:
    """The function a task names."""
    module, _, name = fn.partition(":")
    function: Callable[[dict[str, Any], list[TaskResult]], tuple[dict[str, Any], bytes]] = getattr(
        importlib.import_module(module), name
    )
    return function


def execute(fn: str, params: dict[str, Any], inputs: list[TaskResult]) -> TaskResult:
    """Run one task here, with one BLAS/OpenMP thread (what every executor's workers call)."""
    from threadpoolctl import threadpool_limits

    start = time.perf_counter()
    with threadpool_limits(limits=1):
        row, blob = resolve(fn)(params, inputs)
    return TaskResult(row=row, blob=blob, seconds=time.perf_counter() - start)
