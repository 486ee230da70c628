"""Inference checkpoints: exported from a training run's, they act the same and cannot resume."""

from __future__ import annotations

import hashlib
import json
import shutil

import numpy as np
import pytest
import torch

from multicam_bringup import cli
from multicam_bringup.commands.train import command_line
from multicam_policy.algorithms.learned import LearnedPolicy
from multicam_policy.checkpoint import (
    CheckpointError,
    InferenceCheckpointError,
    export_inference_checkpoint,
    load_checkpoint,
    shipped_checkpoint_path,
)
from multicam_policy.config import LEARNED_ALGORITHMS, default_config
from multicam_policy.toy_env import MatchTargetEnv
from multicam_policy.train import _Run

from helpers.checkpoints import toy_train

pytestmark = pytest.mark.one_core  # one worker process, one thread (helpers/workers.py)

SMALL = {
    "hidden_units": 32,
    "icm_feature_units": 32,
    "conv_channels": 8,
    "episode_frames": 100,
    "action_repeat": 2,
}


def _train(out_dir, frames: int, **options):
    return toy_train("c3", out_dir, frames, command_line=command_line, **options)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A real (tiny) c3 training run: its checkpoint holds Adam moments after ~10 updates."""
    out = tmp_path_factory.mktemp("c3run")
    result = _train(out, 400, config=default_config("c3").replace(**SMALL))
    return result.checkpoint


def _sha256(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_an_export_keeps_every_weight_bit_for_bit_and_drops_the_optimizer(trained, tmp_path):
    lean_path = export_inference_checkpoint(trained, tmp_path / "c3.pt")
    full, lean = load_checkpoint(trained), load_checkpoint(lean_path)
    assert not full.inference_only and full.optimizer_state["state"]
    assert lean.inference_only and lean.optimizer_state is None
    assert lean.model_state.keys() == full.model_state.keys()
    for name, tensor in full.model_state.items():
        assert lean.model_state[name].dtype == tensor.dtype
        assert lean.model_state[name].numpy().tobytes() == tensor.numpy().tobytes(), name
    assert (lean.training_config, lean.scene_config, lean.frames) == (
        full.training_config,
        full.scene_config,
        full.frames,
    )
    source = lean.run.pop("exported_from")
    assert source == {"path": str(trained), "sha256": _sha256(trained)}
    assert lean.run == full.run  # the training commands travel with the weights
    assert lean_path.stat().st_size < 0.5 * trained.stat().st_size


def test_a_lean_checkpoint_acts_exactly_as_the_full_one(trained, tmp_path):
    lean_path = export_inference_checkpoint(trained, tmp_path / "c3.pt")

    def actions(path) -> np.ndarray:
        policy = LearnedPolicy("c3", seed=5, checkpoint=path)
        env = MatchTargetEnv("c3", seed=3, frames=60)
        observation, _ = env.reset(seed=3)
        taken = []
        for _ in range(60):
            taken.append(policy.act(observation))
            observation, *_ = env.step(taken[-1].astype(np.int64) + 1)
        return np.array(taken)

    full, lean = actions(trained), actions(lean_path)
    assert np.array_equal(full, lean)
    assert len({row.tobytes() for row in full}) > 1  # the sequence does exercise the policy


def test_resuming_a_lean_checkpoint_is_refused_naming_the_way_out(trained, tmp_path, capsys):
    run_dir = tmp_path / "run"
    export_inference_checkpoint(trained, run_dir / "c3.pt")
    with pytest.raises(InferenceCheckpointError) as refused:
        _train(run_dir, 800, resume=True)
    message = str(refused.value)
    assert str(run_dir / "c3.pt") in message and str(trained) in message
    assert "--init-from" in message
    assert not (run_dir / "c3_log.csv").exists()  # refused before any worker started
    argv = ["train", "c3", "--resume", "--frames", "800", "--quiet", "--out", str(run_dir)]
    assert cli.main(argv) == 2
    assert "is an inference checkpoint" in capsys.readouterr().err


def test_a_full_checkpoint_resumes_with_its_adam_moments(trained, tmp_path):
    checkpoint = load_checkpoint(trained)
    run = _Run("c3", checkpoint.training_config, checkpoint.scene_config, checkpoint, {})
    saved = checkpoint.optimizer_state["state"]
    parameters = [p for group in run.optimizer.param_groups for p in group["params"]]
    assert len(saved) == len(parameters)
    for index, parameter in enumerate(parameters):
        state = run.optimizer.state[parameter]
        for key in ("step", "exp_avg", "exp_avg_sq"):
            assert torch.equal(state[key], torch.as_tensor(saved[index][key])), (index, key)
    assert float(saved[0]["step"]) > 0 and float(saved[0]["exp_avg_sq"].abs().sum()) > 0
    # and through train(): the resumed run continues the frame count from the full file
    shutil.copy(trained, tmp_path / "c3.pt")
    resumed = _train(tmp_path, checkpoint.frames + 200, resume=True)
    assert resumed.frames >= checkpoint.frames + 200
    assert (
        load_checkpoint(resumed.checkpoint).run["previous_commands"][-1]
        == (checkpoint.run["command"])
    )


def test_a_warm_start_from_a_lean_checkpoint_records_its_training_run(trained, tmp_path):
    lean_path = export_inference_checkpoint(trained, tmp_path / "lean" / "c3.pt")
    config = default_config("c3").replace(**SMALL)
    result = _train(tmp_path / "warm", 100, config=config, init_from=lean_path)
    source = load_checkpoint(result.checkpoint).run["init_from"]
    assert source["path"] == str(lean_path) and source["sha256"] == _sha256(lean_path)
    assert source["exported_from"]["sha256"] == _sha256(trained)


def test_export_of_a_bad_or_lean_file_is_a_named_error(trained, tmp_path, capsys):
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"\x80\x02 not a checkpoint")
    with pytest.raises(CheckpointError, match=f"{junk} is not a readable checkpoint"):
        export_inference_checkpoint(junk, tmp_path / "out.pt")
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(CheckpointError, match="not a multicam policy checkpoint"):
        export_inference_checkpoint(foreign, tmp_path / "out.pt")
    lean_path = export_inference_checkpoint(trained, tmp_path / "lean.pt")
    with pytest.raises(InferenceCheckpointError, match="inference checkpoint already"):
        export_inference_checkpoint(lean_path, tmp_path / "again.pt")
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(trained.read_bytes()[: trained.stat().st_size // 2])
    for source in (truncated, tmp_path / "missing.pt"):
        assert cli.main(["checkpoint", "export", str(source), str(tmp_path / "out.pt")]) == 2
        assert str(source) in capsys.readouterr().err
    assert not (tmp_path / "out.pt").exists()


def test_checkpoint_export_and_info_commands(trained, tmp_path, capsys):
    out = tmp_path / "shipped" / "c3.pt"
    assert cli.main(["checkpoint", "export", str(trained), str(out)]) == 0
    assert f"{out}:" in capsys.readouterr().out
    assert cli.main(["checkpoint", "info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "inference checkpoint of c3" in text and f"exported from: {trained}" in text
    assert "trained by: multicam train c3 --workers 1 --frames 400" in text
    assert cli.main(["checkpoint", "info", "--json", str(trained)]) == 0
    description = json.loads(capsys.readouterr().out)
    assert description["kind"] == "training-run" and description["frames"] >= 400


@pytest.mark.parametrize("algorithm", LEARNED_ALGORITHMS)
def test_the_shipped_checkpoint_is_lean_and_traces_to_its_training_run(algorithm):
    path = shipped_checkpoint_path(algorithm)
    shipped = load_checkpoint(path, algorithm=algorithm)
    assert shipped.inference_only
    assert path.stat().st_size < 4 * 2**20  # weights 1.3-3.5 MB; was 3.8-10.4 MB with Adam
    source = shipped.run["exported_from"]
    # a training run's checkpoint or one of its snapshots, by its path in the repo's runs/
    assert source["path"].startswith("runs/") and source["path"].endswith(".pt")
    assert len(source["sha256"]) == 64
    assert shipped.run["command"].startswith(f"multicam train {algorithm} ")
    # still a full network: every tensor the policy needs is there
    LearnedPolicy(algorithm, seed=0, checkpoint=path)
