"""Per-voxel position records (Simulator.run(..., record_frames=K)): bounded, evenly spread
frames of every filled voxel's centre, the last one the engine's final state."""
import numpy as np
import pytest

from taichi_softbot import Morphology, SimulationError, Simulator, load_preset
from taichi_softbot.engines.base import frame_steps

PHYS = load_preset("physical")


def _centres(pos, shape, voxels, n=1):
    """Voxel centres from node positions [N, 3]: the mean of each voxel's 8 corners (grid
    nodes: the morphologies here have no edge or corner contact, so no further node copy)."""
    nx, ny, nz = (n * s for s in shape)
    grid = pos[:(nx + 1) * (ny + 1) * (nz + 1)].reshape(nx + 1, ny + 1, nz + 1, 3)
    c = n * voxels
    return np.mean([grid[c[:, 0] + n * a, c[:, 1] + n * b, c[:, 2] + n * d]
                    for a in (0, 1) for b in (0, 1) for d in (0, 1)], axis=0)


def test_frame_steps_are_bounded_even_and_end_at_the_last_step():
    for n_last, k in ((72_000, 300), (10, 300), (5, 1), (1000, 7)):
        s = frame_steps(n_last, k)
        assert len(s) <= k and s[-1] == n_last and s == sorted(set(s))
        if k > 1 and n_last >= k:
            assert s[0] == 0 and len(s) == k and np.ptp(np.diff(s)) <= 1


@pytest.mark.slow
def test_a_72k_step_run_keeps_at_most_k_frames_the_last_the_final_state():
    """The physical preset's full run (0.1 s settle + 0.5 s drive, 72 500 steps) of a small
    clamped bar: K = 40 frames, [B, F, V, 3] float32, the first the rest centres, the last
    the engine's final node positions averaged over each voxel's corners; the traced free end
    (the x = nx-1 face's centroid) is the mean of that face's recorded voxels."""
    m = Morphology(np.where(np.arange(5)[:, None, None] % 2 == 0, 3, 1) *
                   np.ones((5, 2, 2), np.uint8), name="bar")
    sim = Simulator(PHYS)
    K = 40
    res = sim.run([m, m], np.random.default_rng(0).random((2,) + m.shape), record_frames=K)
    assert res.steps > 72_000
    B, F, V, _ = res.frames.shape
    assert (B, V) == (2, m.n_voxels) and F <= K and res.frames.dtype == np.float32
    assert res.frames.nbytes == B * F * V * 12                  # O(K V), not O(steps)
    assert res.frame_times[0] == 0 and res.frame_times[-1] == res.trace[0, -1, 0]
    assert np.all(np.diff(res.frame_times) > 0)
    vox = res.frame_voxels[0]
    L = PHYS.voxel_size
    np.testing.assert_array_equal(res.frames[:, 0], np.float32((vox + 0.5) * L)[None].repeat(2, 0))
    eng = sim.engine_for(2, m.shape)
    final = eng.positions()
    for b in range(2):
        np.testing.assert_array_equal(res.frames[b, -1], np.float32(_centres(final[b], m.shape,
                                                                             vox)))
    face = vox[:, 0] == m.shape[0] - 1
    np.testing.assert_allclose(res.frames[:, -1][:, face].mean(axis=1), res.trace[:, -1, 1:],
                               rtol=0, atol=1e-7)
    assert np.ptp(res.frames[0, :, :, 2]) > 1e-4                    # it moved (sag, drive)


@pytest.mark.slow
def test_refined_lattice_records_the_voxels_own_corners_and_bad_requests_are_refused():
    p = PHYS.replace(nodes_per_edge=2, settle_time=0.0, duration=2e-3, sample_interval=5e-4)
    mats = np.zeros((3, 2, 2), np.uint8)
    mats[:, 0, 0] = 3
    mats[0, 1, 0] = 1
    m = Morphology(mats, name="ell")
    sim = Simulator(p)
    res = sim.run(m, np.zeros(m.shape), record_frames=5)
    final = sim.engine_for(1, m.shape).positions()[0]
    np.testing.assert_array_equal(res.frames[0, -1],
                                  np.float32(_centres(final, m.shape, res.frame_voxels[0], n=2)))
    assert res.frames.shape == (1, 5, 4, 3)
    plain = sim.run(m, np.zeros(m.shape))
    assert plain.frames is None and np.array_equal(plain.trace, res.trace)   # no side effect
    for bad in (0, -3, 10_000, 2.5, True):
        with pytest.raises(SimulationError, match="record_frames must be an integer"):
            sim.run(m, np.zeros(m.shape), record_frames=bad)
    with pytest.raises(SimulationError, match="cannot record per-voxel frames"):
        Simulator("paper", engine="mpm").run(m, np.zeros(m.shape), record_frames=3)
