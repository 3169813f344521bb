#!/usr/bin/env python3
"""Generate the MuJoCo golden trajectory that tests/arm_mujoco.rs checks the Rust arm against.

The arm is built in MJCF from the parameters printed by `mneme env show --json` (explicit
inertials, hinge joints about z in the horizontal plane, no gravity, no contacts, joint damping and
armature, motor actuators with gear = torque limit), integrated with MuJoCo's RK4 at the same
sub-step (dt / substeps) with the control held over each control period.

Reproduce the committed fixture (needs `pip install mujoco numpy`):

    cargo run -p mneme-cli -- env show --json > crates/mneme/tests/fixtures/mujoco_golden_params.json
    python3 tools/mujoco_golden.py \
        --params crates/mneme/tests/fixtures/mujoco_golden_params.json \
        --out crates/mneme/tests/fixtures/mujoco_golden.csv
"""
import argparse
import json

import mujoco
import numpy as np


def mjcf(p):
    """MJCF text of the planar 3-link arm described by `p` (env show JSON)."""
    bodies, close = "", ""
    offset = 0.0
    for a in range(3):
        m, r, inertia = p["link_masses"][a], p["com_offsets"][a], p["link_inertias"][a]
        # Thin link along x: rotation about z is all that moves; Ixx only needs to be positive.
        bodies += f"""
      <body name="link{a + 1}" pos="{offset!r} 0 0">
        <joint name="j{a + 1}" type="hinge" axis="0 0 1" damping="{p['damping'][a]!r}"
               armature="{p['armature'][a]!r}"/>
        <inertial pos="{r!r} 0 0" mass="{m!r}" diaginertia="1e-6 {inertia!r} {inertia!r}"/>"""
        close += "\n      </body>"
        offset = p["link_lengths"][a]
    motors = "".join(
        f'\n    <motor joint="j{a + 1}" gear="{g!r}" ctrllimited="true" ctrlrange="-1 1"/>'
        for a, g in enumerate(p["torque_limits"])
    )
    h = p["dt"] / p["substeps"]
    return f"""<mujoco model="arm3">
  <compiler inertiafromgeom="false" angle="radian"/>
  <option timestep="{h!r}" integrator="RK4" gravity="0 0 0">
    <flag contact="disable"/>
  </option>
  <worldbody>{bodies}{close}
  </worldbody>
  <actuator>{motors}
  </actuator>
</mujoco>"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", required=True, help="JSON from `mneme env show --json` (variant e1)")
    ap.add_argument("--out", required=True, help="CSV to write")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=200, help="control steps (200 = 2 s at dt 0.01)")
    args = ap.parse_args()
    with open(args.params) as f:
        p = json.load(f)
    if p["actuation"] != [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]:
        raise SystemExit("generate the golden trajectory from variant e1 (identity actuation)")
    model = mujoco.MjModel.from_xml_string(mjcf(p))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(args.seed)
    data.qpos[:] = [0.3, 0.8, -0.5]
    data.qvel[:] = [0.5, -1.0, 2.0]
    mujoco.mj_forward(model, data)
    rows = []
    u = np.zeros(3)
    for step in range(args.steps + 1):
        rows.append([step, *u, *data.qpos, *data.qvel])
        if step == args.steps:
            break
        u = rng.uniform(-1.0, 1.0, size=3)
        data.ctrl[:] = u
        for _ in range(p["substeps"]):
            mujoco.mj_step(model, data)
    with open(args.out, "w") as f:
        # Row k holds the state after applying the action of row k over control period k
        # (row 0: the initial state, no action yet).
        f.write("step,u1,u2,u3,q1,q2,q3,qd1,qd2,qd3\n")
        for r in rows:
            f.write(",".join([str(int(r[0]))] + [repr(float(v)) for v in r[1:]]) + "\n")
    print(f"wrote {len(rows)} rows to {args.out} (MuJoCo {mujoco.__version__})")


if __name__ == "__main__":
    main()
