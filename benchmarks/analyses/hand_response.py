"""Closed-loop response of the MJX hand beside robosuite's Panda + OSC_POSE (run by hand).

Runs the command sequences of a robosuite 1.5.2 closed-loop measurement on a
port (from reset, one env) and draws both: per-step eef travel under a held
a[0] = 1 (10 steps, then 0), a single a[0] = 1, a held a[5] = 1 (rotation),
and the finger closing from reset. robosuite's figures are read from
docs/data/robosuite_response_<task>.json (what that tool printed).

    python benchmarks/analyses/hand_response.py --env=lift_mjx --out=docs/figures/hand_response.png
    python benchmarks/analyses/hand_response.py --env=lift_mjx --osc-kp=150 --osc-kd=24.49   # nominal gains
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2]))  # the repository root

TASK_FILE = {"lift_mjx": "lift", "can_mjx": "can", "square_mjx": "square"}


def command(i=None, value=1.0, grip=-1.0, steps=1):
    a = np.zeros((steps, 7), np.float32)
    if i is not None:
        a[:, i] = value
    a[:, 6] = grip
    return a


def port_response(env_name: str, physics: dict) -> dict:
    """The robosuite tool's measurements, taken on the MJX port."""
    import jax
    import jax.numpy as jnp

    import envs

    env = envs.make(env_name, **physics)
    s0 = jax.jit(env.reset)(jax.random.PRNGKey(0))

    @jax.jit
    def roll(actions):
        def body(s, a):
            s = env.step(s, a)
            d = s.pipeline_state
            return s, (env.eef_pos(d), env.eef_quat(d), env.gripper_qpos(d))

        return jax.lax.scan(body, s0, actions)[1]

    def travel(actions, axis):
        eef = np.asarray(roll(jnp.asarray(actions))[0])
        start = np.asarray(env.eef_pos(s0.pipeline_state))[None]
        return np.diff(np.concatenate([start, eef]), axis=0)[:, axis]

    held = travel(np.concatenate([command(0, steps=10), command(steps=10)]), 0)
    single = travel(np.concatenate([command(0), command(steps=15)]), 0)
    quats = np.asarray(roll(jnp.asarray(np.concatenate([command(5, steps=5), command(steps=10)])))[1])
    quats = np.concatenate([np.asarray(env.eef_quat(s0.pipeline_state))[None], quats])
    rot = 2 * np.arccos(np.clip(np.abs(np.sum(quats[1:] * quats[:-1], axis=1)), 0, 1))
    fingers = np.asarray(roll(jnp.asarray(command(grip=1.0, steps=20)))[2])[:, 0]
    return {
        "x_held_10_then_release_dx": held.tolist(),
        "x_single_step_dx": single.tolist(),
        "x_single_step_total": float(single.sum()),
        "rz_held_5_then_release_rad": rot.tolist(),
        "gripper_qpos_at_reset": np.asarray(s0.obs[-2:]).tolist(),
        "gripper_close_from_reset_left_per_step": np.diff(np.concatenate([[float(s0.obs[-2])], fingers])).tolist(),
    }


def summary_rows(ours: dict, ref: dict) -> list[tuple[str, float, float]]:
    """(quantity, robosuite, port) of the figures docs/envs.md tabulates."""
    h, rh = np.asarray(ours["x_held_10_then_release_dx"]), np.asarray(ref["x_held_10_then_release_dx"])
    r, rr = np.asarray(ours["rz_held_5_then_release_rad"]), np.asarray(ref["rz_held_5_then_release_rad"])
    g = ref["gripper_qpos_at_reset"][0] + np.cumsum(ref["gripper_close_from_reset_left_per_step"])
    og = ours["gripper_qpos_at_reset"][0] + np.cumsum(ours["gripper_close_from_reset_left_per_step"])
    closed = lambda q, q0: int(np.argmax(q < 0.1 * q0)) + 1  # noqa: E731
    return [
        ("held a[0]=1: travel in step 1 (m)", rh[0], h[0]),
        ("held a[0]=1: travel per step, steps 5-10 (m)", rh[4:10].mean(), h[4:10].mean()),
        ("coast after the command stops (m)", rh[10:].sum(), h[10:].sum()),
        ("single a[0]=1: total travel (m)", ref["x_single_step_total"], ours["x_single_step_total"]),
        ("held a[5]=1: rotation per step, steps 2-5 (rad)", rr[1:5].mean(), r[1:5].mean()),
        ("rotation after the command stops (rad)", rr[5:].sum(), r[5:].sum()),
        ("finger qpos at reset (m)", ref["gripper_qpos_at_reset"][0], ours["gripper_qpos_at_reset"][0]),
        (
            "steps to 90 % closed from reset",
            closed(g, ref["gripper_qpos_at_reset"][0]),
            closed(og, ours["gripper_qpos_at_reset"][0]),
        ),
    ]


def plot(ours: dict, ref: dict, path: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [
        ("x_held_10_then_release_dx", "held a[0]=1 for 10 steps, then 0", "eef travel per step (m)"),
        ("x_single_step_dx", "a[0]=1 for one step, then 0", "eef travel per step (m)"),
        ("rz_held_5_then_release_rad", "held a[5]=1 for 5 steps, then 0", "rotation per step (rad)"),
        ("gripper_close_from_reset_left_per_step", "close from reset (g: 0 -> 1)", "finger travel (m)"),
    ]
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.4))
    for ax, (k, name, ylabel) in zip(axes, keys):
        ax.plot(np.arange(1, len(ref[k]) + 1), ref[k], "o-", label="robosuite 1.5.2 (Panda + OSC_POSE)")
        ax.plot(np.arange(1, len(ours[k]) + 1), ours[k], "s--", label="this port (MJX hand)")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("control step")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=110)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="lift_mjx", choices=sorted(TASK_FILE), help="task whose hand is driven")
    p.add_argument("--osc-kp", type=float, default=None, help="override the hand's kp (per unit inertia)")
    p.add_argument("--osc-kd", type=float, default=None, help="override the hand's kd (per unit inertia)")
    p.add_argument("--out", default=None, help="PNG of the curves (optional)")
    p.add_argument("--json", default=None, help="write the port's figures here (optional)")
    args = p.parse_args()
    physics = {k: v for k, v in (("osc_kp", args.osc_kp), ("osc_kd", args.osc_kd)) if v is not None}
    with open(os.path.join("docs", "data", f"robosuite_response_{TASK_FILE[args.env]}.json")) as f:
        ref = json.load(f)
    ours = port_response(args.env, physics)
    print(f"| quantity | robosuite | {args.env} | ratio |\n|---|---|---|---|")
    for name, r, o in summary_rows(ours, ref):
        print(f"| {name} | {r:.4g} | {o:.4g} | {o / r:.2f} |")
    if args.out:
        plot(
            ours, ref, args.out, f"{args.env} vs robosuite {TASK_FILE[args.env]}" + (f" ({physics})" if physics else "")
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(ours, f, indent=1)


if __name__ == "__main__":
    main()
