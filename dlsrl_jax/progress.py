"""What a run shows while it runs: its phases, a bar that moves inside intervals, compile-cache use.

A run's phases (loading, evaluating the base policy, compiling and training) are
printed above the bar, so a person sees what a long silent stretch is doing. The
training bar moves inside a training interval: the interval program, built with
progress ticks, calls `loop.report_progress` a few times per interval through a
host callback that reads the iteration counter only, so no number changes
(tests/test_loop.py). A phase line says how many programs came from the compile
cache and how many were compiled (dlsrl_jax/compile_cache.py).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

from tqdm.auto import tqdm

from dlsrl_jax import loop as loop_lib
from dlsrl_jax.compile_cache import compile_cache_use, describe_cache_since

# Host callbacks per training interval when a run shows its progress: the bar moves
# about every 1/20 of an interval (every ~1,000 env steps per agent at the cpu preset).
PROGRESS_TICKS = 20


class RunProgress:
    """The phase lines and the env-step bar of one run (a stack of agents).

    shown: print phases and draw the bars (training, and each evaluation's episodes); on_steps:
    called with the env steps per agent done so far, at the start, inside intervals and after
    each (an experiment's bar). Either makes the run's programs carry progress ticks (`ticks`).
    With neither (train.py --no-progress), the phases and one plain line per evaluation are
    printed, so a batch job's log says where the run is.
    """

    def __init__(self, shown: bool, on_steps: Callable[[int], None] | None = None):
        self.shown, self.on_steps = shown, on_steps
        self.lines = not shown and on_steps is None
        self.ticks = PROGRESS_TICKS if (shown or on_steps is not None) else 0
        self.bar = None
        self._evaluation_bar = None
        self._total, self._label = 0, ""
        self._started, self._cache = time.time(), compile_cache_use()

    def say(self, text: str) -> None:
        """A phase line, above the bar (stderr); a plain line when there is no bar (`lines`)."""
        if self.shown:
            tqdm.write(text, file=sys.stderr)
        elif self.lines:
            print(text, file=sys.stderr, flush=True)

    def phase_done(self, text: str) -> None:
        """A phase line with the time since the last one and the compile cache's use in it."""
        self.say(f"{text} ({time.time() - self._started:.0f} s; {describe_cache_since(self._cache)})")
        self._started, self._cache = time.time(), compile_cache_use()

    def evaluating(self, episodes_per_agent: int, num_agents: int, label: str, leave: bool = True) -> None:
        """A bar over the episodes of the evaluation that follows, all agents together, until
        `close_evaluation` (`leave`: the bar stays on screen after it); the evaluation program
        reports each agent's ended episodes per chunk."""
        if not self.shown:
            return
        total = episodes_per_agent * num_agents
        bar = tqdm(total=total, unit="episode", dynamic_ncols=True, desc=label, leave=leave)
        ended: dict[tuple[int, int], list[int]] = {}
        part_ended: dict[int, int] = {}  # part of a split evaluation -> its episodes ended, all agents

        def listen(chunk: int, episodes_ended: int, part: int = 0) -> None:
            counts = ended.setdefault((part, chunk), [])
            counts.append(episodes_ended)
            if len(counts) == num_agents:  # every agent has reported this chunk of this part
                part_ended[part] = sum(ended.pop((part, chunk)))
                # a split evaluation's padding episodes count as ended too: the bar stops at its total
                bar.update(max(0, min(total, sum(part_ended.values())) - bar.n))

        self._evaluation_bar = bar
        loop_lib.set_evaluation_listener(listen)

    def close_evaluation(self) -> None:
        loop_lib.set_evaluation_listener(None)
        if self._evaluation_bar is not None:
            self._evaluation_bar.close()
            self._evaluation_bar = None

    def start_training(self, total: int, done: int, steps_per_iteration: int, label: str) -> None:
        """The bar over `total` env steps per agent, `done` of them already; ticks go to it."""
        self._total, self._label = total, label
        self.bar = tqdm(total=total, initial=done, unit="step", disable=not self.shown, dynamic_ncols=True, desc=label)
        self._report(done)
        if total > done:
            self.say(
                "training: the first interval compiles the training program (minutes on a CPU); "
                f"the bar moves every ~1/{PROGRESS_TICKS} interval, each interval ends with an evaluation"
            )
        loop_lib.set_progress_listener(lambda it: self._report(it * steps_per_iteration))

    def _report(self, steps: int) -> None:
        self.bar.update(max(0, steps - self.bar.n))
        if self.on_steps is not None:
            self.on_steps(steps)

    def interval_done(self, steps: int, **postfix) -> None:
        """After an interval and its evaluation: the bar at `steps` per agent, with the interval's
        rate and success (a plain line when there is no bar)."""
        self._report(steps)
        self.bar.set_postfix(**postfix)
        if self.lines:
            shown = ", ".join(f"{k} {v}" for k, v in postfix.items())
            print(
                f"{self._label}: {steps:,} of {self._total:,} env steps per agent; {shown}", file=sys.stderr, flush=True
            )

    def close(self) -> None:
        self.close_evaluation()
        loop_lib.set_progress_listener(None)
        if self.bar is not None:
            self.bar.close()
