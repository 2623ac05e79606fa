"""Spreading training over the devices of a host, and over hosts.

Everything here goes through JAX's own runtime: `jax.distributed.initialize`
joins the hosts, a `jax.sharding.Mesh` names the devices, and the one
compiled training step is partitioned by XLA's SPMD partitioner from the
shardings of its inputs, in both layouts below: nothing here is written per
shard (no `shard_map`) and no collective is written by hand (no `pmean`).

Two layouts:

- Sweep (many agents, one program): the stacked agent states and stacked
  hyperparameters carry a leading agent axis; it is sharded over the mesh
  axis ``agents``. Agents never talk to each other, so XLA splits the vmapped
  step with no collective at all.
- One large run: environments and the replay buffer are sharded along the
  env axis (mesh axis ``data``), networks are replicated; the losses are
  means over the minibatch, so the partitioner inserts the cross-device
  reductions that average the gradients.

Multi-host: every host runs the same command; `initialize` is called before
any other JAX call with the coordinator address, the number of processes and
this process's index, from flags or from the environment variables
``DLSRL_COORDINATOR_ADDRESS``, ``DLSRL_NUM_PROCESSES``, ``DLSRL_PROCESS_ID``
(JAX's own cluster auto-detection, e.g. SLURM, is used when none is given).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AGENT_AXIS = "agents"
DATA_AXIS = "data"

_ENV_COORDINATOR = "DLSRL_COORDINATOR_ADDRESS"
_ENV_NUM_PROCESSES = "DLSRL_NUM_PROCESSES"
_ENV_PROCESS_ID = "DLSRL_PROCESS_ID"


@dataclasses.dataclass(frozen=True)
class ClusterConfig:
    """Where this process sits in a multi-host job (all None: one host)."""

    coordinator_address: str | None = None
    num_processes: int | None = None
    process_id: int | None = None

    @classmethod
    def from_env(cls, environ: dict[str, str] | None = None) -> ClusterConfig:
        """Reads the ``DLSRL_*`` variables; missing ones stay None."""
        environ = os.environ if environ is None else environ

        def _int(name: str) -> int | None:
            value = environ.get(name)
            if value in (None, ""):
                return None
            try:
                return int(value)
            except ValueError as exc:
                raise ValueError(
                    f"{name}={value!r} is not an integer; set it to the number "
                    "of processes / this process's index (0-based)"
                ) from exc

        return cls(
            coordinator_address=environ.get(_ENV_COORDINATOR) or None,
            num_processes=_int(_ENV_NUM_PROCESSES),
            process_id=_int(_ENV_PROCESS_ID),
        )

    def validate(self) -> None:
        if self.num_processes is not None and self.num_processes < 1:
            raise ValueError(f"num_processes={self.num_processes}: must be >= 1")
        if self.process_id is not None:
            if self.process_id < 0:
                raise ValueError(f"process_id={self.process_id}: must be >= 0")
            if self.num_processes is not None and self.process_id >= self.num_processes:
                raise ValueError(f"process_id={self.process_id} must be < num_processes={self.num_processes}")
        multi = self.num_processes is not None and self.num_processes > 1
        if multi and self.coordinator_address is None:
            raise ValueError(
                f"num_processes={self.num_processes} needs a coordinator "
                f"address (host:port of process 0): pass --coordinator or set "
                f"{_ENV_COORDINATOR}"
            )

    @property
    def is_multi_host(self) -> bool:
        return self.coordinator_address is not None or (self.num_processes is not None and self.num_processes > 1)


def initialize(cluster: ClusterConfig) -> None:
    """Joins the multi-host job if one is configured; a no-op on one host.

    Must run before any other JAX call that touches devices.
    """
    cluster.validate()
    if not cluster.is_multi_host:
        return
    jax.distributed.initialize(
        coordinator_address=cluster.coordinator_address,
        num_processes=cluster.num_processes,
        process_id=cluster.process_id,
    )


def select_devices(num_devices: int | None = None) -> list[jax.Device]:
    """The first `num_devices` devices of the job (all when None)."""
    devices = jax.devices()
    if num_devices is None or num_devices == 0:
        return list(devices)
    if not 1 <= num_devices <= len(devices):
        raise ValueError(
            f"--devices={num_devices}: this job has {len(devices)} "
            f"{jax.default_backend()} device(s); choose 1..{len(devices)} "
            "(0 or omitted: all)"
        )
    return list(devices[:num_devices])


def make_mesh(devices: Sequence[jax.Device], axis: str) -> Mesh:
    """A one-axis mesh over `devices` named `axis`."""
    return Mesh(np.asarray(devices, dtype=object), (axis,))


def check_divisible(size: int, mesh: Mesh, what: str) -> None:
    """Raises a clear error when `size` cannot be split evenly over `mesh`."""
    n = mesh.size
    if size % n:
        raise ValueError(
            f"{what}={size} cannot be split evenly over {n} devices; choose a "
            f"multiple of {n} or pass --devices with a divisor of {size}"
        )


def leading_axis_sharding(mesh: Mesh, axis: str) -> NamedSharding:
    return NamedSharding(mesh, PartitionSpec(axis))


def replicated_sharding(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, PartitionSpec())


def shard_leading_axis(tree: Any, mesh: Mesh, axis: str) -> Any:
    """Places every array leaf of `tree` split along its leading axis.

    Scalars (0-d leaves) are replicated. All leading axes must have the same
    size and it must divide evenly over the mesh.
    """
    leaves = [x for x in jax.tree.leaves(tree) if np.ndim(x) > 0]
    sizes = {np.shape(x)[0] for x in leaves}
    if len(sizes) > 1:
        raise ValueError(
            f"leaves of the tree have different leading sizes {sorted(sizes)}; "
            "a sharded tree needs one shared leading (agent or env) axis"
        )
    if sizes:
        check_divisible(sizes.pop(), mesh, f"leading axis '{axis}'")
    split = leading_axis_sharding(mesh, axis)
    whole = replicated_sharding(mesh)
    return jax.tree.map(lambda x: jax.device_put(x, split if np.ndim(x) > 0 else whole), tree)


def replicate(tree: Any, mesh: Mesh) -> Any:
    """Places a full copy of `tree` on every device of `mesh`."""
    whole = replicated_sharding(mesh)
    return jax.tree.map(lambda x: jax.device_put(x, whole), tree)


# ----------------------------------------------------------------------------
# Placing a run's training state on a mesh
# ----------------------------------------------------------------------------

LAYOUTS = ("agents", "envs")


def largest_divisor_at_most(n: int, limit: int) -> int:
    """The largest d <= limit that divides n (1 when n or limit is 1)."""
    for d in range(min(n, limit), 0, -1):
        if n % d == 0:
            return d
    return 1


@dataclasses.dataclass(frozen=True)
class Placement:
    """How a run's arrays are laid out over devices.

    layout "agents": the leading agent axis of the training state and of the
    stacked hyperparameters is split over the mesh (a sweep; no collectives).
    layout "envs": every agent's training envs and replay rows (axis 1 of the
    env state and of the buffer) are split over the mesh, networks and
    optimiser states are replicated; XLA's SPMD partitioner then averages
    the minibatch gradients across devices inside the compiled step.
    """

    mesh: Mesh
    layout: str

    @property
    def num_devices(self) -> int:
        return self.mesh.size

    def _env_axis(self) -> NamedSharding:
        return NamedSharding(self.mesh, PartitionSpec(None, DATA_AXIS))

    def place_state(self, states: Any) -> Any:
        """Places a stacked TrainState (leading agent axis) on the mesh."""
        if self.layout == "agents":
            return shard_leading_axis(states, self.mesh, AGENT_AXIS)
        env_split = self._env_axis()
        whole = replicated_sharding(self.mesh)

        def split_axis1(x):
            if np.ndim(x) >= 2 and np.shape(x)[1] % self.mesh.size == 0 and np.shape(x)[1] > 0:
                return jax.device_put(x, env_split)
            return jax.device_put(x, whole)

        env_state = jax.tree.map(split_axis1, states.env_state)
        buffer = jax.tree.map(split_axis1, states.buffer)
        rest = states.replace(env_state=None, buffer=None)
        rest = replicate(rest, self.mesh)
        return rest.replace(env_state=env_state, buffer=buffer)

    def place_hparams(self, hp: Any) -> Any:
        if self.layout == "agents":
            return shard_leading_axis(hp, self.mesh, AGENT_AXIS)
        return replicate(hp, self.mesh)

    def place_shared(self, tree: Any) -> Any:
        """The frozen generator's params: a full copy on every device."""
        return replicate(tree, self.mesh)


