"""python -m dlsrl_jax.pretrain: pretrain base policies (dlsrl_jax/pretrain/cli.py)."""

from dlsrl_jax.pretrain.cli import main

if __name__ == "__main__":
    main()
