"""Training and evaluating the bundled models on a converted dataset, as ``tactile-data train`` and
``tactile-data eval`` do.

A model folder holds ``model.json`` (the kind, the settings, the dataset and the training's
result; ``"status": "trained"`` once complete), ``split.json`` (the split, with the feature
statistics of the training split) and the weights: ``checkpoint.pt`` (state dicts, read with
``weights_only=True``) for the networks, ``klr.npz`` for the kernel logistic regression. Training
a network again into the same folder with the same settings, on a dataset whose content is
unchanged (each episode's row and files, as ``model.json`` records them), resumes it; a training
whose loss or weights became non-finite ends ``"status": "failed"`` with its reason, and is never
evaluated or resumed (``--overwrite`` starts afresh).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any, get_args, get_type_hints

import numpy as np
import torch

from tactile_data.atomic import atomic_path
from tactile_data.errors import FileError, described, reason
from tactile_data.files import open_regular
from tactile_data.formats.digest import episode_digests
from tactile_data.formats.parquet_dataset import open_dataset, read_episode_rows
from tactile_data.jsonfile import load_json_file
from tactile_data.lock import output_lock
from tactile_data.models.klr import KernelLogisticRegression, PrototypeKLR
from tactile_data.models.klr_analysis import backward_elimination, loo_object_cv, mds
from tactile_data.models.metrics import classification_metrics
from tactile_data.models.ndconv_net import PRESETS, NDConvNet
from tactile_data.models.report import Report, markdown_table, to_json
from tactile_data.models.robustness import robustness
from tactile_data.models.sequence_net import TaxelSequenceNet
from tactile_data.models.training import CHECKPOINT, TrainConfig, TrainingFailed, predict, train
from tactile_data.torch import MomentFeatureDataset, TaxelSequenceDataset, TripletDataset
from tactile_data.torch.splits import Split

__all__ = ["KINDS", "ModelError", "Settings", "TrainingFailed", "dataset_content", "evaluate_models", "train_model"]

MODEL_FILE, SPLIT_FILE, KLR_FILE = "model.json", "split.json", "klr.npz"
FORMAT = 1
# The (c, sigma) grid of the KLR's leave-one-object-out selection; sigma in units of the feature
# count, the mean squared distance of standardised features being twice that.
KLR_CS = (1e-3, 1e-2, 1e-1, 1.0)
KLR_SIGMAS = (0.0625, 0.25, 1.0, 4.0, 16.0)
ELIMINATION_FOLDS = 5  # backward elimination cross-validates over objects in this many folds (d^2 / 2 of them)
# What each kind's training needs of a dataset, for the error when none of its episodes has it.
NEEDS = {"ndconv": "frames of a tactile camera, as exo datasets have",
         "sequence": "taxel pads over time, as barrett and robotiq datasets have"}


class ModelError(ValueError):
    """A model folder that cannot be used (the message names it)."""


@dataclass(frozen=True)
class Settings:
    """How a model is trained (``None``: the kind's default).

    Attributes:
        epochs: Training epochs (networks; default 30, as the paper).
        preset: NDConvNet preset (default ``small``).
        seed: Seeds the split, the initial weights and the batches.
        size: Frame side for NDConvNet (default 256).
        length: Sequence length for TaxelSequenceNet (default 64).
        split_by: ``"object"`` (unseen objects in the test split) or ``"random"``.
        test_fraction: Share of the episodes (objects) held out for testing.
        lr: Adam's learning rate (default: the kind's; ndconv 1e-4, as the paper).
        adam_eps: Adam's epsilon (default: the kind's; ndconv 1e-3, as the paper).
    """

    epochs: int | None = None
    preset: str | None = None
    seed: int = 0
    size: int | None = None
    length: int | None = None
    split_by: str = "object"
    test_fraction: float = 0.2
    lr: float | None = None
    adam_eps: float | None = None

    def __post_init__(self) -> None:
        for name, hint in get_type_hints(type(self)).items():
            value, kinds = getattr(self, name), get_args(hint) or (hint,)
            kinds = (*kinds, int) if float in kinds else kinds  # a float field takes an integer too
            if isinstance(value, bool) or not isinstance(value, kinds):
                shown = " or ".join("None" if k is type(None) else k.__name__ for k in dict.fromkeys(kinds))
                raise TypeError(f"{name} must be {shown}, not {value!r}")
        for name in ("epochs", "size", "length", "lr", "adam_eps"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, not {value}")

    def split_args(self) -> dict[str, Any]:
        return {"split_by": self.split_by, "test_fraction": self.test_fraction, "seed": self.seed}


def _write_json(path: Path, value: Any) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(to_json(value), encoding="utf-8")


def _read_model(folder: Path, kind: str) -> dict[str, Any]:
    try:
        info = load_json_file(folder / MODEL_FILE)
    except FileNotFoundError:
        raise ModelError(f"{folder}: not a model folder (no {MODEL_FILE})") from None
    except FileError as error:  # a FIFO, too large or deep, not JSON: one line naming it
        raise ModelError(str(error)) from None
    if not isinstance(info, dict) or info.get("format") != FORMAT or info.get("kind") not in KINDS:
        raise ModelError(f"{folder / MODEL_FILE}: not a tactile-data model")
    if info["kind"] != kind:
        raise ModelError(f"{folder}: a {info['kind']} model, not {kind}")
    if info.get("status") == "failed":
        raise ModelError(f"{folder}: its training failed ({info.get('reason')}); it has no model to evaluate")
    if info.get("status") != "trained":
        raise ModelError(f"{folder}: training did not finish (train again into it to resume)")
    try:
        if not isinstance(info["settings"], dict):
            raise TypeError("settings is not an object")
        Settings(**info["settings"])
        _check_result(kind, info["result"])
    except (KeyError, TypeError, ValueError) as error:
        raise ModelError(f"{folder / MODEL_FILE}: not a tactile-data model ({error})") from None
    return info


# The fields of each kind's "result" in model.json that evaluation reads, and their types.
RESULT_FIELDS: dict[str, dict[str, type | tuple[type, ...]]] = {
    "klr": {"c": (int, float), "sigma": (int, float), "cv_accuracy": (int, float), "features": list},
    "ndconv": {"architecture": dict, "losses": list, "parameters": int, "optimiser": dict},
    "sequence": {"architecture": dict, "losses": list, "parameters": int, "optimiser": dict, "channels": list},
}


def _check_result(kind: str, result: Any) -> None:
    """Raises TypeError naming the first field of a model's result that is missing or mistyped."""
    if not isinstance(result, dict):
        raise TypeError("result is not an object")
    for name, kinds in RESULT_FIELDS[kind].items():
        if isinstance(result.get(name), bool) or not isinstance(result.get(name), kinds):
            raise TypeError(f"result.{name} is {result.get(name)!r}")
    batch = result["optimiser"].get("batch_size", 0) if kind != "klr" else 1
    if not (_count(batch) and batch > 0):
        raise TypeError(f"result.optimiser.batch_size is {batch!r}")
    architecture = result.get("architecture", {})
    if kind == "sequence" and (set(architecture) != {"channels", "strains"}
                               or not all(map(_count, architecture.values()))):
        raise TypeError(f"result.architecture is {architecture!r}")


