"""RL algorithms on the interval scaffold of `dlsrl_jax/loop.py`, one module each.

  dlsrl_family.py  dlsrl, dsrl, dlsrl_rep, dsrl_sac, base: steering the frozen
                   generator through its latents, on the package dlsrl/ (networks,
                   latents, injection, losses, update)
  jsrl.py          JSRL: the frozen policy guides the first h steps, a SAC agent in the
                   action space acts for the rest (curriculum in jsrl_curriculum.py)
  dppo.py          DPPO: PPO on a copy of the generator's params through its DDPM
                   denoising MDP (denoising_mdp.py)

Shared: common.py (the MLP, Adam, one gradient update), hparams.py (the float
hyperparameters as a pytree), interface.py (what the loop needs), off_policy.py (UTD
replay updates, the DLSRL family's and JSRL's).

`make(cfg, env, policy)` returns the `interface.Algorithm` of `cfg.algo`.
"""

from __future__ import annotations

from dlsrl_jax.algos.interface import AlgoInit, Algorithm


def make(cfg, env, policy) -> Algorithm:
    """The algorithm `cfg.algo` for the frozen `policy` on `env`."""
    if cfg.algo == "jsrl":
        from dlsrl_jax.algos import jsrl

        return jsrl.make(cfg, env, policy)
    if cfg.algo == "dppo":
        from dlsrl_jax.algos import dppo

        return dppo.make(cfg, env, policy)
    from dlsrl_jax.algos import dlsrl_family

    return dlsrl_family.make(cfg, env, policy)


__all__ = ["AlgoInit", "Algorithm", "make"]
