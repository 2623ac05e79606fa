"""train.py's main on the toy task, in a process of its own.

Executed in a subprocess by tests/test_interrupt.py, which sends it Ctrl-C
(SIGINT) while it compiles and trains. Arguments: train.py's flags.
"""

from __future__ import annotations

import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE)]  # this checkout's train.py and dlsrl_jax, then the tests

from test_loop_toyenv import shared_env, shared_policy  # noqa: E402

import envs  # noqa: E402
import train  # noqa: E402

if __name__ == "__main__":
    envs.make = lambda name: shared_env()
    train.load_base_policy = lambda cfg: shared_policy()
    sys.exit(train.main(sys.argv[1:]))