def _count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _config(settings: Settings, **defaults: Any) -> TrainConfig:
    config = replace(TrainConfig(seed=settings.seed), **defaults)
    if settings.epochs is not None:
        config = replace(config, epochs=settings.epochs)
    if settings.lr is not None:
        config = replace(config, lr=settings.lr)
    return replace(config, eps=settings.adam_eps) if settings.adam_eps is not None else config


# --- the networks ------------------------------------------------------------------------------

def _ndconv_data(root: Path, split: Split, settings: Settings, progress: bool, **split_args: Any) -> TripletDataset:
    return TripletDataset(root, split, size=settings.size or 256, random_t=split == "train", progress=progress,
                          **split_args)


def _sequence_data(root: Path, split: Split, settings: Settings, progress: bool,
                   **split_args: Any) -> TaxelSequenceDataset:
    return TaxelSequenceDataset(root, split, length=settings.length or 64, progress=progress, **split_args)


def _architecture(kind: str, dataset: Any) -> dict[str, Any]:
    if kind == "sequence":
        strains = sum(name.endswith(".effort") for name in dataset.channels)
        return {"channels": len(dataset.channels), "strains": strains}
    return {}


def _network(kind: str, settings: Settings, architecture: dict[str, Any]) -> torch.nn.Module:
    if kind == "ndconv":
        return NDConvNet(settings.preset or "small", settings.size or 256)
    return TaxelSequenceNet(**architecture)


