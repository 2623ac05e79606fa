"""The DLSRL family: dual-latent actor, adapter feature mapper, critics, losses, update.

Paper symbols (Section III; equation numbers as in the compiled paper, Eqs. 1-10):
  pi_theta(z, u | o)   dual-latent actor (Eq. 4); `actor_params` = theta
  A_omega(u) = f       adapter feature mapper (Eq. 5); `mapper_params` = omega
  G_phi(o, z, delta)   frozen generator (Eqs. 6-8); its params are an argument
                       of every function here and never reach an optimiser
  Q_act(o, a)          action-space critic, TD on replayed chunks; psi
  Q_lat(o, z, f)       latent critic, distilled from Q_act (Eq. 9); nu

The family of algorithms is one code path selected by `AgentSpec.algo`:
  dlsrl      z and u learned; Q_act by TD, Q_lat(o, z, f) distilled.
  dsrl       DSRL-NA: z learned, no u, no injection; Q_lat(o, z) distilled.
  dlsrl_rep  u learned, z ~ N(0, I) always; Q_lat(o, z, f) distilled.
  dsrl_sac   SAC whose action is z: Q_lat(o, z) trained by TD on the stored z
             (no Q_act, no distillation, no decode in the update).
  base       nothing learned (evaluation of the frozen policy only).

Algorithm 1, as the modules hold it:
  lines 4-5   (z, u) ~ pi_theta(. | o); z ~ N(0, I) in the initial rollouts   latents.py
  line 6      f = A_omega(u), delta at the injection scale now, a = G(o, z, delta)
                                                                             injection.py
  line 7      the chunk transitions into the replay buffer                   family.py
  lines 8-14  K = UTD updates: TD of Q_act, distillation of Q_lat (Eq. 9),
              actor + mapper (Eq. 10), alpha, Polyak targets               update.py
Modules, by idea:
  networks.py  AgentSpec and AdapterSpec (static: algorithm, shapes, widths, the published
               adapter's settings) from a run's config; actor, mapper, critic ensembles;
               AgentParams, AgentOptStates, init_agent
  latents.py   ScaledTanhNormal, Latents, actor_latents (Eq. 4), prior_latents, the gate code
  injection.py f = A(u) (Eq. 5), delta for both adapters (Eq. 8; the published gate, schedule,
               penalties), the injection scale now, a = G(o, z, delta) (Eq. 6)
  update.py    the losses (TD target and critic loss, distillation (Eq. 9), actor (Eq. 10),
               alpha), update_step (Algorithm 1, lines 8-14) and replay_updates, K of them
               from the replay buffer (JSRL's SAC agent runs them too)
  family.py    make: the family as an interface.Algorithm (collection, evaluation, diagnostics)
The float hyperparameters (Hparams) are algos/hparams.py, the MLP and Adam algos/common.py.

Choices where the paper is silent (documented in docs/training.md):
  * Both latents are tanh-squashed Gaussians: z in [-m, m]^(H x d_a) with m
    the noise magnitude (DSRL-NA bounds the noise to [-1, 1]), u in
    [-1, 1]^(d_u).
  * Entropy (Eq. 10) uses log pi^z only. dlsrl_rep has no learned z branch,
    so there the u branch carries the entropy term (the only learned one).
  * The mapper is an MLP u -> d_h whose output is one residual shared by the
    N_a action tokens (DLSRL's public config); its last layer starts small
    so that f ~ 0 and the generator starts at the base policy.
    `per_token_features=True` (`--per-token-features`) gives one residual
    per token, f in R^(N_a x d_h) as the paper writes it. With the plain
    adapter, `mapper_bound` "none" (the paper) leaves f = A_omega(u)
    unbounded and "tanh" bounds it to [-1, 1]; the published adapter
    bounds it as tanh(feature_scale f) (injection.py).
  * Q_lat is an ensemble of heads like Q_act. With distill_pairing
    "paired" (DSRL's code, the default) head i regresses on Q_act's head i;
    with "min" every head regresses on the min over Q_act's heads. The
    actor maximises the min over Q_lat's heads.
  * Networks: MLPs with LayerNorm + Tanh after every hidden layer (DSRL).
    `matmul_dtype` "bfloat16" computes their Dense matmuls in bf16 (float32
    params, biases, LayerNorm, Tanh and outputs; dlsrl_jax/precision.py);
    "float32" (default) is the computation of before, bit for bit.
"""

from dlsrl_jax.algos.dlsrl.family import make

__all__ = ["make"]