def plan_placement(
    num_agents: int, num_envs: int, *, devices: int | None = None, layout: str = "agents"
) -> Placement | None:
    """Chooses the mesh for a run; None means plain one-device execution.

    `devices` None or 0: all devices; with layout "agents" and an agent
    count that does not divide, the largest divisor of the agent count is
    used (a single run on a multi-GPU host then stays on one device unless
    layout "envs" is asked for). An explicit `devices` must divide the
    sharded axis, else a ValueError says what would.
    """
    if layout not in LAYOUTS:
        raise ValueError(f"--shard={layout!r}: choose one of {LAYOUTS}")
    available = select_devices(devices)
    explicit = devices not in (None, 0)
    size = num_agents if layout == "agents" else num_envs
    what = "agents (seeds x sweep settings)" if layout == "agents" else "--num-envs"
    n = len(available)
    if explicit:
        if size % n:
            raise ValueError(
                f"{what}={size} cannot be split evenly over --devices={n}; choose a "
                f"device count that divides {size}"
                + (" or --shard=envs for one large run" if layout == "agents" else "")
            )
    else:
        n = largest_divisor_at_most(size, n)
    if n == 1:
        return None
    axis = AGENT_AXIS if layout == "agents" else DATA_AXIS
    return Placement(mesh=make_mesh(available[:n], axis), layout=layout)
