"""Which episodes an evaluation sees: the reporting and selection families of an eval seed.

The protocol (docs/RESULTS.md, "Protocol"). An integer eval seed s defines two
disjoint families of episodes; episode i of family F is fixed by s, F and i
alone:

    family key     k_F = fold_in(PRNGKey(s), STREAMS[F])    reporting: 1, selection: 2
    episode key    e_i = fold_in(k_F, i)

and each training seed k has its own families of the same eval seed, which
training runs use (each seed is scored on other episodes than the other
seeds, so the spread over seeds includes the spread over initial states):

    seed family    k_F,k = fold_in(fold_in(PRNGKey(s), SEED_STREAM_OFFSET + STREAMS[F]), k)
    episode key    e_i = fold_in(k_F,k, i)

and then, for either kind of family,
    initial state  env.reset(fold_in(e_i, 0))
    acting noise   chunk t of the episode draws from fold_in(fold_in(e_i, 1), t)

- `reporting` episodes give every number that is reported (tables, figures,
  `success_rate` in metrics.jsonl). No choice of settings or checkpoint may
  read them.
- `selection` episodes are what `checkpoints/best` and any tuning read.

Nothing here depends on the algorithm, the sweep setting, the batch an
episode is run in, or how many episodes are asked for (episode i is the same
whether 10 or 1,000 are drawn). So every method evaluated at eval seed s and
training seed k (the base policy, DSRL, DLSRL, JSRL, DPPO, ...) meets the same
initial states episode by episode, and acting policies that draw their noise
from the chunk keys (the base policy's z ~ N(0, I)) meet the same noise too:
comparisons between methods are paired by seed and episode. The training streams are
`jax.random.split(PRNGKey(training seed), ...)` (dlsrl_jax/loop.py), never
`fold_in` with these stream numbers.

Any acting policy is evaluated on these episodes with
`dlsrl_jax.loop.rollout_episodes(env, act, evaluation_episodes(s, n_r, n_s), H)`.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

REPORTING = "reporting"
SELECTION = "selection"
STREAMS = {REPORTING: 1, SELECTION: 2}
SEED_STREAM_OFFSET = 100  # per-training-seed families use streams 101 / 102


@struct.dataclass
class EvalEpisodes:
    """A batch of evaluation episodes: per episode a reset key and an acting key, (n, 2) uint32 each."""

    reset_keys: jax.Array
    act_keys: jax.Array

    @property
    def num_episodes(self) -> int:
        return int(self.reset_keys.shape[0])


def family_episodes(eval_seed: int, family: str, num_episodes: int, training_seed: int | None = None) -> EvalEpisodes:
    """Episodes 0..num_episodes-1 of `family` ('reporting' or 'selection') at `eval_seed`.

    training_seed: the family of that training seed (what training runs use); None: the
    seed-independent family.
    """
    if family not in STREAMS:
        raise ValueError(f"unknown episode family {family!r}; allowed: {sorted(STREAMS)}")
    if not 0 <= eval_seed < 2**31:
        raise ValueError(f"eval_seed={eval_seed} is out of range: allowed [0, {2**31 - 1}]")
    if num_episodes < 0:
        raise ValueError(f"num_episodes={num_episodes} must be >= 0")
    if training_seed is None:
        family_key = jax.random.fold_in(jax.random.PRNGKey(eval_seed), STREAMS[family])
    else:
        if not 0 <= training_seed < 2**31:
            raise ValueError(f"training_seed={training_seed} is out of range: allowed [0, {2**31 - 1}]")
        stream = jax.random.fold_in(jax.random.PRNGKey(eval_seed), SEED_STREAM_OFFSET + STREAMS[family])
        family_key = jax.random.fold_in(stream, training_seed)
    episode = jax.vmap(lambda i: jax.random.fold_in(family_key, i))(jnp.arange(num_episodes, dtype=jnp.uint32))
    fold = jax.vmap(jax.random.fold_in, in_axes=(0, None))
    return EvalEpisodes(reset_keys=fold(episode, 0), act_keys=fold(episode, 1))


def evaluation_episodes(
    eval_seed: int, num_reporting: int, num_selection: int, training_seed: int | None = None
) -> EvalEpisodes:
    """The reporting episodes followed by the selection episodes, run as one batch.

    Split the per-episode results of a rollout with `split_families(x, num_reporting)`.
    """
    if num_reporting < 1:
        raise ValueError(f"num_reporting={num_reporting} must be >= 1")
    rep = family_episodes(eval_seed, REPORTING, num_reporting, training_seed)
    sel = family_episodes(eval_seed, SELECTION, num_selection, training_seed)
    return jax.tree.map(lambda a, b: jnp.concatenate([a, b], axis=0), rep, sel)


def agent_episodes(eval_seed: int, training_seeds, num_reporting: int, num_selection: int) -> EvalEpisodes:
    """Per agent, its training seed's evaluation episodes: keys of shape (agents, n, 2).

    Agents of one seed (a sweep's settings) share episodes; different seeds do not.
    """
    per_agent = [evaluation_episodes(eval_seed, num_reporting, num_selection, int(k)) for k in training_seeds]
    return jax.tree.map(lambda *x: jnp.stack(x), *per_agent)


def chunk_keys(episodes: EvalEpisodes, chunk: jax.Array) -> jax.Array:
    """The acting keys of chunk `chunk` (a traced int) of every episode: (n, 2)."""
    chex.assert_rank(episodes.act_keys, 2)
    return jax.vmap(jax.random.fold_in, in_axes=(0, None))(episodes.act_keys, chunk)


def split_families(per_episode, num_reporting: int) -> tuple[np.ndarray, np.ndarray]:
    """(reporting, selection) parts of per-episode results laid out as `evaluation_episodes`."""
    values = np.asarray(per_episode)
    return values[..., :num_reporting], values[..., num_reporting:]
