"""Which radios `followme evaluate` drives on: by default a checkpoint keeps its demonstrations' radios."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import Any

import pytest

from app.evaluation.runner import EvaluateConfig, EvaluationResult, demonstrations_radios, evaluate
from app.sim.world import SimConfig
from app.simulate import SimulateConfig, run_simulation
from recorder.reader import read_session
from tests.test_cli import followme, one_json_object
from tests.test_trainer_helpers import demo, quick, scratch
from trainer.checkpoint import META_FILE, load_checkpoint, save_checkpoint
from trainer.hardware import session_hardware, shared_hardware_seed
from trainer.train import train

DEMO_SEED = 4
DEMO_S = 20.0


@cache
def checkpoint(*sessions: Path, name: str = "radios") -> Path:
    """A quick MLP trained on ``sessions`` (cached per process)."""
    path = scratch() / f"ckpt-{name}"
    save_checkpoint(train(list(sessions), quick("mlp", epochs=3)), path)
    return path


def seed4() -> Path:
    return checkpoint(demo(DEMO_SEED, DEMO_S))


def run_radios(result: EvaluationResult) -> list[Any]:
    """Each run's recorded ``simulator.hardware_seed`` (None: the radios of the run's own seed)."""
    return [json.loads(read_session(r.session).metadata["simulator"])["hardware_seed"] for r in result.runs]


def short(controller: str | Path, out: Path, **kw: Any) -> EvaluationResult:
    return evaluate(
        EvaluateConfig(
            controller=str(controller),
            scenario="line",
            out=out,
            seeds=(0, 1),
            duration_s=2.0,
            figures=False,
            **kw,
        )
    )


def test_session_hardware_reads_the_radios_from_the_metadata() -> None:
    simulated = {"source": "simulator", "seed": "7", "simulator": json.dumps({"hardware_seed": None})}
    assert session_hardware(simulated) == {"source": "simulator", "hardware_seed": 7}
    other = {**simulated, "simulator": json.dumps({"hardware_seed": 2})}
    assert session_hardware(other) == {"source": "simulator", "hardware_seed": 2}
    live = {"source": "simulator", "seed": "3"}  # followme demo writes no simulator record
    assert session_hardware(live) == {"source": "simulator", "hardware_seed": 3}
    assert session_hardware({"source": "simulator"}) == {"source": "simulator", "hardware_seed": None}
    assert session_hardware({"source": "radios", "seed": "0"}) == {"source": "radios"}
    assert session_hardware({"source": "import"}) == {"source": "import"}
    assert session_hardware({}) == {"source": "unknown"}
    sim = {"source": "simulator"}
    assert shared_hardware_seed([{**sim, "hardware_seed": 2}, {**sim, "hardware_seed": 2}]) == 2
    assert shared_hardware_seed([{**sim, "hardware_seed": 2}, {**sim, "hardware_seed": 3}]) is None
    assert shared_hardware_seed([{**sim, "hardware_seed": 2}, {"source": "radios"}]) is None
    assert shared_hardware_seed([{**sim, "hardware_seed": None}]) is None
    assert shared_hardware_seed([]) is None


def test_the_checkpoint_records_its_demonstrations_radios(tmp_path: Path) -> None:
    # a session of another seed recorded on the radios of DEMO_SEED: the same radios
    same = tmp_path / "same-radios.mcap"
    run_simulation(
        SimulateConfig(
            out=same,
            controller="expert",
            duration_s=DEMO_S,
            seed=9,
            sim=SimConfig(scenario="random", seed=9, duration_s=DEMO_S, hardware_seed=DEMO_SEED),
        )
    )
    data = load_checkpoint(seed4()).data
    assert data["sessions"][0]["hardware"] == {"source": "simulator", "hardware_seed": DEMO_SEED}
    assert data["hardware_seed"] == DEMO_SEED
    both = train([demo(DEMO_SEED, DEMO_S), same], quick("mlp", epochs=1)).data
    assert [s["hardware"]["hardware_seed"] for s in both["sessions"]] == [DEMO_SEED, DEMO_SEED]
    assert both["hardware_seed"] == DEMO_SEED


def test_a_checkpoint_drives_on_its_demonstrations_radios_by_default(tmp_path: Path) -> None:
    result = short(seed4(), tmp_path)
    assert run_radios(result) == [DEMO_SEED, DEMO_SEED]
    assert result.radios.hardware_seed == DEMO_SEED
    assert result.radios.source == "checkpoint's demonstrations"
    payload = result.as_dict()
    assert payload["hardware_seed"] == DEMO_SEED
    assert payload["radios"]["source"] == "checkpoint's demonstrations"
    assert f"radios: those of seed {DEMO_SEED} in every run" in result.describe()
    assert result.runs[0].session.name == f"ckpt-radios-line-radios{DEMO_SEED}-seed0.mcap"


def test_a_given_hardware_seed_overrides_and_each_restores_every_seeds_own(tmp_path: Path) -> None:
    given = short(seed4(), tmp_path, hardware_seed=2)
    assert run_radios(given) == [2, 2]
    assert (given.radios.hardware_seed, given.radios.source) == (2, "given")
    each = short(seed4(), tmp_path, radios="each")
    assert run_radios(each) == [None, None]
    assert (each.radios.hardware_seed, each.radios.source) == (None, "each seed")
    assert each.runs[0].session.name == "ckpt-radios-line-seed0.mcap"
    assert "radios: each seed its own (asked for)" in each.describe()
    # the world of a run on its own radios differs from one on the demonstrations'
    demo_radios = short(seed4(), tmp_path)
    own = read_session(each.runs[1].session).ranges
    kept = read_session(demo_radios.runs[1].session).ranges
    assert own.shape == kept.shape and not (own == kept).all()


def test_baseline_and_expert_keep_each_seeds_radios(tmp_path: Path) -> None:
    for controller in ("baseline", "expert"):
        result = short(controller, tmp_path)
        assert run_radios(result) == [None, None]
        assert result.radios.source == "each seed"
        assert result.radios.reason == f"the {controller} learned on no radios of its own"
    assert run_radios(short("baseline", tmp_path, hardware_seed=3)) == [3, 3]


def test_a_checkpoint_of_several_radios_falls_back_to_each_seeds_own_and_says_so(tmp_path: Path) -> None:
    mixed = checkpoint(demo(DEMO_SEED, DEMO_S), demo(5, DEMO_S), name="mixed")
    data = load_checkpoint(mixed).data
    assert data["hardware_seed"] is None
    result = short(mixed, tmp_path)
    assert run_radios(result) == [None, None]
    assert result.radios.source == "each seed"
    assert result.radios.reason == (
        "the checkpoint's demonstrations were recorded on different radios: hardware seeds 4, 5"
    )
    assert "hardware seeds 4, 5" in result.describe()
    assert result.as_dict()["radios"]["hardware_seed"] is None


def test_real_radios_fall_back_too() -> None:
    data = {
        "hardware_seed": None,
        "sessions": [
            {"train_pairs": 10, "hardware": {"source": "radios"}},
            {"train_pairs": 10, "hardware": {"source": "simulator", "hardware_seed": 1}},
            {"train_pairs": 0, "hardware": {"source": "import"}},  # nothing learned from it
        ],
    }
    radios = demonstrations_radios(data)
    assert (radios.hardware_seed, radios.source) == (None, "each seed")
    assert radios.reason.endswith("sessions of source radios")


def test_an_older_checkpoint_without_the_radios_still_loads_and_evaluates(tmp_path: Path) -> None:
    old = tmp_path / "old-ckpt"
    save_checkpoint(train([demo(DEMO_SEED, DEMO_S)], quick("mlp", epochs=1)), old)
    meta = json.loads((old / META_FILE).read_text())
    del meta["data"]["hardware_seed"]
    for session in meta["data"]["sessions"]:
        del session["hardware"]
    (old / META_FILE).write_text(json.dumps(meta))
    assert "hardware_seed" not in load_checkpoint(old).data
    result = short(old, tmp_path / "runs")
    assert run_radios(result) == [None, None]
    assert (
        result.radios.reason
        == "the checkpoint does not record which radios its demonstrations were recorded with"
    )


def test_a_bad_radios_policy_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="radios must be one of demonstrations, each"):
        EvaluateConfig(controller="baseline", scenario="line", out=tmp_path, radios="mine")  # type: ignore[arg-type]


def test_evaluate_json_says_which_radios(tmp_path: Path) -> None:
    args = ["evaluate", "--controller", str(seed4()), "--scenario", "line", "--seeds", "0", "--duration", "2"]
    done = followme(*args, "--out", str(tmp_path), "--no-figures", "--json")
    assert done.returncode == 0, done.stderr
    payload = one_json_object(done.stdout)
    assert payload["radios"] == {
        "hardware_seed": DEMO_SEED,
        "source": "checkpoint's demonstrations",
        "reason": "the checkpoint's demonstrations were recorded on them",
    }
    assert json.loads(Path(payload["metrics_file"]).read_text())["radios"] == payload["radios"]
    each = followme(*args, "--hardware-seed", "each", "--out", str(tmp_path), "--no-figures")
    assert each.returncode == 0, each.stderr
    assert "radios: each seed its own (asked for)" in each.stdout
    bad = followme(*args, "--hardware-seed", "mine", "--out", str(tmp_path))
    assert bad.returncode == 2
    assert "or each" in bad.stderr
