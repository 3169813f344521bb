"""Are Reacher-v5's transitions a function of the models' inputs, at the elbow's joint limit
too? (issue 16 probe; docs/EXPERIMENTS.md, "Which outputs differ").

For every transition of the Reacher run folders given (their `steps.csv`), Reacher's own
MuJoCo model (`mneme.bench.reacher.TrueDynamics`, a fresh simulator state set to the recorded
joint angles and rates, the target where the episode put it, the regime's signs on the
action) is stepped from the recorded state with the recorded action, and compared with the
next recorded state. Prints the median, 99% quantile and largest absolute difference of q1,
q2, qd1, qd2, for transitions away from the elbow's limit and within 0.1 rad of it (|q2| >=
2.9). Differences at rounding level mean nothing the models do not see (such as the
constraint solver's warm start) moves the arm.

    python tools/probes/reacher_markov.py RUN_DIR...   (with the package installed)
"""
import csv
import sys

import gymnasium as gym
import numpy as np

from mneme.bench.reacher import REGIMES, TrueDynamics

JOINTS = ("q1", "q2", "qd1", "qd2")


def main() -> None:
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    env = gym.make("Reacher-v5")
    env.reset(seed=0)
    dynamics = TrueDynamics(env, threads=1)
    errors = {False: [], True: []}
    for folder in sys.argv[1:]:
        rows = list(csv.DictReader(open(f"{folder}/steps.csv")))
        for now, after in zip(rows, rows[1:]):
            if now["episode"] != after["episode"]:
                continue
            state = np.array([[float(now[k]) for k in JOINTS]])
            action = np.array([[float(now["u1"]), float(now["u2"])]])
            following = np.array([float(after[k]) for k in JOINTS])
            dynamics.signs = np.array(REGIMES[now["env"]])
            dynamics.goal = np.array([float(now["target_x"]), float(now["target_y"])])
            stepped = dynamics(state, action)[0]
            at_limit = abs(state[0, 1]) >= 2.9 or abs(following[1]) >= 2.9
            errors[at_limit].append(np.abs(stepped - following))
    for at_limit, rows in errors.items():
        if not rows:
            continue
        e = np.array(rows)
        where = "within 0.1 rad of the elbow's limit" if at_limit else "away from the limit"
        print(f"{where}: {len(e)} transitions; |stepped - recorded| of {', '.join(JOINTS)}")
        print(f"  median {np.median(e, 0)}\n  99%    {np.quantile(e, 0.99, 0)}\n"
              f"  max    {e.max(0)}")


if __name__ == "__main__":
    main()
