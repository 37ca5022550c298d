"""Progress reporting shared by the long-running steps (host).

One callback shape, ``progress(stage, i, n, info)``, built by `reporter` from:

* None: quiet;
* True: a `Display` on stderr (live bars on a terminal, a few plain lines otherwise);
* a `Display`: the same, configured (verbosity, stream, the options' step budgets);
* a ``logging.Logger``: one INFO line per call;
* any callable ``progress(stage, i, n, info)``: called as it is.

A `Display` turns the pipeline's events into one line (or one live bar) per stage:
the curve joins (when any), initial mesh, stage 1, stage 2, snap and polish, done; each
solve's ending is worded as the state it reached ("converged": optimistix's tolerances
were met; "step budget reached": the budget ran out, the mesh is still valid), not as
its enum code.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from typing import Any

__all__ = ["ProgressFn", "reporter", "Display", "describe_result", "STAGE_NAMES"]

ProgressFn = Callable[[str, int, int, dict], Any]

#: the display name of each stage event, in pipeline order
STAGE_NAMES = {
    "initial mesh": "initial mesh",
    "stage1": "stage 1 (size, shape)",
    "stage2": "stage 2 (+ curve fit)",
    "snap": "snap and polish",
}
_ORDER = list(STAGE_NAMES)

_RESULT_WORDS = {
    "successful": "converged",
    "max_steps_reached": "step budget reached",
    "nonlinear_max_steps_reached": "step budget reached",
    "nonlinear_divergence": "diverged",
    "failed": "failed",
    "invalid_mesh_rejected": "rejected (tangled mesh, start kept)",
}


def describe_result(code) -> str:
    """How a solve ended, in words: "converged", "step budget reached", ..."""
    code = getattr(code, "value", code)
    return _RESULT_WORDS.get(str(code), str(code))


def reporter(progress, label: str) -> ProgressFn:
    """A uniform ``progress(stage, i, n, info)`` for the step called ``label``."""
    if progress is None or progress is False:
        return lambda stage, i, n, info: None
    if progress is True:
        return Display.shared().bind(label)
    if isinstance(progress, Display):
        return progress.bind(label)
    if isinstance(progress, logging.Logger):
        logger = progress

        def log(stage, i, n, info):
            items = " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in info.items())
            logger.info("%s: %s %s", label, stage, items)

        return log
    if not callable(progress):
        raise TypeError(f"progress must be None, True, a Display, a callable or a logging.Logger, got {progress!r}")
    return progress


def _fmt(v: float) -> str:
    return f"{v:.3g}" if v == v else "-"


class _Stage:
    """What a stage has told so far."""

    def __init__(self, key: str, start: float):
        self.key, self.start = key, start
        self.solves, self.steps, self.results = 0, 0, []
        self.last: dict = {}
        self.evaluations = 0
        self.task = None
        self.pending = False  # opened ahead of its first event (a live bar while compiling)

    def summary(self, now: float) -> str:
        secs = f"{now - self.start:.1f} s"
        if self.key == "initial mesh":
            secs = f"{self.last.get('seconds', now - self.start):.1f} s"
            return f"{self.last.get('triangles', 0):,} triangles in the padded box  {secs}"
        words = [describe_result(r) for r in self.results]
        ended = words[0] if len(set(words)) == 1 else ", ".join(f"{words.count(w)} {w}" for w in dict.fromkeys(words))
        what = "1 solve" if self.solves == 1 else f"{self.solves} rounds"
        fs = "  ".join(f"{k} {_fmt(self.last[k])}" for k in ("f1", "f2", "f3") if k in self.last and (k != "f3" or self.last[k]))
        return f"{what}, {ended} ({self.steps} steps)  {fs}  {secs}"


class Display:
    """Progress for people: one line per stage, or one live bar per stage on a terminal.

    Args:
        stream: where to write (default: sys.stderr at the time of each write).
        verbosity: 0 quiet, 1 one line (or bar) per stage, 2 also a line per event.
        live: live bars (rich); None: when the stream is a terminal.
        options: the run's `Options`, for the bars' totals (step budget, rounds); optional.

    Use as a context manager (or call `close`) so that live bars stop on an error.
    """

    _current: Display | None = None

    def __init__(self, stream=None, verbosity: int = 1, live: bool | None = None, options=None):
        self._stream = stream
        self.verbosity = int(verbosity)
        out = self.stream
        self.live = bool(live if live is not None else getattr(out, "isatty", lambda: False)()) and self.verbosity > 0
        self._budget = options.solve.steps(options.polish.snap) if options is not None else None
        self._rounds = ({"stage1": 1, "stage2": options.stage2.max_rounds, "snap": max(1, options.polish.polish_rounds)}
                        if options is not None else {})
        self._stage: _Stage | None = None
        self._last_end = time.perf_counter()
        self._bars = None
        self.closed = False

    @property
    def stream(self):
        return self._stream if self._stream is not None else sys.stderr

    @classmethod
    def shared(cls) -> Display:
        """The display that ``progress=True`` reports to (a new one after the last closed)."""
        if cls._current is None or cls._current.closed:
            cls._current = cls()
        return cls._current

    def __enter__(self) -> Display:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def bind(self, label: str) -> ProgressFn:
        """``progress(stage, i, n, info)`` for the events of ``label`` ("initial mesh", "optimise")."""
        return lambda stage, i, n, info: self.event(label, stage, i, n, info)

    # ------------------------------------------------------------------ output

    def line(self, text: str) -> None:
        """One line of text (above the live bars, if any); nothing when quiet."""
        if self.verbosity <= 0:
            return
        if self._bars is not None:
            self._bars.console.print(text, markup=False, highlight=False, soft_wrap=True)
        else:
            print(text, file=self.stream, flush=True)

    def _start_bars(self):
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
        from rich.table import Column

        console = Console(file=self.stream, stderr=self._stream is None)
        self._bars = Progress(
            TextColumn("{task.description}", table_column=Column(width=22, no_wrap=True)),
            BarColumn(bar_width=30), TimeElapsedColumn(), TextColumn("{task.fields[detail]}"),
            console=console, transient=True,
        )
        self._bars.start()

    def close(self) -> None:
        """End the current stage and stop the live bars."""
        if self.closed:
            return
        self._end_stage(time.perf_counter(), opening=False)
        if self._bars is not None:
            self._bars.stop()
            self._bars = None
        self.closed = True

    # ------------------------------------------------------------------ events

    def event(self, label: str, stage: str, i: int, n: int, info: dict) -> None:
        """One pipeline event (see `reporter`)."""
        if self.closed:
            return
        now = time.perf_counter()
        if self.verbosity >= 2:
            items = " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in info.items())
            self.line(f"  {label}: {stage} {items}")
        key = "initial mesh" if label == "initial mesh" else stage
        if label == "initial mesh" and stage == "done":
            self._on(key, now).last = dict(info)
            self._end_stage(now)
        elif label == "initial mesh":
            self._on(key, now)
            self._advance(i / n if n else 0.0)
        elif stage == "joins":  # curve ends moved onto other curves, before any stage
            self.line(f"{'joins':<22} {info.get('text', '')}")
        elif stage in ("skipped", "rerun"):  # stage 2 skipped on a seeded start, or run after all
            if self._stage is not None:  # the stage before it ends; the next one opens its own bar
                self._end_stage(now, opening=False)
            word = "skipped: " if stage == "skipped" else ""
            self.line(f"{STAGE_NAMES.get(info.get('stage'), info.get('stage')):<22} {word}{info.get('text', '')}")
        elif stage == "done":
            self._end_stage(now, opening=False)
            self.line(f"{'done':<22} {info.get('triangles', 0):,} triangles, status {info.get('status', '?')}")
        elif stage in STAGE_NAMES:
            self._solve_event(self._on(key, now), info)

    def _solve_event(self, st: _Stage, info: dict) -> None:
        if "result" in info:  # the end of a solve
            st.solves += 1
            st.steps += int(info.get("steps", 0))
            st.results.append(info["result"])
            st.last = {k: info[k] for k in ("f1", "f2", "f3") if k in info}
            st.evaluations = 0
        elif "evaluations" in info:
            st.evaluations = int(info["evaluations"])
        within = min(st.evaluations / self._budget, 0.99) if self._budget else 0.0
        total = self._rounds.get(st.key)
        self._advance((st.solves + within) / total if total else None)

    def _on(self, key: str, now: float) -> _Stage:
        """The stage ``key``, ending the current one if it is another."""
        if self._stage is not None and self._stage.key != key:
            if self._stage.pending:  # that stage did not run (e.g. no curves: no stage 2)
                self._bars.remove_task(self._stage.task)
                self._stage = None
            else:
                self._end_stage(now)
        if self._stage is None:
            self._stage = _Stage(key, self._last_end)
            if self.live:
                if self._bars is None:
                    self._start_bars()
                self._stage.task = self._bars.add_task(STAGE_NAMES[key], total=None, detail="")
        self._stage.pending = False
        return self._stage

    def _advance(self, fraction: float | None) -> None:
        st = self._stage
        if st is None or st.task is None:
            return
        detail = f"round {st.solves + 1}" if st.key in ("stage2", "snap") else ""
        if fraction is None:
            self._bars.update(st.task, detail=detail)
        else:
            self._bars.update(st.task, total=1.0, completed=min(fraction, 1.0), detail=detail)

    def _end_stage(self, now: float, opening: bool = True) -> None:
        st, self._stage = self._stage, None
        if st is None:
            return
        if st.pending:
            self._bars.remove_task(st.task)
            return
        self._last_end = now
        text = st.summary(now)
        if st.task is not None:  # the bar gives way to the stage's line, printed above the bars
            self._bars.remove_task(st.task)
        self.line(f"{STAGE_NAMES[st.key]:<22} {text}")
        if st.task is None:
            return
        following = _ORDER.index(st.key) + 1
        if opening and following < len(_ORDER):  # the next stage's bar runs from now
            self._on(_ORDER[following], now).pending = True
