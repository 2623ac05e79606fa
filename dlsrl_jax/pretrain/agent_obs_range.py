"""Write the agents' observation range (agent_obs_range.json) beside a task's shipped base policies.

    python -m dlsrl_jax.pretrain.agent_obs_range --env=lift_mjx --data=data/lift_mjx_mh_50ep_seed0.npz

The range is fit (dlsrl_jax/obs_range.py) on the demonstrations of each policy's own recipe, as
its checkpoint's metadata records it (the same expert, quality, episodes and seed as its
pretraining data); the data file is collected when missing.
"""

from __future__ import annotations

import argparse
import json

from configs import tasks as tasks_lib
from dlsrl_jax import data as data_lib
from dlsrl_jax import obs_range
from dlsrl_jax.generator import checkpoint
from dlsrl_jax.generator.policy import KINDS


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m dlsrl_jax.pretrain.agent_obs_range", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--env", required=True, choices=tasks_lib.ENV_NAMES, help="task whose policies get the range")
    p.add_argument(
        "--data", required=True, help="demonstrations .npz (collected with the policy's recipe when missing)"
    )
    p.add_argument("--root", default=None, help="policies folder (default: the shipped dlsrl_jax/policies)")
    args = p.parse_args(argv)
    for kind in KINDS:
        directory = checkpoint.policy_dir(args.env, kind, args.root)
        recipe = checkpoint.read_metadata(directory)["metadata"]["recipe"]
        demos = data_lib.load_or_collect(
            args.env, recipe["episodes"], recipe["quality"], recipe["data_seed"], args.data
        )
        meta = json.loads(demos["metadata"])
        source = {k: meta[k] for k in ("env", "quality", "episodes", "seed", "versions")}
        source["steps"] = int(len(demos["observations"]))
        print(f"wrote {obs_range.write(directory, demos['observations'], source)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
