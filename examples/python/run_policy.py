#!/usr/bin/env python3
"""Run a policy exported by `trustrl export` in real Gymnasium, with NumPy and safetensors only.

    pip install gymnasium numpy safetensors
    python examples/python/run_policy.py POLICY_DIR [--episodes 10] [--seed 0]

Implements the `trustrl-policy/1` format (see crates/trustrl-learn/src/export.rs): optional
observation normalization, dense layers `y = act(W @ x + b)` with W of shape [out, in], and the
action head (`argmax`, `tanh`, `clip`). Prints each episode's return and the mean.
"""
import argparse
import json
import os

import gymnasium as gym
import numpy as np
from safetensors.numpy import load_file

ACTIVATIONS = {"tanh": np.tanh, "relu": lambda x: np.maximum(x, 0.0), "identity": lambda x: x}


class Policy:
    def __init__(self, directory):
        with open(os.path.join(directory, "policy.json")) as f:
            self.spec = json.load(f)
        if self.spec.get("format") != "trustrl-policy/1":
            raise ValueError(f"not a trustrl-policy/1 file: {self.spec.get('format')}")
        tensors = load_file(os.path.join(directory, "policy.safetensors"))
        self.layers = [
            (tensors[l["weight"]], tensors[l["bias"]], ACTIVATIONS[l["activation"]]) for l in self.spec["layers"]
        ]
        self.norm = self.spec["observation"]["normalize"]

    def __call__(self, obs):
        x = np.asarray(obs, dtype=np.float32).reshape(-1)
        if self.norm is not None:
            mean, var = np.asarray(self.norm["mean"]), np.asarray(self.norm["var"])
            x = (x - mean) / np.sqrt(var + self.norm["epsilon"])
            if self.norm.get("clip") is not None:
                x = np.clip(x, -self.norm["clip"], self.norm["clip"])
            x = x.astype(np.float32)
        for w, b, act in self.layers:
            x = act(w @ x + b)
        head = self.spec["action"]
        if head["kind"] == "argmax":
            return int(np.argmax(x))
        low, high = np.asarray(head["low"], np.float32), np.asarray(head["high"], np.float32)
        if head["kind"] == "tanh":
            return low + (np.tanh(x) + 1.0) / 2.0 * (high - low)
        if head["kind"] == "clip":
            return np.clip(x, low, high)
        raise ValueError(f"unknown action kind {head['kind']}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policy_dir")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    policy = Policy(args.policy_dir)
    env = gym.make(policy.spec["env"])
    returns = []
    for e in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + e)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
        print(f"episode {e}: return {total:.1f}")
    print(f"mean return over {len(returns)} episodes: {np.mean(returns):.1f} ± {np.std(returns):.1f}")


if __name__ == "__main__":
    main()
