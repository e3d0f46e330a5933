"""Review labels: saved beside the session (never in it), read back, refused when damaged, and honoured
by the trainer: an excluded segment's candidate pairs are left out and counted, tags change nothing."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.review.library import list_entry
from recorder.labels import LabelsError, Segment, SessionLabels, labels_path, load_labels, save_labels
from recorder.reader import read_session
from tests.conftest import WriteSession
from trainer.dataset import LABEL_REASON, LEFT_OUT_REASONS, DatasetConfig, load_session
from trainer.errors import DatasetError
from trainer.pairs import pair_candidates


def _segment(path: Path, kind: str, first: int, last: int, tag: str = "") -> Segment:
    stamps = read_session(path).stamp_ns
    return Segment(kind=kind, start_ns=int(stamps[first]), end_ns=int(stamps[last]), tag=tag)  # type: ignore[arg-type]


def test_labels_round_trip_beside_the_session_and_leave_the_recording_alone(
    write_session: WriteSession,
) -> None:
    path, _ = write_session(400)
    before = path.read_bytes()
    assert load_labels(path) == SessionLabels(path.name)  # no file: no labels, not an error
    labels = load_labels(path).add(_segment(path, "exclude", 10, 50, "bad demo"))
    labels = labels.add(_segment(path, "tag", 5, 8))
    written = save_labels(path, labels)
    assert written == labels_path(path) == path.with_name(path.stem + ".labels.json")
    again = load_labels(path)
    by_start = sorted(labels.segments, key=lambda s: s.start_ns)
    assert sorted(again.segments, key=lambda s: s.start_ns) == by_start
    assert [s.tag for s in again.excluded] == ["bad demo"]
    assert path.read_bytes() == before
    stamps = read_session(path).stamp_ns
    mask = again.excluded_mask(stamps)
    assert mask.sum() == 41 and mask[10] and mask[50] and not mask[9] and not mask[51]
    removed = again.remove(again.excluded[0].id).remove(next(s.id for s in again.segments if s.kind == "tag"))
    save_labels(path, removed)
    assert not labels_path(path).exists()  # nothing left: no empty sidecar lying around
    with pytest.raises(KeyError):
        removed.remove("nope")


_SEGMENTS = '{"format": "followme.labels", "version": 1, "segments": [%s]}'


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("{not json", "not valid JSON"),
        ('{"format": "something else"}', "not a followme labels file"),
        ('{"format": "followme.labels", "version": 9, "segments": []}', "labels version 9"),
        ('{"format": "followme.labels", "version": 1, "segments": {}}', "must be a list"),
        (_SEGMENTS % '{"kind": "drop", "start_ns": 1, "end_ns": 2}', "segment 0 is malformed"),
        (_SEGMENTS % '{"kind": "tag", "start_ns": 5, "end_ns": 2}', "segment 0 is malformed"),
    ],
)
def test_a_damaged_labels_file_is_refused_with_the_reason(
    write_session: WriteSession, text: str, problem: str
) -> None:
    path, _ = write_session(50)
    labels_path(path).write_text(text)
    with pytest.raises(LabelsError, match=problem) as caught:
        load_labels(path)
    assert caught.value.path == str(labels_path(path))
    with pytest.raises(DatasetError, match="labels cannot be used"):  # never trained as if unlabelled
        load_session(path, DatasetConfig())
    entry = list_entry(path)
    assert entry.ok and entry.labels == {} and problem in entry.labels_problem


def test_the_trainer_leaves_out_exactly_the_excluded_candidates(write_session: WriteSession) -> None:
    path, _ = write_session(3000, seed=4)
    config = DatasetConfig()
    plain = load_session(path, config)
    arrays = read_session(path)
    candidates = pair_candidates(arrays, config.max_human_age_s, config.policy_pairs).candidate
    first, last = 400, 1400
    save_labels(
        path,
        SessionLabels(path.name)
        .add(_segment(path, "exclude", first, last, "stumble"))
        .add(_segment(path, "tag", 1500, 2500, "corner")),
    )
    labelled = load_session(path, config)
    in_segment = set(range(first, last + 1))
    expected = [r for r in plain.rows.tolist() if r not in in_segment]
    assert labelled.rows.tolist() == expected
    assert labelled.report.pairs == len(expected) < plain.report.pairs
    assert labelled.report.dropped[LABEL_REASON] == int(candidates[first : last + 1].sum())
    assert list(labelled.report.dropped) == list(LEFT_OUT_REASONS)
    assert labelled.report.ticks == labelled.report.pairs + sum(labelled.report.dropped.values())
    assert np.isfinite(labelled.features[first : last + 1]).any()  # still context for later windows
    ignored = load_session(path, DatasetConfig(use_labels=False))
    assert ignored.rows.tolist() == plain.rows.tolist()
    assert list_entry(path).labels == {"exclude": 1, "tag": 1}


def test_the_labels_file_is_plain_json_that_names_its_session(write_session: WriteSession) -> None:
    path, _ = write_session(60)
    save_labels(path, SessionLabels(path.name).add(_segment(path, "exclude", 1, 2)))
    data = json.loads(labels_path(path).read_text())
    assert data["format"] == "followme.labels" and data["version"] == 1 and data["session"] == path.name
    (segment,) = data["segments"]
    assert set(segment) == {"id", "kind", "start_ns", "end_ns", "tag", "note", "created"}
    assert not list(path.parent.glob("*.tmp"))  # the atomic write left no temporary behind


def test_recover_takes_the_labels_along(write_session: WriteSession, tmp_path: Path) -> None:
    from recorder.recover import recover
    from tests.conftest import write_crashed

    path, _ = write_session(3000)
    crashed = write_crashed(path, tmp_path / "crashed.mcap", fraction=0.9)
    segment = _segment(path, "exclude", 100, 200, "bad demo")
    save_labels(crashed, SessionLabels(crashed.name).add(segment))
    report = recover(crashed, tmp_path / "salvaged.mcap")
    assert report.labels == str(labels_path(tmp_path / "salvaged.mcap"))
    copied = load_labels(tmp_path / "salvaged.mcap")
    assert copied.session == "salvaged.mcap" and copied.segments == (segment,)
    assert "review labels copied" in report.describe() and report.as_dict()["labels"] == report.labels
    labels_path(crashed).write_text("{damaged")  # copied as it is: the copy is refused like the original
    again = recover(crashed, tmp_path / "again.mcap")
    assert labels_path(tmp_path / "again.mcap").read_text() == "{damaged" and again.labels
    bare = recover(path, tmp_path / "bare.mcap")  # no labels beside the source: none beside the copy
    assert bare.labels == "" and not labels_path(tmp_path / "bare.mcap").exists()
