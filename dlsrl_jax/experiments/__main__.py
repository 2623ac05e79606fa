"""`python -m dlsrl_jax.experiments NAME --scale=...`: see dlsrl_jax/experiments/cli.py."""

import sys

from dlsrl_jax import host_devices

# two CPU devices per core, for the evaluations (--eval-devices); only for the command, not for
# in-process calls of cli.main (tests, notebooks), whose JAX may not have started yet
host_devices.request_cpu_devices()

from dlsrl_jax.experiments.cli import main  # noqa: E402

sys.exit(main())
