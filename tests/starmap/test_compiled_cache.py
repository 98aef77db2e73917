"""The compiled kernels load from numba's cache in a new process (a cached recursive function
crashed the process on load once), and give the same answers as the process that compiled them."""

from __future__ import annotations

import subprocess
import sys

_SCRIPT = """
import numpy as np
from tracs_plugins.starmap import compiled as C
from tracs_plugins.starmap import compiled_agents, compiled_distance, compiled_inside, compiled_moments

rng = np.random.default_rng(0)
centers = np.cumsum(rng.normal(0, 0.5, (70, 2)), axis=0)
offsets = rng.normal(0, 0.3, (16, 2))
edges = np.concatenate([rng.uniform(-5, 5, (40, 2)), rng.uniform(-5, 5, (40, 2))], axis=1)
out = [
    compiled_distance.nearest_distance_blocks(centers, offsets, edges, np.ones(70, dtype=bool), 1.0, 10).sum(),
    sum(a.sum() for a in compiled_inside.inside_flips(centers, offsets, edges, 1.0, 10)),
    compiled_agents.agent_min_distance(centers[:60].reshape(6, 10, 2), rng.normal(0, 3, (4, 10, 2)), np.ones((4, 10)),
                                       rng.normal(0, 1, (4, 16, 2)), np.ones((4, 10), dtype=bool), 0.5, 99.0).sum(),
    sum(m.sum() for m in compiled_moments.sample_moments(rng.random((30, 200)), 0, True)),
    sum(m.sum() for m in compiled_moments.sample_moments(rng.random((30, 16)) < 0.5, 0, False)),
    sum(np.asarray(a, dtype=float).sum() for a in C.nearest_candidates(0.0, 0.0, 2.0, 1.0, edges, np.arange(40) // 4, 10)),
    C.boxes_meeting(np.concatenate([edges[:, :2], edges[:, :2] + 1], axis=1), -1.0, -1.0, 1.0, 1.0).sum(),
    sum(C.box_of_two(centers, centers + 1)),
    C.point_edge_distances(0.5, -0.5, edges).sum(),
]
print(repr([float(v) for v in out]))
"""


def test_kernels_load_from_the_cache_in_a_new_process() -> None:
    runs = [subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True, timeout=300) for _ in range(2)]
    for run in runs:
        assert run.returncode == 0, run.stderr[-2000:]
    assert runs[0].stdout == runs[1].stdout  # the cached code gives the compiled code's numbers
