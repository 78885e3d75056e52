"""Train a linear policy on ipmj's vector environment, then judge it by the paper's protocol.

Random search (Mania et al.'s basic ARS) over the five weights of ``examples.policy
:linear_policy``, from its LQR weights, on ``ipmj/CartPoleBalance-v0`` under the paper's
input noise: each iteration steps ``2 * directions`` copies of the policy (the weights moved
by plus and minus a seeded random direction) together in one vector environment, and moves
the weights along the directions that earned more return. The trained weights are written
as a tuned-gains file for that spec, both configurations, so that ``ipmj reproduce`` judges
the policy beside the paper's controllers::

    python examples/train_policy.py --out trained_policy.json
    ipmj reproduce --quick --tables X --controller examples.policy:linear_policy --gains trained_policy.json

The policy sees what the environment observes, ``[theta, theta_dot, x, x_dot, reference]``,
and acts in the environment's normalised units (a fraction of the 20 N limit): the same law
``linear_policy`` applies in newtons.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import gymnasium
import numpy as np

import ipmj.envs  # noqa: F401  (registers the ids)

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from examples.policy import WEIGHTS, lqr_weights  # noqa: E402

SPEC = "examples.policy:linear_policy"
FORCE_LIMIT = 20.0


def returns(weights: np.ndarray, *, configuration: str, seed: int, horizon: float) -> np.ndarray:
    """The return of each row of ``weights`` (K, 5), one copy each, the same noise seed."""
    envs = gymnasium.make_vec("ipmj/CartPoleBalance-v0", num_envs=len(weights), configuration=configuration,
                              condition="disturbance", horizon=horizon)
    obs, _ = envs.reset(seed=[seed] * len(weights))
    total = np.zeros(len(weights))
    alive = np.ones(len(weights), dtype=bool)
    while alive.any():
        force = -np.einsum("kj,kj->k", weights[:, :4], obs[:, :4]) + weights[:, 4] * obs[:, 4]
        obs, reward, terminated, truncated, _ = envs.step(np.clip(force / FORCE_LIMIT, -1, 1)[:, None])
        total += np.where(alive, reward, 0.0)
        alive &= ~(terminated | truncated)
    envs.close()
    return total


def train(configuration: str, *, iterations: int, directions: int, step: float, noise: float, horizon: float,
          rng: np.random.Generator) -> tuple[dict[str, float], list[float]]:
    """Random search from the LQR weights; the trained weights by name and the return per iteration."""
    w = np.array([lqr_weights("balance", configuration)[name] for name in WEIGHTS])
    history = []
    for it in range(iterations):
        delta = rng.standard_normal((directions, len(w))) * noise * np.maximum(np.abs(w), 1.0)
        both = np.concatenate([w + delta, w - delta, w[None]])
        r = returns(both, configuration=configuration, seed=it, horizon=horizon)
        plus, minus, current = r[:directions], r[directions:2 * directions], r[-1]
        history.append(float(current))
        spread = np.std(np.concatenate([plus, minus])) or 1.0
        w = w + step / (directions * spread) * ((plus - minus)[:, None] * delta).sum(axis=0)
    return dict(zip(WEIGHTS, (float(v) for v in w))), history


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="trained_policy.json", help="the tuned-gains file to write")
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--directions", type=int, default=8)
    parser.add_argument("--horizon", type=float, default=3.0, help="s, of each training episode")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    gains = {}
    for configuration in ("upright", "hanging"):
        weights, history = train(configuration, iterations=args.iterations, directions=args.directions, step=0.5,
                                 noise=0.05, horizon=args.horizon, rng=rng)
        gains[configuration] = {"balance": weights}
        print(f"{configuration}: return per iteration " + ", ".join(f"{h:.1f}" for h in history))
    Path(args.out).write_text(json.dumps({"description": f"{SPEC} trained by examples/train_policy.py",
                                          "gains": {SPEC: gains}}, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
