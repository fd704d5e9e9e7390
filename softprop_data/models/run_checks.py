"""The ranges of every number in ``run.json``, checked before anything is built from it.

``run.json`` is untrusted input (a run folder may come from anywhere): a latent of 1e12, an image of
100,000 x 100,000 pixels or an unknown model would otherwise be allocated or looked up first. Each
field below has a type and a range (docs/models.md, "run.json"); ``check_run`` refuses a field
outside it in one line naming the file and the field, and ``TrainConfig.check`` holds the training
options to the same ranges, so that every run ``train`` writes reads back.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

from softprop_data.limits import CAPS, Range, shown
from softprop_data.limits import range_problem as bounds_problem
from softprop_data.models.decoders import DECODERS
from softprop_data.models.errors import CheckpointError
from softprop_data.models.loss import SUPERVISIONS
from softprop_data.models.network import TARGETS
from softprop_data.models.prototypes import PROTOTYPES
from softprop_data.records.dataset import NAME_PATTERN

__all__ = ["RANGES", "Range", "check_run", "range_problem"]

_OPTIONS = (
    "latent",
    "image_side",
    "points",
    "batch_size",
    "epochs",
    "steps",
    "seed",
    "learning_rate",
    "budget_minutes",
)
RANGES: dict[str, Range] = {
    **{name: CAPS[name] for name in _OPTIONS},  # the training options' caps (softprop_data.limits)
    "workers": CAPS["loader_workers"],
    "views": Range(1, 64),
    "channels": Range(3, 192),  # 3 per internal camera, 1 to 64 cameras
    "step": Range(0, 10**9),  # steps done (run.step, history rows, best.step)
    "history": Range(0, 1_000_000),  # epochs recorded
    "count": Range(0, 10**15),  # weights, stored floats
}
MAX_TEXT = 1000
_HEX64 = re.compile(r"[0-9a-f]{64}")


def range_problem(value: Any, name: str) -> str | None:
    """Why ``value`` is outside ``RANGES[name]`` (or of the wrong type), or None."""
    return bounds_problem(value, RANGES[name])


class _Fields:
    """One object of run.json, each field checked as it is asked for."""

    def __init__(self, document: Any, where: str, prefix: str) -> None:
        self.where, self.prefix = where, prefix
        if not isinstance(document, Mapping):
            raise self.wrong("", f"is {shown(document)}, not an object")
        self.document = document

    def wrong(self, field: str, problem: str) -> CheckpointError:
        name = f"{self.prefix}.{field}" if self.prefix and field else self.prefix or field
        return CheckpointError(f"{self.where}: {name} {problem}; retrain, or restore the run folder's run.json")

    def get(self, field: str) -> Any:
        if field not in self.document:
            raise self.wrong(field, "is missing")
        return self.document[field]

    def number(self, field: str, name: str | None = None, *, optional: bool = False) -> None:
        if optional and self.document.get(field) is None:
            return
        problem = range_problem(self.get(field), name or field)
        if problem is not None:
            raise self.wrong(field, problem)

    def text(self, field: str, *, pattern: re.Pattern[str] | None = None, choices: tuple[str, ...] = ()) -> None:
        value = self.get(field)
        if not isinstance(value, str) or len(value) > MAX_TEXT:
            raise self.wrong(field, f"is {shown(value)}, not a string")
        if choices and value not in choices:
            raise self.wrong(field, f"is {shown(value)}, not one of {', '.join(choices)}")
        if pattern is not None and not pattern.fullmatch(value):
            raise self.wrong(field, f"is {shown(value)}, which does not match {pattern.pattern}")

    def flag(self, field: str) -> None:
        if field in self.document and not isinstance(self.document[field], bool):
            raise self.wrong(field, f"is {shown(self.document[field])}, not true or false")

    def image_size(self) -> None:
        value = self.get("image_size")
        if not isinstance(value, list) or len(value) != 2:
            raise self.wrong("image_size", f"is {shown(value)}, not [width, height]")
        for side in value:
            problem = range_problem(side, "image_side")
            if problem is not None:
                raise self.wrong("image_size", f"side {problem}")


def _check_model(model: Any, where: str) -> None:
    fields = _Fields(model, where, "model")
    fields.text("model", choices=DECODERS)
    fields.text("prototype", choices=PROTOTYPES)
    fields.number("latent")
    fields.number("channels")
    fields.image_size()
    fields.flag("project")
    if "target" in fields.document:
        fields.text("target", choices=TARGETS)
    _check_residual(fields)
    views = fields.get("views")
    if not isinstance(views, list) or range_problem(len(views), "views") is not None:
        raise fields.wrong("views", f"is {shown(views)}, not a list of 1 to 64 view names")
    if any(not isinstance(view, str) or not NAME_PATTERN.fullmatch(view) for view in views) or len(set(views)) < len(
        views
    ):
        raise fields.wrong("views", f"is {shown(views)}, not distinct names matching {NAME_PATTERN.pattern}")
    if fields.get("channels") % 3:
        raise fields.wrong("channels", f"is {fields.get('channels')}, not 3 per internal camera")
    if not isinstance(model.get("extra", {}), dict):
        raise fields.wrong("extra", "is not an object")


def _check_residual(fields: _Fields) -> None:
    """The residual decoder offsets the body's rest surface: only a whole-body network on the body prototype."""
    if fields.document["model"] != "residual":
        return
    if fields.document.get("target", "views") != "body":
        raise fields.wrong("target", f"is {shown(fields.document.get('target', 'views'))}, not body (model residual)")
    if fields.document["prototype"] != "body":
        raise fields.wrong("prototype", f"is {shown(fields.document['prototype'])}, not body (model residual)")


