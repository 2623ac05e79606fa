"""The CPU's cores as JAX devices, and the evaluation split over them.

MJX on the CPU runs one program on one core, whatever the machine has: its
physics is a long chain of small ops, which XLA's CPU backend does not spread
over threads. JAX can present the host as several CPU devices
(`--xla_force_host_platform_device_count`, fixed when the CPU backend starts),
and a program split over them runs one part per device, in parallel. On the
2-core CPU an evaluation of the frozen Lift policy on 150 episodes ran in 173 s
as one batch, 98 s split over 2 devices and 79 s over 4 (docs/performance.md,
"The CPU's cores"): more parts than cores still help, since each part's while
loop stops when its own episodes have ended. So JAX is asked for two CPU
devices per core.

What is split: the episodes of each evaluation (`loop.rollout_episodes` under
`jax.shard_map`), each part in its own while loop, so a part stops when its own
episodes have ended. Training stays on one device unless `--devices` asks for
more (dlsrl_jax/distributed.py): its numbers are those of the committed runs.

A split evaluation runs every episode on the same initial state with the same
noise keys, but in a smaller batch, and MJX's step and the generator's decode
are not bitwise independent of the batch they run in (a float's last bits
differ, and contact-rich episodes amplify them). So per-episode outcomes of a
split evaluation can differ from one batch's, as they differ between hosts;
`--eval-devices=1` is the one-batch layout of the committed results.
"""

from __future__ import annotations

import os
import re
import sys

import jax
import jax.numpy as jnp
import numpy as np

FORCE_FLAG = "--xla_force_host_platform_device_count"


def cores() -> int:
    """The cores this process may run on (its CPU affinity, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


DEVICES_PER_CORE = 2  # measured: a Lift evaluation of 150 episodes on 2 cores, 1 / 2 / 4 devices: 173 / 98 / 79 s


def request_cpu_devices(count: int | None = None, environ=None) -> int:
    """Ask JAX for `count` CPU devices (default: DEVICES_PER_CORE per core), before its CPU backend starts.

    Appends the flag to XLA_FLAGS unless the user has set it there already (their value wins)
    or JAX has started its backends (the count is then fixed; nothing changes). Returns the
    count XLA_FLAGS asks for. GPU runs are unaffected: the flag shapes the host platform only.
    """
    environ = os.environ if environ is None else environ
    flags = environ.get("XLA_FLAGS", "")
    given = re.search(FORCE_FLAG + r"=(\d+)", flags)
    if given:
        return int(given.group(1))
    if _backends_started():
        return 1
    count = DEVICES_PER_CORE * cores() if count is None else count
    if count < 1:
        raise ValueError(f"CPU device count {count}: must be >= 1")
    environ["XLA_FLAGS"] = f"{flags} {FORCE_FLAG}={count}".strip()
    return count


def _backends_started() -> bool:
    """Whether JAX has created its backends (after which XLA_FLAGS is not read again)."""
    bridge = sys.modules.get("jax._src.xla_bridge")
    return bool(getattr(bridge, "_backends", None))


def evaluation_devices(setting: int) -> list | None:
    """The CPU devices an evaluation's episodes are split over; None: one batch on one device.

    setting (--eval-devices): 0 every CPU device JAX has; 1 one batch; k >= 2 the first k CPU
    devices (an error if JAX has fewer). Only where JAX computes on the CPU: on a GPU an
    evaluation is one batch whatever the setting, since the card runs the whole batch at once.
    """
    if setting < 0:
        raise ValueError(f"--eval-devices={setting}: must be >= 0 (0: one per CPU device, 1: one batch)")
    if setting == 1 or jax.default_backend() != "cpu":
        return None
    available = jax.devices("cpu")
    if setting > len(available):
        raise ValueError(
            f"--eval-devices={setting}: JAX has {len(available)} CPU device(s); choose 0..{len(available)}, or start "
            f"with XLA_FLAGS={FORCE_FLAG}={setting}"
        )
    chosen = available[: setting or len(available)]
    return chosen if len(chosen) > 1 else None


EPISODE_AXIS = "episodes"


def split_episodes(evaluate_any, devices: list):
    """evaluate_any(states, hp, gen_params, base, episodes) -> {name: (agents, n)}, with each
    agent's n episodes split into len(devices) equal parts, one per device (jit it).

    The episodes are padded to a multiple of the device count with copies of the last one;
    `split` returns the padded results, still split over the devices, and `trim` brings them to
    the host without the padding (slicing them inside the program would gather the parts with
    a collective). Everything else is replicated. Each part runs its own while loop (no
    collective inside), so a part whose episodes have ended stops.
    """
    mesh = jax.sharding.Mesh(np.array(devices), (EPISODE_AXIS,))
    parts = len(devices)
    spec = jax.sharding.PartitionSpec

    def split(states, hp, gen_params, base, episodes):
        shared = episodes.reset_keys.ndim == 2  # (n, 2): the same episodes for every agent
        axis = 0 if shared else 1
        n = episodes.reset_keys.shape[axis]
        extra = -n % parts

        def pad(x):
            widths = [(0, 0)] * x.ndim
            widths[axis] = (0, extra)
            return jnp.pad(x, widths, mode="edge")

        episode_spec = spec(EPISODE_AXIS) if shared else spec(None, EPISODE_AXIS)
        run = jax.shard_map(
            evaluate_any,
            mesh=mesh,
            in_specs=(spec(), spec(), spec(), spec(), episode_spec),
            out_specs=spec(None, EPISODE_AXIS),
            check_vma=False,
        )
        return run(states, hp, gen_params, base, jax.tree.map(pad, episodes))

    def place(tree):
        """`tree` replicated on the devices (the programs' other arguments live on one device)."""
        return jax.device_put(tree, jax.sharding.NamedSharding(mesh, spec()))

    def trim(out, episodes):
        """The results of `split` on the host, the padding episodes dropped: {name: (agents, n)}."""
        n = episodes.reset_keys.shape[-2]
        return jax.tree.map(lambda x: np.asarray(x)[:, :n], jax.device_get(out))

    return split, place, trim
