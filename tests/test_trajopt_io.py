"""The motion dataset file round-trips and refuses bad, truncated and other-version files."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from apt_warp.layouts import MOTION_STATE, TORQUE_DIM
from apt_warp.trajopt.io import (
    FORMAT_VERSION,
    MotionDataset,
    MotionDatasetError,
    load_motion_dataset,
    save_motion_dataset,
)


def _fields(n_traj: int = 3, length: int = 5) -> dict:
    rng = np.random.default_rng(0)
    t = n_traj * length
    return dict(
        states=rng.normal(size=(t, MOTION_STATE.dim)),
        torques=rng.normal(size=(t, TORQUE_DIM)),
        start=np.arange(n_traj) * length,
        length=np.full(n_traj, length),
        gait=np.arange(n_traj) % 2,
        speed=np.linspace(-1.0, 5.0, n_traj),
        height=np.full(n_traj, 0.47),
        stance=np.full(n_traj, 0.15),
        swing=np.full(n_traj, 0.18),
        residual=np.full(n_traj, 1e-12),
    )


def test_round_trip_keeps_values_dtypes_and_meta(tmp_path):
    f = _fields()
    path = save_motion_dataset(tmp_path / "m.npz", **f, meta={"seed": 3, "grid": {"speeds": [1, 2]}})
    ds = load_motion_dataset(path)
    assert isinstance(ds, MotionDataset)
    assert ds.states.dtype == np.float32 and ds.torques.dtype == np.float32
    assert ds.start.dtype == np.int64 and ds.length.dtype == np.int64 and ds.gait.dtype == np.int8
    np.testing.assert_allclose(ds.states, f["states"].astype(np.float32))
    np.testing.assert_array_equal(ds.gait, f["gait"])
    assert ds.meta["seed"] == 3 and ds.meta["grid"] == {"speeds": [1, 2]}
    assert ds.meta["format_version"] == FORMAT_VERSION
    s, tq = ds.trajectory(1)
    np.testing.assert_allclose(s, f["states"][5:10].astype(np.float32))
    assert tq.shape == (5, TORQUE_DIM)


def test_missing_file_names_the_task(tmp_path):
    with pytest.raises(FileNotFoundError, match="--task dataset"):
        load_motion_dataset(tmp_path / "nope.npz")


def test_other_version_is_refused(tmp_path):
    path = save_motion_dataset(tmp_path / "m.npz", **_fields())
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["format_version"] = np.int64(FORMAT_VERSION + 1)
    arrays["meta"] = np.array(json.dumps({"format_version": FORMAT_VERSION + 1}))
    np.savez(path, **arrays)
    with pytest.raises(MotionDatasetError, match=f"version {FORMAT_VERSION + 1}"):
        load_motion_dataset(path)


@pytest.mark.parametrize("keep", [0.3, 0.9])
def test_truncated_file_is_refused(tmp_path, keep):
    path = save_motion_dataset(tmp_path / "m.npz", **_fields(20, 30))
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(MotionDatasetError, match="truncated"):
        load_motion_dataset(path)


def test_foreign_npz_and_inconsistent_index_are_refused(tmp_path):
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(MotionDatasetError, match="missing keys"):
        load_motion_dataset(other)
    f = _fields()
    f["length"] = f["length"] + 1  # last trajectory runs past the end of states
    with pytest.raises(MotionDatasetError, match="outside"):
        save_motion_dataset(tmp_path / "bad.npz", **f)
    not_zip = tmp_path / "junk.npz"
    not_zip.write_bytes(b"not a zip file at all")
    with pytest.raises(MotionDatasetError):
        load_motion_dataset(not_zip)
    assert not zipfile.is_zipfile(not_zip)
