"""`tactile-data train|eval`: model folders, reports, resumption and the errors of each."""

from __future__ import annotations

import json
import os
import re
import shutil

import numpy as np
import pytest
import torch

from tactile_data.cli import main
from tactile_data.models.metrics import classification_metrics
from tactile_data.models.report import to_json
from tactile_data.models.robustness import CONDITIONS
from tactile_data.models.runs import (
    ModelError,
    Settings,
    _load_klr,
    _load_network,
    dataset_content,
    evaluate_models,
    train_model,
)
from tactile_data.models.training import TrainConfig, predict
from tactile_data.synth.barrett import synth_barrett_session
from tactile_data.synth.robotiq import synth_robotiq_session
from tactile_data.torch import MomentFeatureDataset, TripletDataset
from torchtools import coded_episode, converted, write_dataset

TINY = Settings(epochs=1, size=16)


pytestmark = pytest.mark.xdist_group("models/test_runs")  # one xdist worker: its module fixtures built once


@pytest.fixture(scope="module")
def exo(tmp_path_factory):
    """Ten coded-frame episodes of five objects, one stable and one unstable each."""
    out = tmp_path_factory.mktemp("exo")
    rows = [coded_episode(out, f"ep{i}", fps=30, frames=100, label=("stable", "unstable")[i % 2], obj=f"obj{i // 2}")
            for i in range(10)]
    return write_dataset(out, rows)


