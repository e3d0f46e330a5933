"""Closed-loop evaluation: `followme evaluate` and `followme table2` with real runs, files, processes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from app.core.safety import SafetyConfig
from app.evaluation.metrics import run_series
from app.evaluation.runner import EvaluateConfig, evaluate
from app.experiments.table2 import Table2Config, format_table2, run_table2
from app.sim.uwb import SENSOR_PROFILES, UwbSensorConfig
from app.simulate import SimulateConfig, run_simulation
from recorder.model import Command, EventKind, Mode, Observation, TickFlag
from recorder.reader import read_session
from tests.test_cli import followme, one_json_object
from tests.test_trainer_helpers import scratch, trained
from trainer.checkpoint import save_checkpoint

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
REQUIRED = ("angle_mae_deg", "distance_mean_m", "distance_mae_m", "speed_std", "accel_rms", "jerk_rms")


def _checkpoint(model: str) -> Path:
    path = scratch() / f"ckpt-{model}"
    if not path.exists():
        save_checkpoint(trained(model), path)
    return path


def test_evaluate_json_has_every_seed_and_the_mean(tmp_path: Path) -> None:
    out = tmp_path / "runs"
    done = followme(
        "evaluate",
        "--controller",
        "baseline",
        "--scenario",
        "line",
        "--seeds",
        "0,1",
        "--duration",
        "12",
        "--out",
        str(out),
        "--json",
    )
    assert done.returncode == 0, done.stderr
    result = one_json_object(done.stdout)
    assert [s["seed"] for s in result["seeds"]] == [0, 1]
    for key in (*REQUIRED, "min_distance_m"):
        assert all(isinstance(s[key], float) for s in result["seeds"]), key
        assert isinstance(result["mean"][key], float), key
    assert result["mean"]["min_distance_m"] == min(s["min_distance_m"] for s in result["seeds"])
    assert result["mean"]["angle_mae_deg"] == pytest.approx(
        sum(s["angle_mae_deg"] for s in result["seeds"]) / 2
    )
    assert result["target_distance_m"] == pytest.approx(1.8)  # the baseline's configured distance
    for seed in result["seeds"]:
        arrays = read_session(seed["session"])  # every run is a real, reviewable session
        assert len(arrays) == 600
        assert set(arrays.mode.tolist()) == {int(Mode.BASELINE)}
        assert arrays.metadata["controller"] == "baseline"
        assert Path(seed["figure"]).read_bytes()[:8] == PNG_MAGIC
    saved = json.loads(Path(result["metrics_file"]).read_text())
    assert saved["mean"] == result["mean"]


def test_evaluate_refuses_to_replace_runs_without_overwrite(tmp_path: Path) -> None:
    args = ["evaluate", "--controller", "expert", "--scenario", "line", "--seeds", "3", "--duration", "4"]
    first = followme(*args, "--out", str(tmp_path), "--no-figures")
    assert first.returncode == 0, first.stderr
    session = tmp_path / "expert-line-seed3.mcap"
    before = session.read_bytes()
    again = followme(*args, "--out", str(tmp_path), "--json")
    assert again.returncode == 2
    assert "--overwrite" in one_json_object(again.stdout)["error"]
    assert session.read_bytes() == before
    replaced = followme(*args, "--out", str(tmp_path), "--overwrite", "--no-figures")
    assert replaced.returncode == 0, replaced.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--controller", "nothing-here", "--scenario", "line"], "no checkpoint directory"),
        (["--controller", "baseline", "--scenario", "nowhere"], "nowhere"),
        (["--controller", "baseline", "--scenario", "line", "--seeds", "1,1"], "repeat"),
        (["--controller", "baseline", "--scenario", "line", "--seeds", "a"], "seeds"),
    ],
)
def test_evaluate_bad_input_exits_2(tmp_path: Path, args: list[str], message: str) -> None:
    done = followme("evaluate", *args, "--out", str(tmp_path / "o"))
    assert done.returncode == 2
    assert message in done.stderr


def test_a_checkpoint_drives_autonomously_against_its_own_target(tmp_path: Path) -> None:
    ckpt = _checkpoint("mlp")
    result = evaluate(
        EvaluateConfig(controller=str(ckpt), scenario="line", out=tmp_path, seeds=(0,), duration_s=10)
    )
    run = result.runs[0]
    arrays = read_session(run.session)
    assert set(arrays.mode.tolist()) == {int(Mode.AUTONOMOUS)}
    assert arrays.metadata["policy"] == str(ckpt)
    assert arrays.controller_valid.all()  # the policy answered every tick
    assert result.target_source == "checkpoint (ground truth)"
    assert result.target_distance_m == pytest.approx(trained("mlp").mean_true_following_distance_m)
    assert run.metrics.geometry_source == "ground_truth"
    assert math.isfinite(run.metrics.distance_mae_m)


def test_a_broken_checkpoint_is_bad_input(tmp_path: Path) -> None:
    broken = tmp_path / "ckpt"
    broken.mkdir()
    (broken / "checkpoint.json").write_text("{not json")
    done = followme(
        "evaluate", "--controller", str(broken), "--scenario", "line", "--out", str(tmp_path / "o")
    )
    assert done.returncode == 2
    assert "checkpoint.json" in done.stderr


def test_sensor_profiles_are_harsher_than_nominal() -> None:
    nominal = UwbSensorConfig.profile("nominal")
    assert nominal == UwbSensorConfig()
    noisy, nlos, dropouts = (UwbSensorConfig.profile(p) for p in ("noisy", "nlos", "dropouts"))
    assert (
        noisy.noise_std_m[1] > nominal.noise_std_m[1] and noisy.aoa_noise_std_rad > nominal.aoa_noise_std_rad
    )
    assert nlos.nlos_rate_hz > nominal.nlos_rate_hz
    assert dropouts.dropout_probability > nominal.dropout_probability
    harsh = UwbSensorConfig.profile("harsh")
    assert (harsh.noise_std_m, harsh.nlos_rate_hz, harsh.dropout_probability) == (
        noisy.noise_std_m,
        nlos.nlos_rate_hz,
        dropouts.dropout_probability,
    )
    assert set(SENSOR_PROFILES) == {"nominal", "noisy", "nlos", "dropouts", "harsh"}
    with pytest.raises(ValueError, match="unknown sensor profile"):
        UwbSensorConfig.profile("fog")


def test_dropouts_show_in_the_recorded_runs(tmp_path: Path) -> None:
    def valid_share(sensor: str) -> float:
        result = evaluate(
            EvaluateConfig(
                controller="baseline", scenario="line", out=tmp_path, seeds=(0,), duration_s=20, sensor=sensor
            )
        )
        return float(read_session(result.runs[0].session).range_valid.mean())

    assert valid_share("dropouts") < valid_share("nominal") - 0.05


def test_the_demonstrator_follows_the_eight_closely(tmp_path: Path) -> None:
    """The bound imitation can reach: a good driver on experiment 1 (paper's LSTM-RA: 4.41°, 0.23 m)."""
    result = evaluate(
        EvaluateConfig(controller="expert", scenario="eight", out=tmp_path, seeds=(0,), figures=False)
    )
    metrics = result.runs[0].metrics
    assert metrics.angle_mae_deg < 5.0
    assert metrics.min_distance_m > 0.5
    assert abs(metrics.distance_mean_m - 1.8) < 0.15
    baseline = evaluate(
        EvaluateConfig(controller="baseline", scenario="eight", out=tmp_path, seeds=(0,), figures=False)
    )
    assert metrics.jerk_rms < baseline.runs[0].metrics.jerk_rms


def test_table2_writes_the_table_json_and_boxplots(tmp_path: Path) -> None:
    config = Table2Config(
        out=tmp_path,
        seeds=(0,),
        train_seeds=(0,),
        epochs=2,
        demo_duration_s=30.0,
        rows=(("lstm", "RA"), ("svm", "RA")),
        experiments=("line",),
        robustness=("dropouts",),
    )
    report = run_table2(config)
    assert set(report["controllers"]) == {"lstm-RA", "svm-RA", "baseline", "expert"}
    line = report["controllers"]["lstm-RA"]["line"]
    assert line["mean"]["target_distance_m"] == pytest.approx(report["target_distance_m"])
    assert set(report["robustness"]["dropouts"]) == {"lstm-RA", "baseline", "expert"}
    assert json.loads((tmp_path / "table2.json").read_text())["seeds"] == [0]
    table = (tmp_path / "table2.md").read_text()
    assert table == format_table2(report)
    assert "(1.18)" in table  # the paper's LSTM-RA angle MAE on experiment 3 sits beside ours
    assert "| dropouts | baseline |" in table
    for name in ("boxplot-angle.png", "boxplot-speed.png"):
        assert (tmp_path / name).read_bytes()[:8] == PNG_MAGIC
    assert (tmp_path / "policies" / "lstm-RA-train0" / "checkpoint.json").exists()
    assert report["demonstration"]["perturbed"] is True
    assert len(list((tmp_path / "runs").rglob("*.mcap"))) == 4 + 3
    for run in report["controllers"]["baseline"]["line"]["seeds"]:  # the demonstration's radios
        assert json.loads(read_session(run["session"]).metadata["simulator"])["hardware_seed"] == 0


def test_table2_pools_the_runs_of_every_training_seed(tmp_path: Path) -> None:
    config = Table2Config(
        out=tmp_path,
        seeds=(0, 1),
        train_seeds=(0, 1),
        epochs=1,
        demo_duration_s=20.0,
        rows=(("mlp", "RA"),),
        experiments=("line",),
        robustness=(),
    )
    report = run_table2(config)
    runs = report["controllers"]["mlp-RA"]["line"]["seeds"]
    assert len(runs) == 4  # 2 policies x 2 simulation seeds
    assert {Path(r["session"]).name for r in runs} == {
        f"mlp-RA-train{t}-line-radios0-seed{s}.mcap" for t in (0, 1) for s in (0, 1)
    }
    assert report["controllers"]["mlp-RA"]["line"]["mean"]["runs"] == 4
    assert report["controllers"]["mlp-RA"]["line"]["label"] == "mlp-RA"
    assert len(report["controllers"]["baseline"]["line"]["seeds"]) == 2


def test_a_policy_that_loses_its_leader_is_stopped_by_the_safety_layer(tmp_path: Path) -> None:
    """A controller that drives straight on while the leader turns away is stopped once it is 6 m off."""

    class StraightOn:
        def reset(self) -> None:
            pass

        def step(self, observation: Observation) -> Command:
            return Command(0.6, 0.0)

    out = tmp_path / "lost.mcap"
    run_simulation(
        SimulateConfig(out=out, scenario="square", controller="policy", policy=StraightOn(), duration_s=30.0)
    )
    series = run_series(arrays := read_session(out))
    far = (arrays.flags & int(TickFlag.LEADER_FAR)) != 0
    assert far.any()
    first = int(np.argmax(far))
    assert series.distance_m[first] > SafetyConfig().leader_max_range_m - 0.6  # ranges carry a bias
    assert np.nanmax(np.abs(series.speed_mps[first + 100 :])) < 0.02  # stopped, stays stopped
    assert EventKind.LEADER_LOST in [e.kind for e in arrays.events]
