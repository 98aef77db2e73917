"""Benchmark: learning clause weights from synthetic labels, ours against pyresin's ProbGradient loop.

Data: a noisy-or program (``--causes`` Probability sources, each cause firing the target
with its own weight, plus a leak) with known TRUE weights; ``--rows`` rows drawn world by
world with NumPy, independently of either engine (each cause observed true or false, or with
``--soft`` true with its row's probability; each clause's coin with its weight; the target
= OR of the fired clauses).
Both engines start from the written weights (0.5) and see the same rows.

- ours: ``fit_weights`` on the summed Bernoulli negative log-likelihood (the objective of
  ``tracs rules learn --table``), whole table per gradient through the torch evaluator,
  L-BFGS to convergence;
- pyresin 0.2.0 (``semiring="ProbGradient"``, ``value_size=1``, as its docs/learning.md
  loop): per row, the source leaves set with ``update_leaf`` (synchronous; its writers are
  asynchronous IPC), ``full_gradient_update()``, then ``fit_parameters`` with the derivative
  of the squared error ``(p - y)^2`` w.r.t. the target probability, as its docs do (SGD,
  ``--lr``; the log-likelihood's derivative ``(p - y) / (p (1 - p))`` drove its weights to the
  clamps at 0 and 1), ``--epochs`` passes. Both losses are proper scoring rules: their
  expected minimum is at the true weights.

Protocol, both alike: compilation and data preparation untimed, one untimed warm-up
(ours: one objective and gradient; pyresin: 200 rows of its loop, on a separate compile),
then the timed fit; ``--repeats`` runs each, interleaved, best taken. Speed is
point-gradients per second: rows x gradient evaluations (ours: its closure calls; every
other objective call is charged to its time too) per second of the timed fit. The last
line is the ratio ours / pyresin. Accuracy: max |learned - true| over the weights.

    .venv/bin/python tools/bench_rules_learn.py [--rows 20000] [--causes 4] [--epochs 3] [--seed 0] [--soft]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from tracs_plugins.resin import compile_program
from tracs_plugins.resin.learn import fit_weights, table_nll


def program_text(causes: int, written: float = 0.5) -> str:
    lines = [f'c{i} <- source("/c{i}", Probability).' for i in range(causes)]
    lines += [f"alarm <- P({written}) if c{i}." for i in range(causes)]
    lines += [f"alarm <- P({written}).", 'alarm -> target("/alarm").']
    return "\n".join(lines) + "\n"


def true_weights(causes: int) -> dict[str, float]:
    weights = {f"alarm#{i}": round(0.15 + 0.7 * i / max(causes - 1, 1), 3) for i in range(causes)}
    weights[f"alarm#{causes}"] = 0.05  # the leak
    return weights


def synthetic(causes: int, rows: int, seed: int, soft: bool = False) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Each cause observed (0/1, true with probability 0.4), or with ``soft`` given as a
    probability U(0, 1) that the world then draws (less information per row)."""
    rng = np.random.default_rng(seed)
    truth = true_weights(causes)
    if soft:
        sources = {f"c{i}": rng.random(rows) for i in range(causes)}
    else:
        sources = {f"c{i}": (rng.random(rows) < 0.4).astype(np.float64) for i in range(causes)}
    fired = [(rng.random(rows) < sources[f"c{i}"]) & (rng.random(rows) < truth[f"alarm#{i}"])
             for i in range(causes)]
    fired.append(rng.random(rows) < truth[f"alarm#{causes}"])
    return sources, np.logical_or.reduce(fired).astype(np.float64)


def ours_fit(program, sources: dict, labels: np.ndarray) -> tuple[float, int, dict[str, float]]:
    objective = table_nll(program, sources, labels)
    calls = {"grad": 0}

    def counted(parameters: dict) -> torch.Tensor:
        loss = objective(parameters)
        if torch.is_grad_enabled() and loss.requires_grad:
            calls["grad"] += 1
        return loss

    t0 = time.perf_counter()
    result = fit_weights(program, counted, steps=100)
    return time.perf_counter() - t0, calls["grad"], result.parameters


def pyresin_setup(text: str):
    from resin import Resin

    engine = Resin.compile(text, semiring="ProbGradient")
    circuit = engine.get_reactive_circuit()
    index = {name: i for i, name in enumerate(engine.get_names())}
    return engine, circuit, index


