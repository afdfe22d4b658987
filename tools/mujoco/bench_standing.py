#!/usr/bin/env python3
"""MuJoCo's side of `pdwlab bench sim --mujoco`: steps a robot exported by
`pdwlab robot mjcf` standing under its PD actuators at the home keyframe,
on one thread, and prints the physics-step rate.

    pdwlab robot mjcf g1_29dof --gain-scale 5 -o /tmp/g1.xml
    python3 tools/mujoco/bench_standing.py /tmp/g1.xml --seconds 3

It prints one JSON object: {"physics_steps_per_s", "windows", "base_height",
"mujoco"}, the rate the median of `--windows` windows (as `pdwlab bench
sim` reports its own), and the root's height at the end (a robot that fell
was not measured standing). Needs `pip install mujoco`; not run in CI.
"""

import argparse
import json
import statistics
import time

import mujoco


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mjcf", help="the model, from `pdwlab robot mjcf`")
    ap.add_argument("--seconds", type=float, default=5.0, help="wall-clock seconds to measure")
    ap.add_argument("--windows", type=int, default=5, help="windows the rate is the median of")
    ap.add_argument("--warmup-steps", type=int, default=40, help="physics steps before measuring")
    args = ap.parse_args()
    if not args.seconds > 0 or args.windows < 1:
        ap.error("--seconds must be positive and --windows at least 1")

    model = mujoco.MjModel.from_xml_path(args.mjcf)
    data = mujoco.MjData(model)
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    mujoco.mj_resetDataKeyframe(model, data, key)
    for _ in range(args.warmup_steps):
        mujoco.mj_step(model, data)

    free_root = model.njnt > 0 and model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    window = args.seconds / args.windows
    rates = []
    for _ in range(args.windows):
        start = time.perf_counter()
        steps = 0
        # Batches of 100 steps keep the clock's cost out of the rate.
        while time.perf_counter() - start < window:
            mujoco.mj_step(model, data, nstep=100)
            steps += 100
        rates.append(steps / (time.perf_counter() - start))
    # The upper median for an even count, as pdwlab's benchmarks report.
    rate = sorted(rates)[len(rates) // 2] if len(rates) % 2 == 0 else statistics.median(rates)
    print(json.dumps({
        "physics_steps_per_s": rate,
        "windows": args.windows,
        "base_height": float(data.qpos[2]) if free_root else None,
        "mujoco": mujoco.__version__,
    }))


if __name__ == "__main__":
    main()