def _check_train(train: Any, where: str) -> None:
    """The training options, as ``--resume`` reads them back (absent ones take their defaults)."""
    fields = _Fields(train, where, "train")
    present = set(fields.document)
    for name in ("latent", "points", "batch_size", "workers", "seed", "learning_rate"):
        if name in present:
            fields.number(name)
    fields.number("epochs", optional=True)
    for name in ("steps", "eval_every", "checkpoint_every"):
        fields.number(name, "steps", optional=True)
    fields.number("budget_minutes", optional=True)
    if "image_size" in present:
        fields.image_size()
    if "model" in present:
        fields.text("model", choices=DECODERS)
    if "prototype" in present:
        fields.text("prototype", choices=PROTOTYPES)
    if "target" in present:
        fields.text("target", choices=TARGETS)
    if "supervision" in present:  # run 1.3; absent: clouds
        fields.text("supervision", choices=SUPERVISIONS)
    if "device" in present:
        fields.text("device")
    if fields.document.get("project") is not None:
        fields.flag("project")


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _check_normalization(normalization: Any, where: str) -> None:
    fields = _Fields(normalization, where, "normalization")
    center, scale = fields.get("center"), fields.get("scale")
    if not isinstance(center, list) or len(center) != 3 or not all(_finite(value) for value in center):
        raise fields.wrong("center", f"is {shown(center)}, not three finite numbers (mm)")
    if not _finite(scale) or scale <= 0:
        raise fields.wrong("scale", f"is {shown(scale)}, not a positive finite number (mm)")


def _check_record(run: Mapping[str, Any], where: str) -> None:
    fields = _Fields(run, where, "")
    fields.text("dataset")
    fields.text("dataset_fingerprint")
    fields.text("split")
    fields.text("split_sha256", pattern=_HEX64)
    if "training_identity" in run:  # run 1.2
        fields.text("training_identity", pattern=_HEX64)
    history = fields.get("history")
    if not isinstance(history, list) or range_problem(len(history), "history") is not None:
        raise fields.wrong("history", "is not a list of at most 1,000,000 epoch records")
    if any(not isinstance(record, dict) for record in history):
        raise fields.wrong("history", "holds an entry that is not an epoch record")
    for record in history:
        _Fields(record, where, "history[]").number("step", optional=True)
    best = run.get("best")
    if best is not None:
        _Fields(best, where, "best").number("epoch", "epochs")
        _Fields(best, where, "best").number("step", optional=True)
    fields.number("step", optional=True)
    fields.number("steps_per_epoch", "steps", optional=True)
    if "selection" in run:
        fields.text("selection", choices=("val", "train"))
    if "softprop_data_version" in run:
        fields.text("softprop_data_version")
    environments = run.get("environments", [])
    if not isinstance(environments, list) or not all(isinstance(entry, dict) for entry in environments):
        raise fields.wrong("environments", "is not a list of objects")
    counts = _Fields(fields.get("parameters"), where, "parameters")
    for name in ("total", "encoder", "decoder_per_view"):
        counts.number(name, "count")
    fields.number("knn_stored_floats", "count", optional=True)
    if "method" in run:
        fields.text("method")


def check_run(run: Any, where: str) -> None:
    """Refuse a run description (schema keys aside) with a field of the wrong type or out of its range."""
    if not isinstance(run, Mapping):
        raise CheckpointError(f"{where}: not a run description (an object); retrain, or restore run.json")
    _check_record(run, where)
    _check_model(run.get("model"), where)
    _check_train(run.get("train"), where)
    _check_normalization(run.get("normalization"), where)
    if "training" in run:
        _check_training(run["training"], where)


def _check_training(training: Any, where: str) -> None:
    """What the run learnt from: the part, the val part and the file of frame uids beside run.json."""
    fields = _Fields(training, where, "training")
    fields.text("part", pattern=NAME_PATTERN)
    if fields.get("val_part") is not None:
        fields.text("val_part", pattern=NAME_PATTERN)
    fields.text("frame_uids_file", pattern=NAME_PATTERN)
    fields.number("frames", "count")