@dataclass(frozen=True)
class _Network:
    """What differs between the two networks' runs."""

    key: str
    data: Callable[..., Any]
    defaults: dict[str, Any]  # TrainConfig fields


NETWORKS = {
    "ndconv": _Network("triplets", _ndconv_data, {}),  # the paper's optimiser settings
    "sequence": _Network("sequence", _sequence_data, {"lr": 1e-3, "eps": 1e-8}),  # Adam's defaults
}


def _resolved(kind: str, settings: Settings) -> Settings:
    if kind == "ndconv":
        if settings.preset is not None and settings.preset not in PRESETS:
            raise ValueError(f"unknown preset {settings.preset!r} (presets: {', '.join(PRESETS)})")
        return replace(settings, preset=settings.preset or "small", size=settings.size or 256)
    if kind == "sequence":
        if settings.length is not None and settings.length < 4:
            raise ValueError(f"the sequence length must be at least 4 (the network pools in time), "
                             f"not {settings.length}")
        return replace(settings, length=settings.length or 64)
    return settings


def _train_network(kind: str, root: Path, out: Path, settings: Settings,
                   progress: bool) -> tuple[dict[str, Any], Any]:
    spec = NETWORKS[kind]
    dataset = spec.data(root, "train", settings, progress, **settings.split_args())
    if not len(dataset):
        left_out = "; ".join(f"{len(ids)} {reason}" for reason, ids in dataset.excluded.items())
        raise ValueError(f"{root}: no labelled training episodes for {kind}" + (f" ({left_out})" if left_out else "")
                         + f"; {kind} needs {NEEDS[kind]}")
    architecture = _architecture(kind, dataset)
    torch.manual_seed(settings.seed)  # the initial weights
    model = _network(kind, settings, architecture)
    config = _config(settings, **spec.defaults)
    losses = train(model, dataset, out, key=spec.key, config=config, progress=progress)
    return {"architecture": architecture, "losses": losses, "train_episodes": len(dataset),
            "parameters": sum(p.numel() for p in model.parameters()), "optimiser": asdict(config),
            **({"channels": dataset.channels} if kind == "sequence" else {})}, dataset


def _load_network(kind: str, folder: Path, info: dict[str, Any]) -> torch.nn.Module:
    model = _network(kind, Settings(**info["settings"]), info["result"]["architecture"])
    try:
        state = torch.load(folder / CHECKPOINT, weights_only=True, map_location="cpu")
        model.load_state_dict(state["model"])
    except Exception as error:  # noqa: BLE001 - any unreadable or foreign file: one line
        raise ModelError(f"{folder / CHECKPOINT}: unreadable, or not this model's weights "
                         f"({described(error)})") from None
    if not all(torch.isfinite(p).all() for p in model.parameters()):
        raise ModelError(f"{folder / CHECKPOINT}: its weights are not finite (the training diverged)")
    return model


# --- the kernel logistic regression ------------------------------------------------------------

def _train_klr(root: Path, out: Path, settings: Settings, progress: bool) -> tuple[dict[str, Any], Any]:
    dataset = MomentFeatureDataset(root, "train", progress=progress, **settings.split_args())
    X, y, groups = dataset.to_numpy()
    if len(np.unique(y)) < 2:
        raise ValueError(f"{root}: the training split needs stable and unstable grasps, it has {len(y)} of one")
    d = X.shape[1]
    search = loo_object_cv(X, y, groups, KLR_CS, [s * d for s in KLR_SIGMAS])
    model = PrototypeKLR(c=search.c, sigma=search.sigma).fit(X, y, dataset.prototypes)
    arrays = _klr_arrays(model)
    with atomic_path(out / KLR_FILE) as tmp, open(tmp, "wb") as file:
        np.savez(file, **arrays)  # type: ignore[arg-type]  # numpy's stub types **kwds as allow_pickle
    return {"c": search.c, "sigma": search.sigma, "cv_accuracy": search.best_accuracy,
            "train_episodes": len(y), "features": dataset.feature_names}, dataset


