"""Train a Stable-Baselines3 policy on a BlindGrasp task (see ``python train.py --help``).

A thin entry point: the logic is :mod:`blindgrasp_gym.training`; ``blindgrasp train`` is the same.
"""

import sys

from blindgrasp_gym.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["train", *sys.argv[1:]]))
