"""Audit the verdict against a long-horizon reference on random cart-pole gains.

    python runners/audit_verdict.py [--gains 1200] [--reference-s 2000] [--seed 0]

Gains: half from the paper's model-free box restricted to ρ(A − BK) < 1.03 (the boundary
region, where the verdict is hard), half log-normal around K_lin (σ = 0.7 per entry).
Reference: the same closed loops simulated for ``--reference-s`` seconds (norms sampled
every second).  It prints, for the verdict and for the old fixed-window rule
(‖x_2000‖ ≤ 1e-3 ‖x0‖ at 100 s):

* false stabilised: called stabilising, but the reference diverges, has ρ ≥ 1, or stops
  shrinking over its second half while still above 1e-8 ‖x0‖;
* false converged: called ``converged``, but the reference is not below 1e-3 ‖x0‖ at its end;
* failed but converges by 400 s: called a failure, but the reference stays below
  1e-3 ‖x0‖ from 400 s on.
"""

from __future__ import annotations

import argparse
import collections
import json
import time

import numpy as np

from hybridpg_mj.control import linearize, lqr
from hybridpg_mj.plants import make_plant
from hybridpg_mj.plants.tasks import PAPER_BOX
from hybridpg_mj.rollout import ClosedLoop, evaluate
from hybridpg_mj.verdict import FAILED, STABILISING, certify, judge, plant_local_model

X0 = np.array([0.8, 0.8, 0.2, 0.2])
Q, R = np.eye(4), np.eye(1)


def draw_gains(rng: np.random.Generator, count: int, model, k_lin: np.ndarray) -> np.ndarray:
    """``(count, 1, 4)``: half boundary-region box gains, half log-normal around K_lin."""
    lo, hi = np.array(PAPER_BOX).T
    box = []
    while sum(len(b) for b in box) < count // 2:
        K = rng.uniform(lo, hi, (20000, 1, 4))
        rho = certify(model, np.zeros(len(K), dtype=int), K).rho
        box.append(K[rho < 1.03])
    box = np.concatenate(box)[: count // 2]
    near = k_lin[None] * np.exp(0.7 * rng.standard_normal((count - len(box), 1, 4)))
    return np.concatenate([box, near])


def reference(plant, K: np.ndarray, seconds: float) -> dict[str, np.ndarray]:
    """Norm ratios ``‖x_t‖ / ‖x_0‖`` sampled every second for ``seconds``."""
    loop = ClosedLoop(plant, K, X0, Q, R)
    per_s = round(1.0 / plant.dt)
    ratios = []
    for _ in range(int(seconds)):
        loop.run(per_s, accumulate=False)
        with np.errstate(invalid="ignore", over="ignore"):
            r = np.linalg.norm(loop.x, axis=1) / np.linalg.norm(X0)
        ratios.append(np.where(loop.diverged, np.inf, r))
    return {"ratio": np.stack(ratios, axis=1), "diverged": loop.diverged.copy()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gains", type=int, default=1200)
    ap.add_argument("--reference-s", type=float, default=2000.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, help="also write the numbers to this file")
    args = ap.parse_args()
    plant = make_plant("cartpole")
    A, B = linearize(plant)
    k_lin = lqr(A, B, Q, R).K
    model = plant_local_model(plant, A, B, np.random.default_rng(np.random.SeedSequence(0)))
    rng = np.random.default_rng(args.seed)
    K = draw_gains(rng, args.gains, model, k_lin)
    t0 = time.perf_counter()
    j = judge(plant, model, np.zeros(len(K), dtype=int), K, X0, Q, R)
    t_verdict = time.perf_counter() - t0
    old = evaluate(plant, K, X0, 2000, Q, R).stabilised
    t0 = time.perf_counter()
    ref = reference(plant, K, args.reference_s)
    t_ref = time.perf_counter() - t0
    ratio = ref["ratio"]
    half = ratio.shape[1] // 2
    shrinking = ratio[:, -1] < ratio[:, half - 1]
    at_rest = ratio[:, -1] <= 1e-8  # reached rounding level: nothing left to shrink
    ref_fails = ref["diverged"] | (j.rho >= 1) | ~(shrinking | at_rest)
    by_400 = ~ref["diverged"] & (ratio[:, 399:].max(axis=1) <= 1e-3)
    end_small = ~ref["diverged"] & (ratio[:, -1] <= 1e-3)
    stab = np.isin(j.outcome, list(STABILISING))
    failed = np.isin(j.outcome, list(FAILED))
    out = {
        "gains": len(K), "reference_s": args.reference_s, "seed": args.seed,
        "outcomes": dict(collections.Counter(j.outcome.tolist())),
        "verdict": {"false_stabilised": int((stab & ref_fails).sum()),
                    "false_converged": int(((j.outcome == "converged") & ~end_small).sum()),
                    "failed_but_converges_by_400s": int((failed & by_400).sum()),
                    "slow_that_converge_by_400s": int(((j.outcome == "slow") & by_400).sum())},
        "old_rule_2000_steps_1e-3": {
            "false_stabilised": int((old & ref_fails).sum()),
            "failed_but_converges_by_400s": int((~old & by_400).sum())},
        "reference_converges_by_400s": int(by_400.sum()),
        "reference_fails": int(ref_fails.sum()),
        "wall_s": {"verdict": t_verdict, "reference": t_ref},
    }
    print(json.dumps(out, indent=2))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