def _klr_arrays(model: PrototypeKLR) -> dict[str, np.ndarray]:
    """The fitted models as arrays: ``<model>/<attribute>``, ``shapeless`` and ``prototype=<p>``."""
    models: dict[str, Any] = {"shapeless": model.shapeless_,
                              **{f"prototype={p}": m for p, m in model.models_.items()}}
    arrays = {}
    for name, fitted in models.items():
        if isinstance(fitted, KernelLogisticRegression):
            arrays.update({f"{name}/{k}": np.asarray(v) for k, v in vars(fitted).items() if k.endswith("_")})
        else:  # a prototype whose grasps were all of one class
            arrays[f"{name}/constant"] = np.asarray(fitted)
    return arrays


def _load_klr(folder: Path, info: dict[str, Any]) -> PrototypeKLR:
    result = info["result"]
    model = PrototypeKLR(c=result["c"], sigma=result["sigma"])
    model.models_ = {}
    try:
        with open_regular(folder / KLR_FILE) as file, np.load(file, allow_pickle=False) as arrays:
            fitted: dict[str, dict[str, np.ndarray]] = {}
            for key in arrays.files:
                name, _, attribute = key.partition("/")
                fitted.setdefault(name, {})[attribute] = arrays[key]
    except Exception as error:  # noqa: BLE001 - truncated, bad CRC, not an npz: one line
        detail = error.strerror if isinstance(error, OSError) and error.strerror else described(error)
        raise ModelError(f"{folder / KLR_FILE}: unreadable ({detail})") from None
    problem = _klr_problem(fitted, len(result["features"]))
    if problem is not None:
        raise ModelError(f"{folder / KLR_FILE}: not a fitted kernel logistic regression ({problem})")
    for name, attributes in fitted.items():
        if "constant" in attributes:
            restored: Any = attributes["constant"].item()
        else:
            restored = KernelLogisticRegression(c=result["c"], sigma=result["sigma"])
            for attribute, value in attributes.items():
                setattr(restored, attribute, value if value.ndim else value.item())
        if name == "shapeless":
            model.shapeless_ = restored
        else:
            model.models_[int(name.removeprefix("prototype="))] = restored
    return model


def _klr_problem(fitted: dict[str, dict[str, np.ndarray]], features: int) -> str | None:
    """What is wrong with the arrays of a ``klr.npz`` (``None``: usable) for ``features`` inputs."""
    if "shapeless" not in fitted:
        return "no shapeless model"
    for name, arrays in fitted.items():
        if name != "shapeless" and not name.removeprefix("prototype=").lstrip("-").isdigit():
            return f"{name}: not a prototype's model"
        if "constant" in arrays:
            if arrays["constant"].shape != () or arrays["constant"].dtype.kind not in "iu":
                return f"{name}/constant is not a label"
            continue
        missing = {"X_fit_", "dual_coef_", "intercept_", "classes_"} - set(arrays)
        if missing:
            return f"{name}: no {', '.join(sorted(missing))}"
        x, v, b = arrays["X_fit_"], arrays["dual_coef_"], arrays["intercept_"]
        if x.dtype.kind != "f" or x.ndim != 2 or x.shape[1] != features or not np.isfinite(x).all():
            return f"{name}/X_fit_ is not {features} finite features per point"
        if v.dtype.kind != "f" or v.shape != (len(x),) or not np.isfinite(v).all():
            return f"{name}/dual_coef_ is not one finite weight per point"
        if b.dtype.kind != "f" or b.shape != () or not np.isfinite(b):
            return f"{name}/intercept_ is not a finite number"
        if arrays["classes_"].shape != (2,) or arrays["classes_"].dtype.kind not in "iu":
            return f"{name}/classes_ is not two labels"
    return None


