"""``tracs rules learn``: maximum-likelihood clause weights from a labelled table."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from tracs_plugins.resin import compile_program, load_rules
from tracs_plugins.resin.learn import ResinLearnError, learn_from_table
from tracs_plugins.resin.table import read_table
from tracs_plugins.rules.cli import main
from tracs_plugins.sources import Normal

# A noisy-or: each cause fires the alarm with its own probability, plus a leak.
NOISY_OR = '''# causes of an alarm
burglary <- source("/burglary", Probability).
quake <- source("/quake", Probability).
alarm <- P(0.5) if burglary.                       # written guesses, to be learned
alarm <- P(0.5) if quake.
alarm <- P(0.5) if over(crossing) and speed > 30.
alarm <- P(0.5) if distance(crossing) < 5.
alarm <- P(0.5).                                   # leak
alarm -> target("/alarm").
'''
TRUE = {"alarm#0": 0.8, "alarm#1": 0.3, "alarm#2": 0.6, "alarm#3": 0.45, "alarm#4": 0.05}


def noisy_or_table(n: int, seed: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Columns and labels drawn world by world (independently of the engine): sources at their
    given values, each clause's coin with its TRUE weight, the alarm = OR of the fired clauses."""
    rng = np.random.default_rng(seed)
    cols = {"burglary": (rng.random(n) < 0.3).astype(float), "quake": (rng.random(n) < 0.3).astype(float),
            "over(crossing)": rng.random(n), "speed": rng.uniform(0, 60, n),
            "distance(crossing)": rng.uniform(0, 10, n), "distance(crossing).std": rng.uniform(0, 2, n)}
    over = rng.random(n) < cols["over(crossing)"]
    dist = rng.normal(cols["distance(crossing)"], cols["distance(crossing).std"])
    bodies = [cols["burglary"] == 1, cols["quake"] == 1, over & (cols["speed"] > 30), dist < 5, np.ones(n, bool)]
    fired = [b & (rng.random(n) < TRUE[f"alarm#{i}"]) for i, b in enumerate(bodies)]
    return cols, np.logical_or.reduce(fired).astype(float)


def write_csv(path: Path, cols: dict[str, np.ndarray], labels: np.ndarray, target: str = "alarm") -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([*cols, target])
        for i in range(len(labels)):
            w.writerow([repr(float(v[i])) for v in cols.values()] + [int(labels[i])])


