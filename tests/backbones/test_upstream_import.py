"""Upstream checkouts are imported side by side without touching the user's own modules."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

from backbones.preprocess_cache import PreprocessCache
from backbones.upstream import UpstreamError, UpstreamRepo, import_upstream, resolve_root, upstream_context


def _checkout(root: Path, value: str) -> Path:
    """A minimal repository with a top-level ``src`` package, as DeMo and Polaris have."""
    (root / "src" / "model").mkdir(parents=True)
    (root / "src" / "__init__.py").write_text(f"VALUE = {value!r}\n")
    (root / "src" / "model" / "__init__.py").write_text("from src import VALUE\nfrom .net import Net\n")
    (root / "src" / "model" / "net.py").write_text("import sys\nclass Net:\n    def where(self):\n"
                                                   "        return sys.modules.get('src')\n")
    (root / "marker.py").write_text("")
    return root


def _repo(name: str) -> UpstreamRepo:
    return UpstreamRepo(name=name, github=f"someone/{name}", env_var=f"TRACS_{name.upper()}_ROOT",
                        marker="marker.py", packages=("src",))


def test_two_checkouts_with_the_same_package_names_live_side_by_side(tmp_path, monkeypatch) -> None:
    user_src = type(sys)("src")  # the user's own `src`, imported before
    monkeypatch.setitem(sys.modules, "src", user_src)
    a = import_upstream(_repo("A"), _checkout(tmp_path / "a", "a"), ["src.model"])["src.model"]
    b = import_upstream(_repo("B"), _checkout(tmp_path / "b", "b"), ["src.model"])["src.model"]
    assert (a.VALUE, b.VALUE) == ("a", "b")
    assert sys.modules["src"] is user_src and str(tmp_path) not in " ".join(sys.path)
    # a library that looks the class's module up by name sees the checkout's inside the context
    with upstream_context(_repo("A"), tmp_path / "a"):
        assert a.Net().where().VALUE == "a"
    assert sys.modules["src"] is user_src
    # imported once per checkout
    assert import_upstream(_repo("A"), tmp_path / "a", ["src.model"])["src.model"] is a


def test_a_missing_third_party_package_is_named(tmp_path) -> None:
    root = _checkout(tmp_path / "c", "c")
    (root / "src" / "needs.py").write_text("import a_package_nobody_has\n")
    with pytest.raises(UpstreamError, match="a_package_nobody_has"):
        import_upstream(_repo("C"), root, ["src.needs"])
    assert "src" not in sys.modules or not str(getattr(sys.modules["src"], "__file__", "")).startswith(str(tmp_path))


def test_checkout_errors_say_how_to_fix_them(tmp_path, monkeypatch) -> None:
    repo = _repo("D")
    monkeypatch.delenv(repo.env_var, raising=False)
    with pytest.raises(UpstreamError, match="TRACS_D_ROOT.*git clone https://github.com/someone/D"):
        resolve_root(repo, None)
    monkeypatch.setenv(repo.env_var, str(tmp_path))
    with pytest.raises(UpstreamError, match=r"from TRACS_D_ROOT\) is not a someone/D checkout"):
        resolve_root(repo, None)
    assert resolve_root(repo, str(_checkout(tmp_path / "d", "d"))) == (tmp_path / "d").resolve()


def test_preprocess_cache_builds_once_and_notices_edits(tmp_path) -> None:
    folder = tmp_path / "scene"
    folder.mkdir()
    (folder / "scenario.parquet").write_bytes(b"1")
    calls = []

    def build(f: Path) -> dict:
        calls.append(f)
        return {"x": torch.tensor([len(calls)])}

    cache = PreprocessCache({"upstream": "test"}, cache_dir=tmp_path / "cache")
    assert cache.get(folder, build)["x"].item() == 1 and cache.get(folder, build)["x"].item() == 1
    again = PreprocessCache({"upstream": "test"}, cache_dir=tmp_path / "cache")  # a new process: from disk
    assert again.get(folder, build)["x"].item() == 1 and again.misses == 0
    other = PreprocessCache({"upstream": "test", "steps": 30}, cache_dir=tmp_path / "cache")  # other settings
    assert other.get(folder, build)["x"].item() == 2
    (folder / "scenario.parquet").write_bytes(b"22")  # an edited scenario is built again
    assert cache.get(folder, build)["x"].item() == 3
    # a truncated file on disk is rebuilt, not fatal
    for path in (tmp_path / "cache").rglob("*.pt"):
        path.write_bytes(b"broken")
    fresh = PreprocessCache({"upstream": "test"}, cache_dir=tmp_path / "cache")
    assert fresh.get(folder, build)["x"].item() == 4


def test_tracs_test_without_a_checkout_is_one_line_saying_what_to_set(monkeypatch, capsys) -> None:
    from tracs_plugins.lightning.cli import main

    config = Path(__file__).resolve().parents[2] / "configs" / "backbone" / "qcnet.yaml"
    monkeypatch.delenv("TRACS_QCNET_ROOT", raising=False)
    assert main(["test", "--config", str(config)]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("tracs test: error: QCNet: no checkout given") and "TRACS_QCNET_ROOT" in err