# --- training ----------------------------------------------------------------------------------

KINDS = ("ndconv", "klr", "sequence")


def dataset_content(root: str | Path) -> dict[str, str]:
    """Each episode's content, as a digest (:func:`~tactile_data.formats.digest.episode_digests`: its
    rows and, in a convert output, the SHA-256 of its dataset files in its manifest). A resumed
    training must find them unchanged.

    Raises:
        FileNotFoundError: ``root`` is not a converted dataset.
    """
    dataset = open_dataset(root).root
    return episode_digests(dataset, read_episode_rows(dataset))


def _changes(before: Any, now: dict[str, str]) -> str | None:
    """How a dataset's episodes differ from those a model folder records (``None``: the same)."""
    if before == now:
        return None
    if not isinstance(before, dict):
        return "its model.json records no dataset content"
    counts = {"changed": sum(1 for e in now if e in before and before[e] != now[e]),
              "added": len(now.keys() - before.keys()), "removed": len(before.keys() - now.keys())}
    return "episodes " + ", ".join(f"{what}: {n}" for what, n in counts.items() if n)


def _check_resumable(out: Path, info: dict[str, Any]) -> None:
    """Refuses a model folder that holds weights of another training than ``info``'s: another
    kind, other settings (the epochs aside), a failed run, or other dataset content."""
    if not ((out / MODEL_FILE).exists() and any((out / name).exists() for name in (CHECKPOINT, KLR_FILE))):
        return
    afresh = "train with --overwrite to start afresh, or into another folder"
    try:
        before = load_json_file(out / MODEL_FILE)
        held = (before["kind"], {k: v for k, v in before["settings"].items() if k != "epochs"})
    except FileError as error:
        raise ModelError(f"{error}; {afresh}") from None
    except (OSError, KeyError, TypeError, AttributeError) as error:
        raise ModelError(f"{out / MODEL_FILE}: unreadable ({reason(error)}); {afresh}") from None
    if held != (info["kind"], {k: v for k, v in info["settings"].items() if k != "epochs"}):
        raise ModelError(f"{out}: holds another model ({held[0]}, {held[1]}); {afresh}")
    if before.get("status") == "failed":
        raise ModelError(f"{out}: its training failed ({before.get('reason')}); {afresh}")
    if (changes := _changes(before.get("dataset_episodes"), info["dataset_episodes"])) is not None:
        raise ModelError(f"{out}: its dataset {info['dataset']} changed since it was trained ({changes}); {afresh}")


def train_model(kind: str, root: str | Path, out: str | Path, settings: Settings = Settings(), *,
                overwrite: bool = False, progress: bool = True) -> dict[str, Any]:
    """Trains a bundled model on the training split of the dataset at ``root`` into the folder
    ``out``; returns what ``model.json`` holds. A network trained there before with the same
    settings on the same dataset content resumes; ``overwrite`` starts afresh whatever ``out`` holds.

    Raises:
        ModelError: ``out`` holds another model, a failed one, or one of other dataset content
            (without ``overwrite``), or is in use by another run.
        TrainingFailed: The loss or the weights became non-finite.
        ValueError: The dataset has no usable training episodes, or the checkpoint cannot be resumed
            from (``model.json`` records the failure, as for TrainingFailed).
    """
    if kind not in KINDS:
        raise ValueError(f"unknown model {kind!r} (models: {', '.join(KINDS)})")
    root, out, settings = Path(root), Path(out), _resolved(kind, settings)
    content = dataset_content(root)
    out.mkdir(parents=True, exist_ok=True)
    with output_lock(out):
        info: dict[str, Any] = {"format": FORMAT, "kind": kind, "settings": asdict(settings),
                                "dataset": str(root.resolve()), "dataset_episodes": content, "status": "training"}
        if overwrite:
            for name in (CHECKPOINT, KLR_FILE, SPLIT_FILE, MODEL_FILE):  # the weights first
                (out / name).unlink(missing_ok=True)
        _check_resumable(out, info)
        _write_json(out / MODEL_FILE, info)
        trainer = _train_klr if kind == "klr" else partial(_train_network, kind)
        try:
            result, dataset = trainer(root, out, settings, progress)
        except (TrainingFailed, ValueError) as failure:  # never left as a training to resume
            losses = failure.losses if isinstance(failure, TrainingFailed) else []
            info.update(status="failed", reason=str(failure), result={"losses": losses})
            _write_json(out / MODEL_FILE, info)
            if isinstance(failure, TrainingFailed):
                raise TrainingFailed(f"{out}: training failed: {failure} (a lower learning rate or a larger Adam "
                                     "epsilon may help; train again with --overwrite)", losses) from None
            raise
        with atomic_path(out / SPLIT_FILE) as tmp:
            dataset.save_split(tmp)
        info.update(status="trained", result=result)
        _write_json(out / MODEL_FILE, info)
    return info


