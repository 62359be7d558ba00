"""TVAE data handling: windows stay inside one trajectory, splits are stratified and nested."""

import numpy as np
import pytest
import torch

from apt_warp.layouts import GAIT_ID
from apt_warp.tvae.data import split_trajectories, to_tensors, window_rows
from apt_warp.tvae.synthetic import make_synthetic_motion


def test_windows_wrap_inside_their_cycle_and_never_cross_trajectories():
    start, length = torch.tensor([0, 5, 9]), torch.tensor([5, 4, 6])
    rows, traj = window_rows(start, length, frames=3, wrap=True)
    assert rows.shape == (15, 3)  # one window per row
    expected = []
    for s, n in zip(start.tolist(), length.tolist()):
        expected += [[s + (t + k) % n for k in range(3)] for t in range(n)]
    assert rows.tolist() == expected
    assert torch.all(rows >= start[traj][:, None]) and torch.all(rows < (start + length)[traj][:, None])
    assert sorted(rows[:, 0].tolist()) == list(range(15))


def test_windows_without_wrap_are_consecutive_rows():
    start, length = torch.tensor([0, 5, 9]), torch.tensor([5, 2, 6])
    rows, traj = window_rows(start, length, frames=3, wrap=False)
    assert rows.shape == (3 + 0 + 4, 3)
    assert torch.all(rows[:, 1:] - rows[:, :-1] == 1)
    assert torch.all(rows[:, -1] < (start + length)[traj])
    assert 1 not in traj.tolist()  # a trajectory shorter than 3 frames gives no window


def test_split_is_stratified_nested_and_keeps_validation_fixed():
    gait = torch.tensor([0] * 100 + [1] * 60)
    tr1, va1 = split_trajectories(gait, 0.1, 0.01, seed=3)
    tr10, va10 = split_trajectories(gait, 0.1, 0.1, seed=3)
    tr100, va100 = split_trajectories(gait, 0.1, 1.0, seed=3)
    assert va1.tolist() == va10.tolist() == va100.tolist()
    assert set(tr1.tolist()) <= set(tr10.tolist()) <= set(tr100.tolist())
    assert not set(tr100.tolist()) & set(va100.tolist())
    assert len(tr100) + len(va100) == 160
    assert {int(gait[i]) for i in tr1} == {0, 1}  # every gait keeps a training trajectory
    assert (gait[va100] == 0).sum() == 10 and (gait[va100] == 1).sum() == 6
    assert split_trajectories(gait, 0.1, 0.5, seed=4)[1].tolist() != va100.tolist()


def test_to_tensors_keeps_only_decoder_gaits():
    ds = make_synthetic_motion(trajectories_per_gait=3, gaits=("trot", "pace", "bound"), seed=0)
    data = to_tensors(ds, "cpu")
    assert data.num_trajectories == 6
    assert set(data.gait.tolist()) == {GAIT_ID["trot"], GAIT_ID["bound"]}
    assert data.states.dtype == torch.float32 and data.states.shape == (len(ds.states), 69)
    keep = np.isin(ds.gait, [0, 1])
    assert data.start.tolist() == ds.start[keep].tolist()


def test_to_tensors_rejects_a_bad_layout():
    ds = make_synthetic_motion(trajectories_per_gait=2)
    ds.states = ds.states[:, :68]
    with pytest.raises(ValueError, match="69"):
        to_tensors(ds)
