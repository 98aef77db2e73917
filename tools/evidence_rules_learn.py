"""Table 1 with written against learned rule weights on a held-out split of a demo run.

The learned program comes from ``tracs rules learn all_weighted --data-root DATA --cache
VAL_CACHE -o LEARNED`` (the validation split); this scores the TEST split's cached
predictions with both programs exactly as the demo's ``compare`` stage scores a second
program (``load_split`` with the demo's callback settings, the run's trust gate at its
theta, fitted on the paper program's validation scores, applied to both), and writes the
project's Table 1 (``tracs_plugins.reports.table1``) with one row block per program and
arm (ungated: w = 1, the weight the weights were learned under; gated: the trust gate),
plus the learning objective on the held-out split.

    .venv/bin/python tools/evidence_rules_learn.py --data-root RUN/data --cache COPY_OF_RUN/cache/test \
        --trust RUN/trust/trust_head.ckpt --learned LEARNED.resin --out DIR

The cache folder gets the programs' ``symbolic_<key>.pt`` files (pass a copy to keep a
run's folder untouched).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from tracs_plugins.files import atomic_write_text
from tracs_plugins.jobs.trust_runs import load_split
from tracs_plugins.lightning.demo_compare import compare_metrics
from tracs_plugins.lightning.demo_config import load_demo_config
from tracs_plugins.pipeline.run_result import RunResult
from tracs_plugins.pipeline.scoring_spec import ScoringSettings
from tracs_plugins.reports.table1 import DEFAULT_METRICS, POINT_METRICS, write_table1
from tracs_plugins.resin import load_rules
from tracs_plugins.resources import rules_path
from tracs_plugins.rules.trajectories import collect_trajectories, pooled_cross_entropy
from tracs_plugins.trust.gate import TrustGate
from tracs_plugins.trust.sweep import apply_policy


def _result(metrics: dict, arm: str, convention: str) -> RunResult:
    return RunResult.from_group_means(metrics["base"], metrics[arm], arm, convention=convention)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data-root", required=True)
    parser.add_argument("--cache", required=True, help="the held-out split's prediction cache")
    parser.add_argument("--split", default="test")
    parser.add_argument("--trust", required=True, help="the run's trust-head checkpoint")
    parser.add_argument("--learned", required=True)
    parser.add_argument("--written", default=str(rules_path("all_weighted")))
    parser.add_argument("--out", required=True)
    parser.add_argument("--val-cache", help="also fit a trust gate on this (validation) cache with the learned "
                                            "program's scores (tracs trust fit's run_fit) and report it")
    args = parser.parse_args()
    cfg = load_demo_config()
    settings = cfg.test.callback
    gate = TrustGate.from_checkpoint(args.trust)
    programs = {"written": args.written, "learned": args.learned}
    results, tables, objective = {}, {}, {}
    for label, rules in programs.items():
        scoring = ScoringSettings([rules], settings.starmap, agent_selection=cfg.trust.selection,
                                  metric_convention=settings.metric_convention, source=f"{label} program")
        inputs = load_split(args.cache, args.data_root, args.split, None, cfg.trust, scoring=scoring)
        w_hat = gate.predict(inputs.features().float(), inputs.latents)
        w = apply_policy(w_hat, gate.theta, gate.policy).double()
        metrics = compare_metrics(inputs, w, settings.metric_convention)
        results[label] = {"metrics": metrics, "gate_rate": float((w > 0).double().mean())}
        tables[f"{label} weights, ungated (w = 1)"] = _result(metrics, "ungated", settings.metric_convention)
        tables[f"{label} weights, gated"] = _result(metrics, "gated", settings.metric_convention)
        program = load_rules(rules)
        data, spec = collect_trajectories(program, Path(args.data_root), Path(args.cache), args.split)
        with torch.no_grad():
            loss = float(pooled_cross_entropy(program, data, 1.0, spec.eps)(program.parameters))
        objective[label] = {"cross_entropy_w1": loss, "scenarios": len(data)}
    out = Path(args.out)
    if args.val_cache:  # the learned program with a gate fitted on its own validation scores
        from tracs_plugins.lightning.trust_fit import run_fit

        scoring = ScoringSettings([args.learned], settings.starmap, agent_selection=cfg.trust.selection,
                                  metric_convention=settings.metric_convention, source="learned program")
        summary = run_fit(args.val_cache, args.cache, out / "gate_learned", args.data_root, None, cfg.trust,
                          val_split="val", test_split=args.split, scoring=scoring)
        own = TrustGate.from_checkpoint(summary["checkpoint"])
        inputs = load_split(args.cache, args.data_root, args.split, None, cfg.trust, scoring=scoring)
        w = apply_policy(own.predict(inputs.features().float(), inputs.latents), own.theta, own.policy).double()
        metrics = compare_metrics(inputs, w, settings.metric_convention)
        results["learned, own gate"] = {"metrics": metrics, "gate_rate": float((w > 0).double().mean()),
                                        "theta": own.theta}
        tables["learned weights, gate refitted on val"] = _result(metrics, "gated", settings.metric_convention)
    written = write_table1(tables, out, metrics=tuple(DEFAULT_METRICS) + tuple(POINT_METRICS))
    record = {"programs": programs, "theta": gate.theta, "results": results, "objective": objective,
              "split": args.split, "cache": args.cache}
    atomic_write_text(out / "evidence.json", json.dumps(record, indent=2, sort_keys=True, default=float) + "\n")
    print(Path(written["markdown"]).read_text(encoding="utf-8"))
    if "learned, own gate" in results:
        r = results["learned, own gate"]
        print(f"learned, own gate: theta {r['theta']}, fired on {r['gate_rate']:.1%}")
    for label in programs:
        print(f"{label}: gate fired on {results[label]['gate_rate']:.1%}; held-out cross-entropy towards the "
              f"FDE-best mode (w = 1): {objective[label]['cross_entropy_w1']:.4f} "
              f"({objective[label]['scenarios']} scenarios)")


if __name__ == "__main__":
    main()