# --- evaluation --------------------------------------------------------------------------------

def _few(names: Sequence[str]) -> str:
    """A list of channel names, shortened for one line."""
    return f"{len(names)} ({', '.join(names[:3])}{', ...' if len(names) > 3 else ''})"


def _names(runs: Sequence[tuple[Path, dict[str, Any]]]) -> list[str]:
    """Each model's name in the report: its folder's name (and preset); the whole path where two
    folders share a name, so that no model's results replace another's.

    Raises:
        ModelError: One folder is given twice.
    """
    folders = [folder.resolve() for folder, _ in runs]
    if len(set(folders)) < len(folders):
        raise ModelError(f"{next(f for f in folders if folders.count(f) > 1)}: given twice as --model")
    bases = [folder.name for folder, _ in runs]
    names = [str(folder) if bases.count(folder.name) > 1 else folder.name for folder, _ in runs]
    return [f"{name} ({preset})" if (preset := info["settings"].get("preset")) else name
            for name, (_, info) in zip(names, runs)]


def _loss_figure(runs: Sequence[tuple[str, dict[str, Any]]]) -> Callable[[Any], None]:
    def draw(figure: Any) -> None:
        axes = figure.add_subplot()
        for name, info in runs:
            losses = info["result"]["losses"]
            axes.plot(range(1, len(losses) + 1), losses, marker=".", label=name)
        axes.set(xlabel="epoch", ylabel="training cross-entropy", title="Training loss")
        axes.legend()
    return draw


def _evaluate_networks(kind: str, root: Path, folders: Sequence[Path], progress: bool) -> Report:
    runs = [(folder, _read_model(folder, kind)) for folder in folders]
    rows: list[list[Any]] = []
    metrics: dict[str, Any] = {}
    report = Report(f"{kind} evaluation on {root}", {"kind": kind, "dataset": str(root.resolve()), "models": metrics})
    for name, (folder, info) in zip(_names(runs), runs):
        settings = Settings(**info["settings"])
        model = _load_network(kind, folder, info)
        dataset = NETWORKS[kind].data(root, "test", settings, progress, split_file=folder / SPLIT_FILE)
        if not len(dataset):
            raise ValueError(f"{root}: none of its episodes is in the test split of {folder}")
        trained_on = info["result"].get("channels")
        if trained_on is not None and dataset.channels != trained_on:
            raise ValueError(f"{root}: its sequences have the channels {_few(dataset.channels)}, {folder} was "
                             f"trained on {_few(trained_on)}")
        config = TrainConfig(batch_size=info["result"]["optimiser"]["batch_size"])
        if kind == "ndconv":
            results = robustness(model, dataset, config, progress=progress)
        else:
            labels, stable = predict(model, dataset, key=NETWORKS[kind].key, config=config, progress=progress)
            results = {"clean": classification_metrics(labels, stable > 0.5)}
        metrics[name] = {"model": str(folder), "settings": info["settings"], "split": settings.split_by,
                         "test_episodes": len(dataset), "parameters": info["result"]["parameters"],
                         "conditions": results}
        rows.append([name, settings.split_by, len(dataset), *(r["accuracy"] for r in results.values())])
        header = list(results)
    report.section("Accuracy on the test split",
                   "Test episodes are those of each model's saved split"
                   + (" (unseen objects for `object` splits)." if kind != "klr" else "."),
                   markdown_table(["model", "split", "test episodes", *header], rows))
    if kind == "ndconv":
        report.section("Robustness", "Contrast `255·(I/255)^α` and Gaussian noise of σ ∈ [0, β·255] applied to "
                       "every test frame (Zhao et al., Tables I–II); the noise is seeded per item.")
        report.figure("robustness.png", "accuracy under contrast and noise", _robustness_figure(metrics))
    f1_rows = [[name, m["conditions"]["clean"]["f1"], m["conditions"]["clean"]["confusion"]]
               for name, m in metrics.items()]
    report.section("F1 (stable) and confusion", "Confusion: [[unstable→unstable, unstable→stable], "
                   "[stable→unstable, stable→stable]] on the clean test split.",
                   markdown_table(["model", "F1", "confusion"], f1_rows))
    report.figure("training_loss.png", "training loss", _loss_figure(list(zip(_names(runs), (i for _, i in runs)))))
    return report


