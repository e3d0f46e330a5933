"""Retraining on interventions: a supervised round records takeovers; IWR and Sirius weigh them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.sim.takeover import TakeoverConfig
from app.simulate import SimulateConfig, run_simulation
from recorder.model import EventKind, Mode
from recorder.reader import read_session
from tests.test_evaluation import _checkpoint
from trainer.config import TrainConfig
from trainer.dataset import DatasetConfig, build_dataset
from trainer.pairs import DEMO, INTERVENTION, POLICY
from trainer.policy import PolicyController
from trainer.train import train
from trainer.weighting import SiriusConfig, check_weighting, pair_weights, weighting_summary

TIGHT = TakeoverConfig(angle_deg=4.0, distance_m=0.3, react_s=0.2, recovered_angle_deg=2.0, recovered_s=0.5)


@pytest.fixture(scope="module")
def round_and_demo(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("round")
    checkpoint = _checkpoint("mlp")
    supervised = folder / "round.mcap"
    run_simulation(
        SimulateConfig(
            out=supervised,
            scenario="square",
            controller="policy",
            duration_s=40.0,
            policy=PolicyController.load(checkpoint),
            takeover=TIGHT,
        )
    )
    demo = folder / "demo.mcap"
    run_simulation(SimulateConfig(out=demo, scenario="random", controller="expert", duration_s=30.0))
    return supervised, demo


def test_a_supervised_round_records_takeovers_with_the_policy_beside_them(
    round_and_demo: tuple[Path, Path],
) -> None:
    arrays = read_session(round_and_demo[0])
    kinds = [e.kind for e in arrays.events]
    assert kinds.count(EventKind.TAKEOVER) >= 2
    assert kinds.count(EventKind.RESUME) >= 1  # the operator handed control back
    assert (arrays.mode == Mode.AUTONOMOUS).all()
    taken = arrays.intervention
    assert 0 < taken.sum() < len(taken)
    assert arrays.controller_valid[taken].all()  # the policy's prediction beside each correction
    assert arrays.human_valid[taken].all()
    assert arrays.metadata["takeover"]


def test_sources_and_time_to_the_next_takeover(round_and_demo: tuple[Path, Path]) -> None:
    supervised, demo = round_and_demo
    dataset = build_dataset([demo, supervised], DatasetConfig(window=1, policy_pairs=True))
    counts = {code: int((dataset.source == code).sum()) for code in (DEMO, INTERVENTION, POLICY)}
    assert all(counts.values())
    policy = dataset.source == POLICY
    assert np.isinf(dataset.until_intervention_s[dataset.source == DEMO]).all()
    finite = np.isfinite(dataset.until_intervention_s[policy])
    assert finite.any() and (dataset.until_intervention_s[policy][finite] > 0).all()
    human_only = build_dataset([demo, supervised], DatasetConfig(window=1))
    assert not (human_only.source == POLICY).any()
    assert len(human_only) == counts[DEMO] + counts[INTERVENTION]


def test_weightings_follow_their_formulas(round_and_demo: tuple[Path, Path]) -> None:
    supervised, demo = round_and_demo
    dataset = build_dataset([demo, supervised], DatasetConfig(window=1, policy_pairs=True))
    demo_m, int_m, pol_m = (dataset.source == c for c in (DEMO, INTERVENTION, POLICY))
    n_demo, n_int = int(demo_m.sum()), int(int_m.sum())

    none = pair_weights(dataset, "none")
    assert (none[demo_m | int_m] == 1).all() and (none[pol_m] == 0).all()

    iwr = pair_weights(dataset, "iwr")
    assert iwr[int_m] == pytest.approx(np.full(n_int, n_demo / n_int))
    assert iwr[int_m].sum() == pytest.approx(iwr[demo_m].sum())  # interventions weigh as all demos
    assert (iwr[pol_m] == 0).all()

    cfg = SiriusConfig(pre_window_s=2.0, pre_weight=0.1)
    sirius = pair_weights(dataset, "sirius", cfg)
    pre = pol_m & (dataset.until_intervention_s <= 2.0)
    assert pre.any() and (sirius[pre] == pytest.approx(0.1))
    assert (sirius[pol_m & ~pre] == 1.0).all()
    assert sirius[int_m].sum() == pytest.approx(sirius[~int_m].sum())  # half of the total weight
    summary = weighting_summary(dataset, sirius)
    assert summary["intervention"]["pairs"] == n_int


def test_training_with_each_weighting_uses_the_right_pairs(round_and_demo: tuple[Path, Path]) -> None:
    supervised, demo = round_and_demo
    for weighting in ("none", "iwr", "sirius"):
        result = train([demo, supervised], TrainConfig(model="mlp", epochs=2, weighting=weighting))
        assert result.config.weighting == weighting
        assert result.config.dataset_config().policy_pairs == (weighting == "sirius")
        assert np.isfinite(result.test_mse)


def test_an_unknown_weighting_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown weighting"):
        check_weighting("dagger")
    with pytest.raises(ValueError, match="unknown weighting"):
        TrainConfig(weighting="more")  # type: ignore[arg-type]


@pytest.mark.slow
def test_dagger_experiment_writes_its_table(tmp_path: Path) -> None:
    from app.experiments.dagger import DaggerConfig, run_dagger

    config = DaggerConfig(
        out=tmp_path,
        demo_s=12.0,
        round_s=15.0,
        round_seeds=(11,),
        train_seeds=(0, 1),
        seeds=(0,),
        experiments=("line",),
        epochs=1,
    )
    report = run_dagger(config)
    expected = ["weak (12 s of demos)", *(f"+1 round, {w}" for w in ("none", "iwr", "sirius"))]
    assert list(report["rows"]) == expected
    for figures in report["rows"].values():
        assert np.isfinite(figures["line"]["angle_mae_deg"])
    assert [r["train_seed"] for r in report["replicates"]] == [0, 1]
    assert report["replicates"][1]["rounds"][0]["ticks"] == 750
    # the pooled row holds both replicates' runs
    assert report["rows"]["+1 round, iwr"]["line"]["runs"] == 2
    pooled = report["rows"]["weak (12 s of demos)"]["line"]["angle_mae_deg"]
    per_seed = [r["rows"]["weak (12 s of demos)"]["line"]["angle_mae_deg"] for r in report["replicates"]]
    assert pooled == pytest.approx(np.mean(per_seed))
    table = (tmp_path / "dagger.md").read_text()
    assert "| +1 round, sirius |" in table and "Training seed 1:" in table
    assert (tmp_path / "seed1" / "policies" / "dagger-iwr" / "checkpoint.json").exists()


def test_dagger_refuses_an_unknown_round_course(tmp_path: Path) -> None:
    import subprocess
    import sys

    run = subprocess.run(
        [sys.executable, "-m", "followme", "dagger", "--out", str(tmp_path), "--round-on", "random,circle"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert run.returncode == 2
    assert "--round-on" in run.stderr and "circle" in run.stderr
    assert not any(tmp_path.iterdir()), "nothing written"
