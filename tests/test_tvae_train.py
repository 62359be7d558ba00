"""TVAE training: gait-separated decoders, checkpoint resume, artefact round trip, time budget."""

import json
from dataclasses import replace

import torch

from apt_warp.layouts import GAIT_ID
from apt_warp.tvae.artifact import load_models, load_payload
from apt_warp.tvae.config import TVAENetConfig, TVAETrainConfig
from apt_warp.tvae.data import to_tensors
from apt_warp.tvae.frozen import FrozenDecoders
from apt_warp.tvae.runner import TVAERunner
from apt_warp.tvae.synthetic import make_synthetic_motion
from apt_warp.tvae.trainer import decoder_epoch, latent_targets

torch.set_num_threads(1)
NET = TVAENetConfig(d_model=16, num_heads=4, ff_dim=16)
CFG = TVAETrainConfig(batch_size=64, encoder_epochs=2, decoder_epochs=1, steps_per_epoch=4, val_fraction=0.2,
                      pca_points=200, log_every_steps=2)


def _runner(tmp_path, cfg=CFG, seed=0, name="run", data=None):
    data = data or to_tensors(make_synthetic_motion(trajectories_per_gait=12, seed=0), "cpu")
    return TVAERunner(data, NET, cfg, tmp_path / name, seed=seed, dataset_info={"sha256": "abc"}, progress=False,
                      log=lambda *_: None)


def test_decoder_of_one_gait_never_reads_the_other_gaits_rows(tmp_path):
    r = _runner(tmp_path, cfg=replace(CFG, decoder_epochs=0))
    r.run()
    trot_w = r._gait_windows(r.train_w, "trot")
    trot_traj = set(torch.nonzero(r.data.gait == GAIT_ID["trot"]).flatten().tolist())
    assert len(trot_w) > 0 and set(trot_w.traj.tolist()) <= trot_traj
    bound_rows = torch.cat([torch.arange(s, s + n) for s, n, g in zip(r.data.start, r.data.length, r.data.gait)
                            if g == GAIT_ID["bound"]])
    assert not set(trot_w.rows.flatten().tolist()) & set(bound_rows.tolist())
    # poison every bound row: trot decoder training stays finite, bound training does not
    r.data.states[bound_rows] = float("nan")
    r.data.torques[bound_rows] = float("nan")
    cfg = replace(CFG, steps_per_epoch=None)
    targets = latent_targets(r.model, r.data, trot_w)
    dec = r.decoders["trot"]
    dec.torque_norm.fit(r.data.torques[trot_w.rows[:, 0]])
    stats = decoder_epoch(dec, r.dec_optim["trot"], targets, cfg, r.generator)
    assert torch.isfinite(torch.tensor(stats["loss"]))
    assert all(torch.isfinite(p).all() for p in dec.parameters())
    assert torch.isfinite(dec.torque_norm.std).all()
    bound_t = latent_targets(r.model, r.data, r._gait_windows(r.train_w, "bound"))
    bad = decoder_epoch(r.decoders["bound"], r.dec_optim["bound"], bound_t, cfg, r.generator)
    assert not torch.isfinite(torch.tensor(bad["loss"]))  # the poison is effective


def test_resume_from_a_checkpoint_gives_the_same_weights(tmp_path):
    whole = _runner(tmp_path, name="whole")
    whole.run()
    part = _runner(tmp_path, cfg=replace(CFG, encoder_epochs=1, decoder_epochs=0), name="part")
    part.run()
    cont = _runner(tmp_path, name="part")
    cont.resume(tmp_path / "part" / "checkpoint.pt")
    assert cont.done["encoder"] == 1
    cont.run()
    for a, b in zip(whole.model.state_dict().values(), cont.model.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-6)
    for g in ("trot", "bound"):
        for a, b in zip(whole.decoders[g].state_dict().values(), cont.decoders[g].state_dict().values()):
            torch.testing.assert_close(a, b, rtol=0, atol=1e-6)
    assert [h["epoch"] for h in cont.history["encoder"]] == [1, 2]


def test_resume_refuses_another_dataset_or_split(tmp_path):
    r = _runner(tmp_path, cfg=replace(CFG, encoder_epochs=1, decoder_epochs=0))
    r.run()
    other = _runner(tmp_path, name="o")
    other.dataset_info = {"sha256": "def"}
    try:
        other.resume(tmp_path / "run" / "checkpoint.pt")
    except ValueError as e:
        assert "sha256" in str(e)
    else:
        raise AssertionError("resume accepted a checkpoint of another dataset")
    frac = _runner(tmp_path, cfg=replace(CFG, data_fraction=0.5), name="f")
    try:
        frac.resume(tmp_path / "run" / "checkpoint.pt")
    except ValueError as e:
        assert "data_fraction" in str(e)
    else:
        raise AssertionError("resume accepted another data fraction")