def _robustness_figure(metrics: dict[str, Any]) -> Callable[[Any], None]:
    def draw(figure: Any) -> None:
        contrast, noise = figure.subplots(1, 2, sharey=True)
        for name, m in metrics.items():
            conditions = m["conditions"]
            alphas = [1.0] + [float(c.split("=")[1]) for c in conditions if c.startswith("alpha")]
            betas = [0.0] + [float(c.split("=")[1]) for c in conditions if c.startswith("beta")]
            clean = conditions["clean"]["accuracy"]
            contrast.plot(alphas, [clean] + [conditions[f"alpha={a}"]["accuracy"] for a in alphas[1:]], "o-",
                          label=name)
            noise.plot(betas, [clean] + [conditions[f"beta={b}"]["accuracy"] for b in betas[1:]], "o-", label=name)
        contrast.set(xlabel="contrast α (1 = clean)", ylabel="test accuracy", ylim=(0, 1.02))
        contrast.invert_xaxis()
        noise.set(xlabel="noise β (0 = clean)")
        noise.legend(fontsize="small")
    return draw


def _evaluate_klr(root: Path, folders: Sequence[Path], progress: bool) -> Report:
    if len(folders) != 1:
        raise ValueError("klr evaluates one model folder at a time")
    folder = folders[0]
    info = _read_model(folder, "klr")
    result = info["result"]
    model = _load_klr(folder, info)
    train_set = MomentFeatureDataset(root, "train", split_file=folder / SPLIT_FILE, progress=progress)
    test_set = MomentFeatureDataset(root, "test", split_file=folder / SPLIT_FILE, progress=progress)
    X, y, groups = train_set.to_numpy()
    Xt, yt, _ = test_set.to_numpy()
    if not len(yt):
        raise ValueError(f"{root}: none of its episodes is in the test split of {folder}")
    prototypes = test_set.prototypes
    predicted = {"per-prototype": model.predict(Xt, prototypes), "shapeless": model.shapeless_.predict(Xt)}
    overall = {name: classification_metrics(yt, p) for name, p in predicted.items()}
    per_prototype = {int(p): {name: classification_metrics(yt[prototypes == p], pred[prototypes == p])
                              for name, pred in predicted.items()} for p in np.unique(prototypes)}
    _, object_index = np.unique(groups, return_inverse=True)
    elimination = backward_elimination(X, y, object_index % ELIMINATION_FOLDS, result["c"], result["sigma"],
                                       test=(Xt, yt),
                                       feature_names=train_set.feature_names)
    metrics = {"kind": "klr", "dataset": str(root.resolve()), "model": str(folder), "c": result["c"],
               "sigma": result["sigma"], "test_episodes": len(yt), "overall": overall,
               "per_prototype": per_prototype,
               "elimination": {"removed": list(elimination.names), "dims": elimination.dims.tolist(),
                               "cv_accuracy": elimination.accuracy.tolist(),
                               "test_accuracy": np.asarray(elimination.test_accuracy).tolist()}}
    report = Report(f"klr evaluation on {root}", metrics)
    report.section("Model", f"Kernel logistic regression (Hyttinen et al.), c = {result['c']:.4g}, σ = "
                   f"{result['sigma']:.4g} (chosen by leave-one-object-out cross-validation on the training "
                   f"split: {result['cv_accuracy']:.1%}), {len(result['features'])} features, {len(y)} training "
                   f"and {len(yt)} test grasps.")
    rows = [["all", overall["per-prototype"]["n"], overall["per-prototype"]["accuracy"],
             overall["shapeless"]["accuracy"], overall["per-prototype"]["f1"], overall["shapeless"]["f1"]]]
    rows += [[f"prototype {p}", m["per-prototype"]["n"], m["per-prototype"]["accuracy"], m["shapeless"]["accuracy"],
              m["per-prototype"]["f1"], m["shapeless"]["f1"]] for p, m in per_prototype.items()]
    report.section("Per-prototype models against the shapeless model (test split)",
                   markdown_table(["grasps", "n", "accuracy per prototype", "accuracy shapeless", "F1 per prototype",
                                   "F1 shapeless"], rows))
    report.section("Backward feature elimination (Fig. 6)",
                   "At each step the feature whose removal lowers the accuracy on the training split least "
                   f"({ELIMINATION_FOLDS}-fold cross-validation over objects) is removed (ties: the lower mean "
                   "log-loss); test accuracy is that of the model refitted on the features kept. Removed first to "
                   "last: "
                   + ", ".join(f"`{name}`" for name in elimination.names) + ".")
    report.figure("elimination.png", "accuracy against the number of features", _elimination_figure(elimination))
    report.section("MDS of the grasp features (Fig. 7)")
    report.figure("mds.png", "MDS projection of the test grasps", _mds_figure(Xt, yt, prototypes))
    return report


