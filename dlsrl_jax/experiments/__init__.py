"""The paper's experiments (Section IV: Figs. 4, 6, 7 and Table I), one command each.

`python -m dlsrl_jax.experiments NAME --scale=cpu|gpu|smoke` (dlsrl_jax/experiments/cli.py).
  plan.py     an experiment as train.py runs (task x method x seed group), and their state on disk
  runner.py   runs them through dlsrl_jax.driver.run_training, skipping finished ones, resuming
              stopped ones, with one progress bar and the time left
  collect.py  per arm (task, method, setting): success and length over (seed, evaluation, episode)
  summary.py  the reported numbers with 95 % bootstrap intervals (dlsrl_jax/stats.py)
  tables.py   markdown tables; outputs.py: summary.json, tables and the figure (dlsrl_jax/report.py)
The experiments and scales themselves are configs/experiments.py.
"""
