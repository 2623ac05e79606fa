"""RL algorithms on the interval scaffold of `dlsrl_jax/loop.py`, one module each.

  dlsrl/           dlsrl, dsrl, dlsrl_rep, dsrl_sac, base: steering the frozen
                   generator through its latents (spec, networks, latents, injection,
                   losses, update, family)
  jsrl.py          JSRL: the frozen policy guides the first h steps, a SAC agent in the
                   action space acts for the rest (curriculum in jsrl_curriculum.py)
  dppo.py          DPPO: PPO on a copy of the generator's params through its DDPM
                   denoising MDP (denoising_mdp.py)

Shared: common.py (the MLP, Adam, one gradient update), hparams.py (the float
hyperparameters as a pytree), interface.py (what the loop needs). JSRL's SAC agent is the
DLSRL family's dsrl_sac update (dlsrl/update.py).

`make(cfg, env, policy)` returns the `interface.Algorithm` of `cfg.algo`.
"""

from __future__ import annotations

import importlib

from dlsrl_jax.algos.interface import AlgoInit, Algorithm

# The module of each algorithm that is not the DLSRL family's (dlsrl/), imported on first use.
_BASELINES = {"jsrl": "dlsrl_jax.algos.jsrl", "dppo": "dlsrl_jax.algos.dppo"}


def make(cfg, env, policy) -> Algorithm:
    """The algorithm `cfg.algo` for the frozen `policy` on `env`."""
    module = importlib.import_module(_BASELINES.get(cfg.algo, "dlsrl_jax.algos.dlsrl"))
    return module.make(cfg, env, policy)


__all__ = ["AlgoInit", "Algorithm", "make"]