def test_ndconv_trains_resumes_and_its_report_holds_the_models_own_predictions(exo, tmp_path):
    model_dir, ablation = tmp_path / "ndconv", tmp_path / "ablation"
    first = train_model("ndconv", exo, model_dir, TINY, progress=False)
    assert first["status"] == "trained" and len(first["result"]["losses"]) == 1
    resumed = train_model("ndconv", exo, model_dir, Settings(epochs=2, size=16), progress=False)
    assert resumed["result"]["losses"][:1] == first["result"]["losses"] and len(resumed["result"]["losses"]) == 2
    train_model("ndconv", exo, ablation, Settings(epochs=1, size=16, preset="small-no-ndconv"), progress=False)
    written = evaluate_models("ndconv", exo, [model_dir, ablation], tmp_path / "report", progress=False)
    assert sorted(p.name for p in written) == ["metrics.json", "report.md", "robustness.png", "training_loss.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in written if p.suffix == ".png")
    metrics = json.loads((tmp_path / "report" / "metrics.json").read_text())
    assert set(metrics["models"]) == {"ndconv (small)", "ablation (small-no-ndconv)"}
    entry = metrics["models"]["ndconv (small)"]
    assert set(entry["conditions"]) == set(CONDITIONS)
    info = json.loads((model_dir / "model.json").read_text())
    test = TripletDataset(exo, "test", size=16, split_file=model_dir / "split.json", progress=False)
    labels, stable = predict(_load_network("ndconv", model_dir, info), test, config=TrainConfig(device="cpu"))
    assert entry["test_episodes"] == len(test) == 2
    assert entry["conditions"]["clean"] == classification_metrics(labels, stable > 0.5)
    report = (tmp_path / "report" / "report.md").read_text()
    assert "| ndconv (small) | object | 2 |" in report and "alpha=0.4" in report and "beta=0.08" in report


def test_reports_are_strict_json_where_a_number_is_not_finite():
    assert json.loads(to_json({"loss": [0.5, float("nan")], "f1": float("inf"), "n": 3})) == {
        "loss": [0.5, None], "f1": None, "n": 3}


def test_models_of_one_folder_name_keep_their_own_results(exo, tmp_path):
    first, second = tmp_path / "a" / "model", tmp_path / "b" / "model"
    for folder, seed in ((first, 0), (second, 1)):
        train_model("ndconv", exo, folder, Settings(epochs=1, size=16, seed=seed), progress=False)
    evaluate_models("ndconv", exo, [first, second], tmp_path / "report", progress=False)
    models = json.loads((tmp_path / "report" / "metrics.json").read_text())["models"]
    assert set(models) == {f"{first} (small)", f"{second} (small)"}
    assert [models[name]["model"] for name in sorted(models)] == [str(first), str(second)]
    with pytest.raises(ModelError, match="given twice"):
        evaluate_models("ndconv", exo, [first, tmp_path / "a" / ".." / "a" / "model"], tmp_path / "r2", progress=False)


def test_a_folder_of_another_model_or_an_unfinished_one_is_refused(exo, tmp_path):
    model_dir = tmp_path / "m"
    train_model("ndconv", exo, model_dir, TINY, progress=False)
    with pytest.raises(ModelError, match="holds another model"):
        train_model("ndconv", exo, model_dir, Settings(epochs=1, size=32), progress=False)
    with pytest.raises(ModelError, match="a ndconv model, not sequence"):
        evaluate_models("sequence", exo, [model_dir], tmp_path / "r")
    info = json.loads((model_dir / "model.json").read_text())
    (model_dir / "model.json").write_text(json.dumps({**info, "status": "training"}))
    with pytest.raises(ModelError, match="training did not finish"):
        evaluate_models("ndconv", exo, [model_dir], tmp_path / "r")
    with pytest.raises(ModelError, match="not a model folder"):
        evaluate_models("ndconv", exo, [tmp_path], tmp_path / "r")
    assert not (tmp_path / "r").exists()  # nothing written for a refused evaluation
    with pytest.raises(ValueError, match="unknown preset 'huge'"):
        train_model("ndconv", exo, tmp_path / "fresh", Settings(epochs=1, size=16, preset="huge"))
    assert not (tmp_path / "fresh").exists()


@pytest.mark.parametrize("damage", [b"", b"\x80garbage" * 50])
def test_damaged_weights_are_one_line_errors_for_eval_and_for_resuming(exo, tmp_path, capsys, damage):
    model_dir = tmp_path / "m"
    train_model("ndconv", exo, model_dir, TINY, progress=False)
    (model_dir / "checkpoint.pt").write_bytes(damage)
    assert main(["eval", "ndconv", str(exo), "--model", str(model_dir), "--out", str(tmp_path / "r"), "--quiet"]) == 2
    assert main(["train", "ndconv", str(exo), "--out", str(model_dir), "--size", "16", "--epochs", "2",
                 "--quiet"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if not line.startswith("warning: ")]  # torch's
    assert len(err) == 2 and err[0].startswith(f"error: {model_dir / 'checkpoint.pt'}: unreadable")
    assert err[1].startswith(f"error: {model_dir / 'checkpoint.pt'}: cannot resume from it")
    assert not (tmp_path / "r").exists() and not list(model_dir.glob(".~*"))


def test_the_cli_errors_are_one_line_with_exit_2(exo, tmp_path, capsys):
    assert main(["eval", "ndconv", str(exo), "--model", str(tmp_path), "--out", str(tmp_path / "r")]) == 2
    assert main(["train", "klr", str(tmp_path), "--out", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [f"error: {tmp_path}: not a model folder (no model.json)",
                   f"error: {tmp_path}: not a converted dataset (no episodes.parquet in it or in its dataset/)"]


@pytest.fixture(scope="module")
def robotiq(tmp_path_factory):
    return converted(tmp_path_factory.mktemp("robotiq"), synth_robotiq_session, 24)


def test_klr_is_chosen_by_cross_validation_saved_and_restored_exactly(robotiq, tmp_path, capsys):
    assert main(["train", "klr", str(robotiq), "--out", str(tmp_path / "klr"), "--quiet"]) == 0
    assert "trained klr on" in capsys.readouterr().out
    info = json.loads((tmp_path / "klr" / "model.json").read_text())
    restored = _load_klr(tmp_path / "klr", info)
    test = MomentFeatureDataset(robotiq, "test", split_file=tmp_path / "klr" / "split.json", progress=False)
    X, y, _ = test.to_numpy()
    train = MomentFeatureDataset(robotiq, "train", split_file=tmp_path / "klr" / "split.json", progress=False)
    refit = restored.__class__(c=info["result"]["c"], sigma=info["result"]["sigma"])
    refit.fit(*train.to_numpy()[:2], train.prototypes)
    assert np.array_equal(restored.predict(X, test.prototypes), refit.predict(X, test.prototypes))
    assert main(["eval", "klr", str(robotiq), "--model", str(tmp_path / "klr"), "--out", str(tmp_path / "r"),
                 "--quiet"]) == 0
    damaged = tmp_path / "damaged"
    shutil.copytree(tmp_path / "klr", damaged)
    (damaged / "klr.npz").write_bytes((damaged / "klr.npz").read_bytes()[:100])
    assert main(["eval", "klr", str(robotiq), "--model", str(damaged), "--out", str(tmp_path / "r2"), "--quiet"]) == 2
    assert capsys.readouterr().err.startswith(f"error: {damaged / 'klr.npz'}: unreadable")
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert metrics["overall"]["per-prototype"] == classification_metrics(y, restored.predict(X, test.prototypes))
    assert len(metrics["elimination"]["removed"]) == X.shape[1] == 17
    assert {p.name for p in (tmp_path / "r").iterdir()} >= {"elimination.png", "mds.png", "report.md"}


def test_the_sequence_network_trains_and_evaluates_on_barrett(tmp_path):
    root = converted(tmp_path, synth_barrett_session, 5)
    assert main(["train", "sequence", str(root), "--out", str(tmp_path / "seq"), "--epochs", "2",
                 "--split-by", "random", "--quiet"]) == 0
    info = json.loads((tmp_path / "seq" / "model.json").read_text())
    assert info["result"]["architecture"] == {"channels": 75, "strains": 3}
    assert main(["eval", "sequence", str(root), "--model", str(tmp_path / "seq"), "--out", str(tmp_path / "r"),
                 "--quiet"]) == 0
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert metrics["models"]["seq"]["split"] == "random"
    assert metrics["models"]["seq"]["test_episodes"] == 5 - info["result"]["train_episodes"] > 0
    # another hand's sequences (another channel layout) are refused, not fed to the model
    other = tmp_path / "robotiq"
    other.mkdir()
    robotiq = converted(other, synth_robotiq_session, 5)  # trial_000 ... trial_004: the split's episode ids
    with pytest.raises(ValueError, match="trained on 75"):
        evaluate_models("sequence", robotiq, [tmp_path / "seq"], tmp_path / "r2", progress=False)


def _flip_labels(session, trials) -> None:
    """Flips the labels of some trials of a synthetic session (labels.csv and trial.json agree)."""
    flipped = {"stable": "unstable", "unstable": "stable"}
    for trial in trials:
        meta = json.loads((session / trial / "trial.json").read_text())
        meta["label"] = flipped[meta["label"]]
        (session / trial / "trial.json").write_text(json.dumps(meta))
    lines = (session / "labels.csv").read_text().splitlines()
    rows = [line.split(",") for line in lines[1:]]
    rows = [[t, o, flipped[label] if t in trials else label] for t, o, label in rows]
    (session / "labels.csv").write_text("\n".join([lines[0], *(",".join(row) for row in rows)]) + "\n")


def test_training_resumes_only_on_unchanged_dataset_content_and_overwrite_starts_afresh(tmp_path, capsys):
    from tactile_data.convert import convert

    root = converted(tmp_path, synth_robotiq_session, 4)
    model = tmp_path / "model"
    train = ["train", "sequence", str(root), "--out", str(model), "--split-by", "random", "--length", "8", "--quiet"]
    assert main([*train, "--epochs", "1"]) == 0
    assert main([*train, "--epochs", "2"]) == 0  # unchanged: resumed
    resumed = json.loads((model / "model.json").read_text())["result"]["losses"]
    _flip_labels(tmp_path / "raw", ["trial_000", "trial_002"])
    assert not convert(tmp_path / "raw", root, formats=("parquet",)).failed  # as converted() did
    capsys.readouterr()
    assert main([*train, "--epochs", "3"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"error: {model}: its dataset {root.resolve()} changed since it was trained (episodes changed: 2); "
        "train with --overwrite to start afresh, or into another folder"]
    assert len(json.loads((model / "model.json").read_text())["result"]["losses"]) == 2  # left as it was
    assert main([*train, "--epochs", "1", "--overwrite"]) == 0
    again = json.loads((model / "model.json").read_text())
    assert len(again["result"]["losses"]) == 1 and again["result"]["losses"] != resumed[:1]  # other labels
    assert again["dataset_episodes"] == dataset_content(root)


@pytest.mark.parametrize(("option", "value"), [("--lr", "inf"), ("--lr", "0"), ("--lr", "nan"), ("--adam-eps", "0"),
                                               ("--adam-eps", "-1e-8")])
def test_non_finite_or_non_positive_optimiser_settings_are_refused_up_front(exo, tmp_path, capsys, option, value):
    with pytest.raises(SystemExit) as exit_:
        main(["train", "ndconv", str(exo), "--out", str(tmp_path / "m"), f"{option}={value}"])
    assert exit_.value.code == 2
    assert f"{option}: must be a positive finite number, not {value}" in capsys.readouterr().err
    assert not (tmp_path / "m").exists()
    with pytest.raises(ValueError, match="must be a positive finite number"):
        train_model("ndconv", exo, tmp_path / "m", Settings(lr=float(value)) if option == "--lr"
                    else Settings(adam_eps=float(value)))


def test_a_loss_that_becomes_nan_fails_the_training_and_eval_refuses_the_model(exo, tmp_path, capsys):
    model = tmp_path / "m"
    train = ["train", "ndconv", str(exo), "--out", str(model), "--size", "16", "--epochs", "2", "--quiet"]
    assert main([*train, "--lr", "1e12"]) == 1
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(f"error: {model}: training failed: the loss became nan in epoch ")
    assert "--overwrite" in line and "resume" not in line
    info = json.loads((model / "model.json").read_text())
    assert info["status"] == "failed" and info["reason"].startswith("the loss became nan in epoch ")
    assert main(["eval", "ndconv", str(exo), "--model", str(model), "--out", str(tmp_path / "r"), "--quiet"]) == 2
    assert main([*train, "--lr", "1e12"]) == 2  # not resumed into the same failure
    assert capsys.readouterr().err.splitlines() == [
        f"error: {model}: its training failed ({info['reason']}); it has no model to evaluate",
        f"error: {model}: its training failed ({info['reason']}); train with --overwrite to start afresh, "
        "or into another folder"]
    assert not (tmp_path / "r").exists()
    assert main([*train, "--epochs", "1", "--overwrite"]) == 0
    assert json.loads((model / "model.json").read_text())["status"] == "trained"
    state = torch.load(model / "checkpoint.pt", weights_only=True)
    next(iter(state["model"].values())).fill_(float("nan"))  # weights of a run that recorded no failure
    torch.save(state, model / "checkpoint.pt")
    assert main(["eval", "ndconv", str(exo), "--model", str(model), "--out", str(tmp_path / "r"), "--quiet"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"error: {model / 'checkpoint.pt'}: its weights are not finite (the training diverged)"]


def test_a_model_of_the_wrong_kind_of_dataset_is_refused_in_one_plain_sentence(exo, robotiq, tmp_path, capsys):
    assert main(["train", "klr", str(exo), "--out", str(tmp_path / "klr"), "--quiet"]) == 2
    assert main(["train", "ndconv", str(robotiq), "--out", str(tmp_path / "nd"), "--size", "16", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "SplitSpec(" not in err and "standardize=False" not in err
    klr, ndconv = [line for line in err.splitlines() if line.startswith("error: ")]
    assert klr == (f"error: {exo}: none of its labelled episodes has moment features (10 without taxels); moment "
                   "features (klr's input) need taxel pads, as robotiq, barrett and taxel-csv datasets have")
    assert re.fullmatch(rf"error: {re.escape(str(robotiq))}: no labelled training episodes for ndconv \(\d+ without "
                        r"camera 0\); ndconv needs frames of a tactile camera, as exo datasets have", ndconv)


def test_a_mistyped_model_json_or_klr_npz_is_one_line_naming_the_file(exo, robotiq, tmp_path, capsys):
    nd, klr = tmp_path / "nd", tmp_path / "klr"
    train_model("ndconv", exo, nd, TINY, progress=False)
    train_model("klr", robotiq, klr, progress=False)
    info = json.loads((nd / "model.json").read_text())
    info["result"]["optimiser"]["batch_size"] = "32"
    (nd / "model.json").write_text(json.dumps(info))
    info = json.loads((klr / "model.json").read_text())
    (klr / "model.json").write_text(json.dumps({**info, "settings": {**info["settings"], "seed": "0"}}))
    broken = tmp_path / "broken"
    shutil.copytree(klr, broken)
    (broken / "model.json").write_text(json.dumps(info))
    with np.load(klr / "klr.npz") as arrays:
        mistyped = {**arrays, "shapeless/X_fit_": arrays["shapeless/X_fit_"].astype(str)}
    np.savez(broken / "klr.npz", **mistyped)
    fifo = tmp_path / "fifo"
    shutil.copytree(klr, fifo)
    (fifo / "model.json").write_text(json.dumps(info))
    (fifo / "klr.npz").unlink()
    os.mkfifo(fifo / "klr.npz")  # would block np.load until a writer came
    for kind, folder, dataset in (("ndconv", nd, exo), ("klr", klr, robotiq), ("klr", broken, robotiq),
                                  ("klr", fifo, robotiq)):
        assert main(["eval", kind, str(dataset), "--model", str(folder), "--out", str(tmp_path / "r"), "--quiet"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"error: {nd / 'model.json'}: not a tactile-data model (result.optimiser.batch_size is '32')",
        f"error: {klr / 'model.json'}: not a tactile-data model (seed must be int, not '0')",
        f"error: {broken / 'klr.npz'}: not a fitted kernel logistic regression (shapeless/X_fit_ is not 17 finite "
        "features per point)",
        f"error: {fifo / 'klr.npz'}: unreadable (not a regular file (a FIFO); only regular files are read)"]