def _elimination_figure(elimination: Any) -> Callable[[Any], None]:
    def draw(figure: Any) -> None:
        axes = figure.add_subplot()
        axes.plot(elimination.dims, elimination.accuracy, "o-", label="cross-validated over objects (train)")
        if elimination.test_accuracy is not None:
            axes.plot(elimination.dims, elimination.test_accuracy, "s--", label="test split")
        axes.set(xlabel="feature dimensions kept", ylabel="accuracy", ylim=(0, 1.02),
                 title="Backward feature elimination")
        axes.invert_xaxis()
        axes.legend()
    return draw


def _mds_figure(X: np.ndarray, y: np.ndarray, prototypes: np.ndarray) -> Callable[[Any], None]:
    def draw(figure: Any) -> None:
        kinds = np.unique(prototypes)
        axes = np.atleast_1d(figure.subplots(1, len(kinds), squeeze=False)[0])
        for ax, p in zip(axes, kinds):
            chosen = prototypes == p
            points = mds(X[chosen]) if chosen.sum() > 2 else np.zeros((int(chosen.sum()), 2))
            for label, colour, text in ((1, "tab:green", "stable"), (0, "tab:red", "unstable")):
                at = y[chosen] == label
                ax.scatter(points[at, 0], points[at, 1], s=12, c=colour, label=text)
            ax.set(title=f"prototype {p}", xticks=[], yticks=[])
        axes[0].legend(fontsize="small")
    return draw


def evaluate_models(kind: str, root: str | Path, folders: Sequence[str | Path], out: str | Path, *,
                    progress: bool = True) -> list[Path]:
    """Evaluates trained models on the test split of their saved split and writes ``metrics.json``,
    ``report.md`` and PNG plots into ``out``; for ndconv the alpha / beta sweep of every model,
    side by side in one table. Returns the files written.

    Raises:
        ModelError: A folder is not a finished model of this kind.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown model {kind!r} (models: {', '.join(KINDS)})")
    root, out = Path(root), Path(out)
    report = (_evaluate_klr(root, [Path(f) for f in folders], progress) if kind == "klr"
              else _evaluate_networks(kind, root, [Path(f) for f in folders], progress))
    out.mkdir(parents=True, exist_ok=True)
    with output_lock(out):
        return report.write(out)

