"""The prediction cache keeps the backbone's other-agent predictions (``Forecast.other_agents``)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from tracs_plugins.cache import (
    CHUNK_KEYS,
    OTHER_AGENT_KEYS,
    CacheError,
    chunk_from_forecast,
    load_cache,
    read_chunk,
    write_chunk,
)
from tracs_plugins.contracts import Forecast, GroundTruth, OtherAgentsForecast

K, T, D = 3, 5, 4


def _forecast(ids: list[str], agents: int | None, seed: int) -> tuple[Forecast, GroundTruth]:
    g = torch.Generator().manual_seed(seed)
    b = len(ids)
    other = None
    if agents is not None:
        other = OtherAgentsForecast(
            positions=torch.randn(b, agents, T, 2, generator=g, dtype=torch.float64) * 10.0,
            valid=torch.rand(b, agents, generator=g) > 0.3,
            agent_class=torch.randint(-1, 5, (b, agents), generator=g),
        )
    fc = Forecast(ids, [f"t_{s}" for s in ids], torch.randint(0, 5, (b,), generator=g),
                  torch.randn(b, K, T, 2, generator=g), torch.softmax(torch.randn(b, K, generator=g), -1),
                  torch.randn(b, D, generator=g), torch.randn(b, D, generator=g), other_agents=other)
    truth = GroundTruth(torch.randn(b, T, 2, generator=g), torch.ones(b, T, dtype=torch.bool))
    return fc, truth


def _write(cache: Path, parts: list[tuple[list[str], int | None]]) -> list[Forecast]:
    out = []
    for i, (ids, agents) in enumerate(parts):
        fc, truth = _forecast(ids, agents, seed=i)
        write_chunk(cache, i, chunk_from_forecast(fc, truth))
        out.append(fc)
    return out


def test_chunk_holds_the_other_agents(tmp_path: Path) -> None:
    fc, truth = _forecast(["a", "b"], 4, seed=0)
    chunk = read_chunk(write_chunk(tmp_path, 0, chunk_from_forecast(fc, truth)))
    assert set(chunk) == set(CHUNK_KEYS) | set(OTHER_AGENT_KEYS)
    oa = fc.other_agents
    assert chunk["other_positions"].dtype == torch.float64 and chunk["other_valid"].dtype == torch.bool
    assert chunk["other_class"].dtype == torch.long
    torch.testing.assert_close(chunk["other_positions"], oa.positions.double())
    assert torch.equal(chunk["other_valid"], oa.valid) and torch.equal(chunk["other_class"], oa.agent_class)
    plain, _ = _forecast(["a"], None, seed=0)
    assert set(chunk_from_forecast(plain, GroundTruth(truth.positions[:1], truth.valid[:1]))) == set(CHUNK_KEYS)


def test_round_trip_pads_agents_and_deduplicates(tmp_path: Path) -> None:
    # chunk 1 repeats "b" (DistributedSampler padding): its row there is dropped
    written = _write(tmp_path, [(["a", "b"], 2), (["c", "b", "d"], 5), (["e"], 0)])
    cached = load_cache(tmp_path)
    assert cached.forecast.scenario_id == ["a", "b", "c", "d", "e"]
    oa = cached.forecast.other_agents
    assert oa is not None and tuple(oa.positions.shape) == (5, 5, T, 2)
    assert tuple(oa.valid.shape) == (5, 5) and tuple(oa.agent_class.shape) == (5, 5)
    # (chunk, row, agents) of each kept row
    source = [(0, 0, 2), (0, 1, 2), (1, 0, 5), (1, 2, 5), (2, 0, 0)]
    for row, (c, r, a) in enumerate(source):
        want = written[c].other_agents
        torch.testing.assert_close(oa.positions[row, :a], want.positions[r].double())
        assert torch.equal(oa.valid[row, :a], want.valid[r])
        assert torch.equal(oa.agent_class[row, :a], want.agent_class[r])
        # padding slots: invalid, class -1, positions 0
        assert not oa.valid[row, a:].any()
        assert (oa.agent_class[row, a:] == -1).all() and (oa.positions[row, a:] == 0).all()
        assert torch.equal(cached.forecast.trajectories[row], written[c].trajectories[r])
    # without de-duplication every row stays, in order
    every = load_cache(tmp_path, deduplicate=False)
    assert every.forecast.scenario_id == ["a", "b", "c", "b", "d", "e"]
    assert tuple(every.forecast.other_agents.positions.shape) == (6, 5, T, 2)
    torch.testing.assert_close(every.forecast.other_agents.positions[3], written[1].other_agents.positions[1].double())
    # rows() slices the loaded other agents with the rest
    part = cached.forecast.rows(1, 3)
    assert torch.equal(part.other_agents.valid, oa.valid[1:3])


def test_old_chunks_without_the_keys_load_as_before(tmp_path: Path) -> None:
    written = _write(tmp_path, [(["a", "b"], None), (["c"], None)])
    for path in sorted(tmp_path.glob("chunk_*.pt")):
        assert not set(OTHER_AGENT_KEYS) & set(read_chunk(path))
    cached = load_cache(tmp_path)
    assert cached.forecast.other_agents is None and cached.forecast.scenario_id == ["a", "b", "c"]
    assert torch.equal(cached.forecast.trajectories, torch.cat([w.trajectories for w in written]))


@pytest.mark.parametrize("first_has", [True, False])
def test_mixed_chunks_are_refused(tmp_path: Path, first_has: bool) -> None:
    _write(tmp_path, [(["a"], 2 if first_has else None), (["b"], 2 if first_has else None),
                      (["c"], None if first_has else 3)])
    with pytest.raises(CacheError, match="chunk_00002.pt") as err:
        load_cache(tmp_path)
    message = str(err.value)
    assert "chunk_00000.pt" in message and "re-run `tracs predict` into an empty folder" in message
    assert ("lacks" if first_has else "has") in message.split("chunk_00002.pt", 1)[1]


def test_a_chunk_with_only_some_other_agent_keys_is_refused(tmp_path: Path) -> None:
    fc, truth = _forecast(["a"], 2, seed=0)
    chunk = chunk_from_forecast(fc, truth)
    del chunk["other_class"]
    with pytest.raises(CacheError, match="other_class"):
        write_chunk(tmp_path, 0, chunk)
    path = tmp_path / "chunk_00000.pt"
    torch.save(chunk, path)  # written by some other tool, not write_chunk
    with pytest.raises(CacheError, match="chunk_00000.pt.*come together or not at all"):
        read_chunk(path)
    with pytest.raises(CacheError, match="chunk_00000.pt"):
        load_cache(tmp_path)
    bad = chunk_from_forecast(fc, truth)
    bad["other_valid"] = bad["other_valid"][:, :1]
    torch.save(bad, path)
    with pytest.raises(CacheError, match="chunk_00000.pt.*other_valid"):
        read_chunk(path)
