"""dlsrl-jax: Dual-Latent Space RL for frozen generative robot policies."""

__version__ = "0.1.0"
