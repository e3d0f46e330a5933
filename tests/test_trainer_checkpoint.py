"""Checkpoints: round trips, clear errors for anything corrupt, foreign or mismatched; no pickle."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from safetensors.numpy import save_file

from tests.test_trainer_helpers import demo, trained
from trainer.checkpoint import META_FILE, WEIGHTS_FILE, load_checkpoint, save_checkpoint
from trainer.dataset import build_dataset
from trainer.errors import CheckpointError
from trainer.evaluate import evaluate_offline
from trainer.policies.svm.modeling_svm import even_subsample, fit_svm
from trainer.policies.svm.numpy_svm import NumpySVM

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return save_checkpoint(trained("mlp"), tmp_path_factory.mktemp("ckpt") / "mlp")


@pytest.mark.parametrize("model", ["mlp", "lstm", "svm"])
def test_round_trip_gives_the_same_predictions(model: str, tmp_path: Path) -> None:
    result = trained(model)
    path = save_checkpoint(result, tmp_path / model)
    assert sorted(p.name for p in path.iterdir()) == [META_FILE, WEIGHTS_FILE]
    ckpt = load_checkpoint(path)
    ds = build_dataset([demo()], ckpt.artifact.dataset)
    windows = ds.windows(np.arange(0, len(ds), 7))
    np.testing.assert_array_equal(ckpt.predict(windows), result.artifact.predict(windows))
    assert ckpt.config == result.config and ckpt.model == model
    assert ckpt.mean_following_distance_m == pytest.approx(result.mean_following_distance_m)
    assert ckpt.metrics["test_mse"] == pytest.approx(result.test_mse)
    meta = json.loads((path / META_FILE).read_text())
    assert meta["format"] == "followme.checkpoint" and meta["format_version"] == 1
    assert meta["features"] == ["r1", "r2", "a1", "a2"] and meta["outputs"] == ["v", "omega"]
    assert meta["data"]["sessions"][0]["name"] == demo().stem
    assert meta["data"]["sessions"][0]["ticks"] == 3000


def test_offline_evaluation_matches_the_training_figures(saved: Path) -> None:
    result = trained("mlp")
    figures = evaluate_offline(saved, [demo()])
    assert figures["n"] == result.n_train + result.n_test + result.n_gap
    everything = (result.train_mse * result.n_train + result.test_mse * result.n_test) / (
        result.n_train + result.n_test
    )
    assert figures["mse"] == pytest.approx(everything, rel=0.02)
    assert figures["mse"] == pytest.approx((figures["mse_v"] + figures["mse_omega"]) / 2)
    assert figures["mse"] < figures["mean_predictor_mse"]


def test_saving_never_replaces_silently(saved: Path, tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="already exists"):
        save_checkpoint(trained("mlp"), saved)
    again = save_checkpoint(trained("svm"), saved, overwrite=True)
    assert load_checkpoint(again).model == "svm"
    save_checkpoint(trained("mlp"), saved, overwrite=True)
    precious = tmp_path / "photos"
    precious.mkdir()
    (precious / "cat.jpg").write_bytes(b"\xff\xd8")
    with pytest.raises(CheckpointError, match="not a followme checkpoint"):
        save_checkpoint(trained("mlp"), precious, overwrite=True)
    assert not [p for p in saved.parent.iterdir() if p.name.startswith(".")]  # no staging left over


def _copy(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for name in (META_FILE, WEIGHTS_FILE):
        (dst / name).write_bytes((src / name).read_bytes())
    return dst


def _expect(path: Path, pattern: str, named: Path) -> None:
    with pytest.raises(CheckpointError, match=pattern) as err:
        load_checkpoint(path)
    assert str(named) in str(err.value), err.value


def test_missing_and_foreign_checkpoints(saved: Path, tmp_path: Path) -> None:
    _expect(tmp_path / "nowhere", "no such checkpoint", tmp_path / "nowhere")
    _expect(saved / WEIGHTS_FILE, "is a file", saved / WEIGHTS_FILE)
    empty = tmp_path / "empty"
    empty.mkdir()
    _expect(empty, "not a followme checkpoint", empty)
    other = _copy(saved, tmp_path / "other")
    (other / META_FILE).write_text(json.dumps({"format": "lerobot", "version": 3}))
    _expect(other, "not a followme checkpoint", other / META_FILE)
    stranger = _copy(saved, tmp_path / "stranger")
    save_file({"weight": np.zeros((3, 3), np.float32)}, str(stranger / WEIGHTS_FILE))
    _expect(stranger, "not followme weights", stranger / WEIGHTS_FILE)


def test_corrupt_checkpoints(saved: Path, tmp_path: Path) -> None:
    bad_json = _copy(saved, tmp_path / "bad-json")
    (bad_json / META_FILE).write_text('{"format": "followme.checkpoint", ')
    _expect(bad_json, "not valid JSON", bad_json / META_FILE)
    truncated = _copy(saved, tmp_path / "truncated")
    data = (saved / WEIGHTS_FILE).read_bytes()
    (truncated / WEIGHTS_FILE).write_bytes(data[: len(data) // 2])
    _expect(truncated, "truncated", truncated / WEIGHTS_FILE)
    tiny = _copy(saved, tmp_path / "tiny")
    (tiny / WEIGHTS_FILE).write_bytes(b"\x01")
    _expect(tiny, "truncated", tiny / WEIGHTS_FILE)
    gone = _copy(saved, tmp_path / "gone")
    (gone / WEIGHTS_FILE).unlink()
    _expect(gone, "missing", gone / WEIGHTS_FILE)
    keyless = _copy(saved, tmp_path / "keyless")
    meta = json.loads((keyless / META_FILE).read_text())
    del meta["normalization"]
    (keyless / META_FILE).write_text(json.dumps(meta))
    _expect(keyless, "inconsistent", keyless / META_FILE)


def test_mismatched_checkpoints(saved: Path, tmp_path: Path) -> None:
    def edited(name: str, change: Callable[[dict[str, Any]], object]) -> Path:
        path = _copy(saved, tmp_path / name)
        meta = json.loads((path / META_FILE).read_text())
        change(meta)
        (path / META_FILE).write_text(json.dumps(meta))
        return path

    future = edited("future", lambda m: m.update(format_version=2))
    _expect(future, "format version 2 is not supported", future / META_FILE)
    narrower = edited("narrower", lambda m: m["model_config"].update(hidden=16))
    _expect(narrower, r"fc1.weight has shape \(32, 4\), the config needs \(16, 4\)", narrower / WEIGHTS_FILE)
    ranges_only = edited("ranges-only", lambda m: m.update(inputs="R", features=["r1", "r2"]))
    _expect(ranges_only, "inconsistent", ranges_only / META_FILE)
    other_family = edited("family", lambda m: m.update(model="lstm"))
    _expect(other_family, "inconsistent", other_family / META_FILE)

    nan = _copy(saved, tmp_path / "nan")
    tensors = load_checkpoint(saved).artifact.tensors
    broken = {k: v.copy() for k, v in tensors.items()}
    broken["fc2.bias"][0] = np.nan
    save_file(broken, str(nan / WEIGHTS_FILE), metadata={"format": "followme.checkpoint"})
    _expect(nan, "NaN", nan / WEIGHTS_FILE)
    missing = _copy(saved, tmp_path / "missing-tensor")
    del broken["fc2.bias"]
    broken["fc2.bias_typo"] = tensors["fc2.bias"]
    save_file(broken, str(missing / WEIGHTS_FILE), metadata={"format": "followme.checkpoint"})
    _expect(missing, "missing tensors fc2.bias", missing / WEIGHTS_FILE)


def test_svm_numpy_prediction_equals_scikit_learn() -> None:
    from sklearn.svm import SVR

    rng = np.random.default_rng(0)
    x = rng.normal(size=(800, 4)).astype(np.float32)
    y = np.stack([np.sin(x[:, 0]) + 0.1 * rng.normal(size=800), x[:, 1] * x[:, 2]], axis=1).astype(np.float32)
    w = rng.uniform(0.5, 2.0, size=800)
    config = trained("svm").config.svm
    assert config is not None
    tensors, info = fit_svm(config, x, y, w)
    ours = NumpySVM(config, tensors, window=1, n_features=4)
    probe = rng.normal(size=(300, 4))
    for k in (0, 1):
        svr = SVR(kernel="rbf", C=config.C, epsilon=config.epsilon, gamma=info["gamma"], tol=config.tol)
        svr.fit(x.astype(np.float64), y[:, k].astype(np.float64), sample_weight=w)
        np.testing.assert_allclose(
            ours.predict(probe[:, None, :].astype(np.float32))[:, k],
            svr.predict(probe.astype(np.float32)),
            atol=1e-6,
        )
    assert even_subsample(10, 4).tolist() == [0, 3, 6, 9]


def test_no_pickle_anywhere_and_no_torch_or_sklearn_at_run_time(saved: Path) -> None:
    for path in (ROOT / "trainer").rglob("*.py"):
        text = path.read_text()
        assert "import pickle" not in text and "torch.load" not in text and "allow_pickle=True" not in text, (
            path
        )
        assert "joblib" not in text, path
    probe = (
        "import sys\n"
        "from recorder.model import Observation, UwbReading\n"
        "from trainer import PolicyController\n"
        f"policy = PolicyController.load({str(saved)!r})\n"
        "reading = UwbReading(2.0, 0.1, True, True, 0.01)\n"
        "print(policy.step(Observation((reading, reading), 1)))\n"
        "print('HEAVY=' + ','.join(m for m in ('torch', 'sklearn') if m in sys.modules))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=60, check=False, cwd=ROOT
    )
    assert "HEAVY=\n" in out.stdout, out.stdout + out.stderr