@pytest.fixture(scope="module")
def table(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("learn") / "alarm.csv"
    write_csv(path, *noisy_or_table(30_000, seed=23))
    return path


def test_cli_recovers_noisy_or_weights(table: Path, tmp_path: Path, capsys) -> None:
    rules = tmp_path / "alarm.resin"
    rules.write_text(NOISY_OR)
    out = tmp_path / "learned.resin"
    assert main(["learn", str(rules), "--table", str(table), "-o", str(out), "--no-progress"]) == 0
    learned = compile_program(out.read_text()).parameters
    for name, w in TRUE.items():
        assert learned[name] == pytest.approx(w, abs=0.02), (name, learned)
    text = out.read_text()  # same statements and comments, only the numbers changed
    assert text.count("\n") == NOISY_OR.count("\n") and "# written guesses, to be learned" in text
    assert "alarm#0" in capsys.readouterr().out


def test_fixed_weight_is_kept_and_the_others_still_fit(table: Path, tmp_path: Path) -> None:
    rules = tmp_path / "alarm.resin"
    rules.write_text(NOISY_OR.replace("P(0.5).", "P(0.05)."))
    out = tmp_path / "learned.resin"
    assert main(["learn", str(rules), "--table", str(table), "-o", str(out), "--fix", "alarm#4",
                 "--optimizer", "adam", "--steps", "400", "--no-progress"]) == 0
    learned = compile_program(out.read_text()).parameters
    assert learned["alarm#4"] == 0.05
    for name in ("alarm#0", "alarm#1", "alarm#2", "alarm#3"):
        assert learned[name] == pytest.approx(TRUE[name], abs=0.03)


def test_learning_from_arrays_matches_the_likelihood_optimum() -> None:
    """At the fit, the gradient of the log-likelihood is ~0 and the fit beats the truth's likelihood."""
    cols, y = noisy_or_table(5_000, seed=1)
    prog = compile_program(NOISY_OR)
    sources = {k: v for k, v in cols.items() if not k.startswith("distance")}
    sources["distance(crossing)"] = Normal(cols["distance(crossing)"], cols["distance(crossing).std"])
    result = learn_from_table(prog, sources, y)
    assert result.converged and result.loss < result.initial_loss

    def nll(w: dict) -> float:
        p = np.clip(prog.evaluate(sources, parameters=w), 1e-12, 1 - 1e-12)
        return float(-np.mean(y * np.log(p) + (1 - y) * np.log1p(-p)))

    assert result.loss == pytest.approx(nll(result.parameters), abs=1e-12)
    assert result.loss <= nll(TRUE) + 1e-12
    for name in TRUE:  # a small step either way only raises the loss
        for d in (-1e-3, 1e-3):
            moved = dict(result.parameters) | {name: result.parameters[name] + d}
            assert nll(moved) >= result.loss - 1e-12
    assert all(0 < se < 0.1 for se in result.std_error.values())


def test_table_errors_name_file_line_and_column(tmp_path: Path) -> None:
    prog = compile_program(NOISY_OR)
    bad = tmp_path / "bad.csv"
    bad.write_text("burglary,quake,speed,over(crossing),distance(crossing),alarm\n1,0,3,0.5,2,1\n1,0,x,0.5,2,0\n")
    with pytest.raises(ResinLearnError, match=r"bad.csv:3:3: error: column 'speed': 'x' is not a number"):
        read_table(bad, prog)
    bad.write_text("burglary,quake,speed,over(crossing),distance(crossing),alarm\n1,0,3,1.5,2,1\n")
    with pytest.raises(ResinLearnError, match=r"bad.csv:2:4: .*'over\(crossing\)': 1.5 is not in \[0, 1\]"):
        read_table(bad, prog)
    bad.write_text("burglary,speed,alarm\n1,3,1\n")
    with pytest.raises(ResinLearnError, match=r"bad.csv:1: .*missing column\(s\) 'distance.*'over\(crossing\)'.*'quake'"):
        read_table(bad, prog)
    bad.write_text("burglary,quake,speed,over(crossing),distance(crossing)\n1,0,3,0.5,2\n")
    with pytest.raises(ResinLearnError, match=r"'alarm' \(the observed target, 0/1\)"):
        read_table(bad, prog)
    bad.write_text("burglary,quake,speed,over(crossing),distance(crossing),alarm\n1,0,3,0.5\n")
    with pytest.raises(ResinLearnError, match=r"bad.csv:2: .*row has 4 fields"):
        read_table(bad, prog)


def test_cli_errors_are_one_line_exit_2(tmp_path: Path, capsys) -> None:
    rules = tmp_path / "alarm.resin"
    rules.write_text(NOISY_OR)
    bad = tmp_path / "t.csv"
    bad.write_text("burglary,alarm\n1,1\n")
    assert main(["learn", str(rules), "--table", str(bad), "-o", str(tmp_path / "o.resin")]) == 2
    err = capsys.readouterr().err
    assert "t.csv:1: error: missing column(s)" in err and not (tmp_path / "o.resin").exists()
    assert main(["learn", str(rules), "--table", str(bad), "-o", "x", "--fix", "nope#0"]) == 2
    assert "no clause parameter 'nope#0'" in capsys.readouterr().err
    assert main(["learn", "pedestrians", "--table", str(bad), "-o", "x"]) == 2  # no P(...) clause
    assert "nothing to learn" in capsys.readouterr().err
    assert main(["learn", str(rules), "-o", "x"]) == 2


def test_shipped_programs_have_no_weights_to_learn() -> None:
    assert load_rules("pedestrians").parameters == {}


def test_tracs_rules_learn_through_the_console_script(table: Path, tmp_path: Path, capsys) -> None:
    from tracs_plugins.cli import main as tracs

    rules = tmp_path / "alarm.resin"
    rules.write_text(NOISY_OR)
    out = tmp_path / "o.resin"
    assert tracs(["rules", "learn", str(rules), "--table", str(table), "-o", str(out), "--no-progress"]) == 0
    assert "at the start" in capsys.readouterr().out and out.is_file()
    assert tracs(["rules", "learn", str(rules), "--table", str(tmp_path / "none.csv"), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "none.csv" in err[0] and "cannot read the table" in err[0]
