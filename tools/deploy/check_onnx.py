#!/usr/bin/env python3
"""The deploy-side check of a policy exported by `pdwlab export-policy`.

Runs POLICY.onnx with ONNX Runtime (what Unitree's deploy code uses) on the
observations recorded beside it (POLICY.parity.json), step by step with an
LSTM's state carried and zeroed where an episode began, and compares the
actions with pdwlab's own. Prints the inputs, outputs, metadata and the
largest difference; exits 1 when that exceeds --tolerance (1e-5).

    pip install onnxruntime numpy
    python3 tools/deploy/check_onnx.py policy.onnx [--json]
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import onnxruntime as ort


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policy", type=Path)
    ap.add_argument("--recording", type=Path, help="default: POLICY.parity.json")
    ap.add_argument("--tolerance", type=float, default=1e-5)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    recording = args.recording or args.policy.with_suffix(".parity.json")
    rec = json.loads(recording.read_text())
    envs, steps = rec["envs"], rec["steps"]
    obs = np.asarray(rec["observations"], dtype=np.float32).reshape(steps, envs, rec["obs_dim"])
    want = np.asarray(rec["actions"], dtype=np.float32).reshape(steps, envs, rec["action_dim"])
    reset = np.asarray(rec["reset"], dtype=bool).reshape(steps, envs)

    session = ort.InferenceSession(str(args.policy), providers=["CPUExecutionProvider"])
    inputs = {i.name: i for i in session.get_inputs()}
    meta = session.get_modelmeta().custom_metadata_map
    recurrent = "h_in" in inputs
    if recurrent:
        hidden = inputs["h_in"].shape[2]
        h = np.zeros((1, envs, hidden), dtype=np.float32)
        c = np.zeros((1, envs, hidden), dtype=np.float32)
    worst = 0.0
    for t in range(steps):
        feed = {"obs": obs[t]}
        if recurrent:
            keep = (~reset[t]).astype(np.float32)[None, :, None]
            feed["h_in"], feed["c_in"] = h * keep, c * keep
            got, h, c = session.run(["actions", "h_out", "c_out"], feed)
        else:
            (got,) = session.run(["actions"], feed)
        worst = max(worst, float(np.max(np.abs(got - want[t]))))
    ok = worst <= args.tolerance
    report = {
        "policy": str(args.policy),
        "onnxruntime": ort.__version__,
        "inputs": {n: list(i.shape) for n, i in inputs.items()},
        "outputs": {o.name: list(o.shape) for o in session.get_outputs()},
        "metadata": meta,
        "observations": int(steps * envs),
        "max_abs_difference": worst,
        "tolerance": args.tolerance,
        "ok": ok,
    }
    if args.json:
        print(json.dumps(report))
    else:
        print(f"{args.policy}: ONNX Runtime {ort.__version__}")
        for name, i in inputs.items():
            print(f"  input  {name} {i.shape}")
        for o in session.get_outputs():
            print(f"  output {o.name} {o.shape}")
        for k in sorted(meta):
            v = meta[k]
            print(f"  {k} = {v if len(v) <= 100 else v[:97] + '...'}")
        print(
            f"{steps * envs} recorded observations ({envs} envs × {steps} steps"
            f"{', state carried' if recurrent else ''}): largest |Δaction| = {worst:.3g} "
            f"({'within' if ok else 'ABOVE'} {args.tolerance:g})"
        )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