def pyresin_fit(text: str, sources: dict, labels: np.ndarray, epochs: int, lr: float,
                rows: int | None = None) -> tuple[float, int, dict[str, float]]:
    engine, circuit, index = pyresin_setup(text)
    keys = list(sources)
    leaves = [(index[k], index["-" + k]) for k in keys]
    values = np.stack([sources[k] for k in keys], axis=1)[:rows]
    y = labels[:rows]
    groups = engine.get_parameter_groups()
    steps = 0
    t0 = time.perf_counter()
    for _ in range(epochs):
        for r in range(len(y)):
            stamp = float(steps)
            for (pos, neg), v in zip(leaves, values[r], strict=True):
                circuit.update_leaf(pos, [v], stamp)
                circuit.update_leaf(neg, [1.0 - v], stamp)
            result = circuit.full_gradient_update()["/alarm"]
            dloss = 2.0 * (result["probability"] - y[r])  # d/dp of (p - y)^2, the loss of its docs
            engine.fit_parameters(result["gradients"], lr, dloss, None, stamp)
            steps += 1
    seconds = time.perf_counter() - t0
    current = dict(zip(engine.get_names(), (float(v[0]) for v in engine.get_values()), strict=True))
    learned = {name: current[leaf[0]] for name, leaf in groups.items()}
    return seconds, steps, learned


def max_error(learned: dict[str, float], truth: dict[str, float]) -> float:
    return max(abs(learned[k] - truth[k]) for k in truth)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rows", type=int, default=20_000)
    parser.add_argument("--causes", type=int, default=4)
    parser.add_argument("--epochs", type=int, default=3, help="pyresin's SGD passes over the rows")
    parser.add_argument("--lr", type=float, default=0.05, help="pyresin's SGD learning rate")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--soft", action="store_true", help="causes given as probabilities, not observed 0/1")
    args = parser.parse_args()
    text = program_text(args.causes)
    truth = true_weights(args.causes)
    sources, labels = synthetic(args.causes, args.rows, args.seed, args.soft)
    program = compile_program(text)
    print(f"data: noisy-or, {args.causes} causes ({'probabilities' if args.soft else 'observed 0/1'}) + leak, "
          f"{args.rows:,} rows (seed {args.seed}), true weights "
          + ", ".join(f"{k}={v:g}" for k, v in truth.items()) + "; both start at 0.5")
    ours_fit(program, sources, labels)  # warm-up (untimed): the first torch backward pays its set-up
    pyresin_fit(text, sources, labels, 1, args.lr, rows=200)
    best_ours, best_py = (np.inf, 0, {}), (np.inf, 0, {})
    for _ in range(args.repeats):
        run = ours_fit(program, sources, labels)
        best_ours = min(best_ours, run, key=lambda x: x[0])
        run = pyresin_fit(text, sources, labels, args.epochs, args.lr)
        best_py = min(best_py, run, key=lambda x: x[0])
    s, grads, learned = best_ours
    ours_rate = grads * args.rows / s
    print(f"tracs (torch, whole table per gradient, L-BFGS): {grads} gradient evaluations in {s:.3f} s, "
          f"{ours_rate:,.0f} point-gradients/s, best of {args.repeats}; "
          f"max |learned - true| = {max_error(learned, truth):.4f}")
    s, steps, learned = best_py
    py_rate = steps / s
    print(f"pyresin 0.2.0 (ProbGradient, value_size 1, update_leaf + full_gradient_update + fit_parameters, "
          f"SGD lr {args.lr:g}): {steps:,} steps ({args.epochs} epoch(s)) in {s:.3f} s, "
          f"{py_rate:,.0f} point-gradients/s, best of {args.repeats}; "
          f"max |learned - true| = {max_error(learned, truth):.4f}")
    print(f"time to a fitted table: tracs {best_ours[0]:.3f} s, pyresin {best_py[0]:.3f} s "
          f"({best_py[0] / best_ours[0]:.0f}x)")
    print(f"speed-up (point-gradients/s, tracs / pyresin): {ours_rate / py_rate:.0f}x")


if __name__ == "__main__":
    main()
