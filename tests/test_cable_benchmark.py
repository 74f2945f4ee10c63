"""The random-path statistics of benchmarks/cable_throughput.py (NaN count, drag/clip split)."""

from types import SimpleNamespace

import numpy as np
from script_modules import load

from mjxassembly.envs import cable_scene

cable_throughput = load("benchmarks/cable_throughput.py")


def test_random_path_stats_split_drag_and_clip_samples_and_count_failures():
    layout = cable_scene.CellLayout()
    (c1x, c1y), _ = layout.clips  # (0.5, -0.1)
    far = (c1x + 0.10, c1y, 0.05)  # 10 cm from clip 1, > 0.3 m from clip 2: a drag sample
    near = (c1x + 0.01, c1y, 0.01)  # 1 cm from clip 1 (<= 3 cm): a clip sample
    tcp = np.array([[far, far, near, near]] * 3)
    # Path 0: |F| = 1, 3 (drag) and 10, 20 (clip), each along one axis.
    f0 = np.array([[1.0, 0, 0], [0, 3.0, 0], [0, 0, 10.0], [20.0, 0, 0]])
    f1 = np.full((4, 3), np.nan)  # diverged: non-finite forces, not reached
    f2 = np.ones((4, 3))  # unreachable: finite but excluded from the force statistics
    out = SimpleNamespace(
        forces=np.stack([f0, f1, f2]), tcp=tcp,
        reached=np.array([True, False, False]), diverged=np.array([False, True, False]),
        inserted=np.array([[True, False], [False, False], [True, False]]))
    stats = cable_throughput.RandomPathStats(layout, clip_radius=0.03)
    stats.add(out, target_clip=0, wall_s=2.0)
    s = stats.summary()
    assert (s["paths"], s["diverged"], s["nonfinite_forces"], s["unreached"]) == (3, 1, 1, 2)
    assert s["inserted_target_clip"] == 1  # path 2 lies in the clip but was not reached
    # Only path 0 enters: drag median of (1, 3) = 2, drag peak 3, clip peak max(10, 20) = 20.
    assert s["drag_median_N"]["median"] == 2.0 and s["drag_median_N"]["n"] == 1
    assert s["drag_peak_N"]["max"] == 3.0
    assert s["clip_peak_N"]["median"] == 20.0
    assert s["wall_s"] == 2.0