def test_artifact_reproduces_the_torques_and_carries_normalisers(tmp_path):
    r = _runner(tmp_path)
    summary = r.run()
    path = tmp_path / "run" / "apt_module.pt"
    payload = load_payload(path)
    assert {"encoder", "decoders", "net_config", "train_config", "dataset", "metrics"} <= set(payload)
    assert "state_norm.mean" in payload["encoder"] and "torque_norm.std" in payload["decoders"]["bound"]
    assert "optim" not in payload
    model, decs = load_models(path)
    g = torch.Generator().manual_seed(0)
    states = r.data.states[r.train_w.rows[:50]]
    with torch.no_grad():
        r.model.eval()
        torch.testing.assert_close(model.encoder(states), r.model.encoder(states), rtol=0, atol=0)
        z = torch.randn(50, 16, generator=g)
        gait = torch.randint(0, 2, (50,), generator=g)
        ref = torch.stack([r.decoders["trot"](z), r.decoders["bound"](z)])[gait, torch.arange(50)]
        for name in ("trot", "bound"):
            assert torch.equal(decs[name](z), r.decoders[name](z))
    frozen = FrozenDecoders.from_artifact(path, "cpu")
    out = frozen(z, gait)
    active = [i for i in range(12) if i % 3]
    assert (out[:, active] - ref[:, active]).abs().max() <= 1e-5 * ref.abs().max()
    assert torch.all(out[:, [0, 3, 6, 9]] == 0)
    # the summary reports per-gait torque errors and the files exist
    disk = json.loads((tmp_path / "run" / "summary.json").read_text())
    for name in ("trot", "bound"):
        te = disk["torque_error"][name]["mean_z"]
        assert te["rmse_Nm"] > 0 and len(te["rmse_per_joint_Nm"]) == 12
    assert disk["final"]["encoder"]["epoch"] == 2 == summary["progress"]["encoder"]
    # the reported trot RMSE (z = mu, held-out windows) equals a direct computation
    val = r._gait_windows(r.val_w, "trot")
    with torch.no_grad():
        mu, _ = model.encoder(r.data.states[val.rows])
        pred = decs["trot"](mu)
    pred[:, [0, 3, 6, 9]] = 0
    want = (pred - r.data.torques[val.rows[:, 0]]).double().square().mean(0).sqrt()
    got = torch.tensor(disk["torque_error"]["trot"]["mean_z"]["rmse_per_joint_Nm"], dtype=torch.float64)
    torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-6)
    assert disk["torque_error"]["trot"]["split"] == "val"
    assert (tmp_path / "run" / "latent_pca.png").stat().st_size > 10_000
    assert any((tmp_path / "run" / "tb").iterdir())


def test_time_budget_cuts_each_stage_but_every_network_gets_a_step(tmp_path):
    cfg = replace(CFG, encoder_epochs=50, decoder_epochs=50, steps_per_epoch=None, time_budget_s=1e-3)
    r = _runner(tmp_path, cfg=cfg)
    s = r.run()
    assert s["progress"]["encoder"] == 1 and s["progress"]["decoders"] == {"trot": 1, "bound": 1}
    for stage in ("encoder", "decoder_trot", "decoder_bound"):
        assert r.history[stage][-1]["steps"] == 1 and r.history[stage][-1]["partial"]
    unlimited = _runner(tmp_path, cfg=replace(cfg, encoder_epochs=1, decoder_epochs=1, time_budget_s=None), name="u")
    unlimited.run(finish=False)
    assert unlimited.history["encoder"][-1]["steps"] > 1 and not unlimited.history["encoder"][-1]["partial"]


def test_data_fraction_trains_on_a_subset_but_normalises_like_the_full_set(tmp_path):
    data = to_tensors(make_synthetic_motion(trajectories_per_gait=30, seed=0), "cpu")
    full = _runner(tmp_path, cfg=replace(CFG, encoder_epochs=0, decoder_epochs=0), name="a", data=data)
    part = _runner(tmp_path, cfg=replace(CFG, encoder_epochs=0, decoder_epochs=0, data_fraction=0.1), name="b", data=data)
    full._fit_normalisers()
    part._fit_normalisers()
    assert len(part.train_traj) == 2 * 3 and len(full.train_traj) == 2 * 24
    assert part.val_traj.tolist() == full.val_traj.tolist()
    assert torch.equal(part.model.encoder.state_norm.mean, full.model.encoder.state_norm.mean)
    own = _runner(tmp_path, cfg=replace(CFG, data_fraction=0.1, normalise_on_full_train=False), name="c", data=data)
    own._fit_normalisers()
    assert not torch.equal(own.model.encoder.state_norm.mean, full.model.encoder.state_norm.mean)
