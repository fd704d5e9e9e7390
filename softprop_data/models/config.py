"""The training options: ``TrainConfig``, held to the ranges of run.json, and what ``--resume`` may change."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from softprop_data.models.decoders import DECODERS
from softprop_data.models.encoder import RESNET_FEATURES
from softprop_data.models.errors import OptionError
from softprop_data.models.loss import SUPERVISIONS
from softprop_data.models.network import TARGETS
from softprop_data.models.prototypes import PROTOTYPES
from softprop_data.models.run_checks import range_problem

__all__ = ["DEFAULT_EPOCHS", "RESUMABLE", "TrainConfig", "option_flag"]

RESUMABLE = ("epochs", "steps", "eval_every", "checkpoint_every", "budget_minutes", "workers")
"""The options ``--resume`` may change: the length, the cadences, the clock and the workers (none changes a bit)."""
DEFAULT_EPOCHS = 20
_FLAGS = {"image_size": "--image-res", "learning_rate": "--lr", "budget_minutes": "--budget"}


def option_flag(option: str) -> str:
    return _FLAGS.get(option, f"--{option.replace('_', '-')}")


@dataclass(frozen=True)
class TrainConfig:
    model: str = "deepsoro"
    epochs: int | None = None  # give epochs or steps, not both; neither: DEFAULT_EPOCHS, or on resume the run's own
    batch_size: int = 16
    learning_rate: float = 1e-4
    image_size: tuple[int, int] = (64, 64)  # width, height
    latent: int = 512
    project: bool | None = None  # a layer from ResNet's 512 features to the latent; None: when latent is not 512
    points: int = 1024  # per view, for the prototype and the ground-truth samples
    prototype: str | None = None  # None: "body" for the residual decoder (the only one it takes), else "grid"
    seed: int = 0
    workers: int = 0
    device: str = "auto"
    budget_minutes: float | None = None  # not reproducible: stops on the clock
    steps: int | None = None  # optimizer steps in all (global across epochs)
    eval_every: int | None = None  # validate every N steps; None: once per epoch (and always at the end)
    checkpoint_every: int | None = None  # last.pt every N steps; None: at each validation (and on SIGINT)
    target: str = "views"  # "views": a decoder per view (the paper's); "body": one decoder, the whole body
    supervision: str = "clouds"  # "clouds": the views' partial clouds (the paper's); "truth": the truth surface

    def __post_init__(self) -> None:
        if self.project is None:
            object.__setattr__(self, "project", self.latent != RESNET_FEATURES)
        if self.prototype is None:
            object.__setattr__(self, "prototype", "body" if self.model == "residual" else "grid")

    def check(self) -> None:
        """The options held to the ranges of run.json (``run_checks.RANGES``), so every run written reads back."""
        if self.model not in DECODERS:
            raise OptionError(f"unknown model {self.model!r}; use one of {', '.join(DECODERS)}")
        if self.prototype not in PROTOTYPES:
            raise OptionError(f"unknown prototype {self.prototype!r}; use one of {', '.join(PROTOTYPES)}")
        if self.target not in TARGETS:
            raise OptionError(f"unknown target {self.target!r}; use one of {', '.join(TARGETS)}")
        if self.supervision not in SUPERVISIONS:
            raise OptionError(f"unknown supervision {self.supervision!r}; use one of {', '.join(SUPERVISIONS)}")
        self._check_combination()
        if self.epochs is not None and self.steps is not None:
            raise OptionError("give --epochs or --steps, not both: one of them sets how long training runs")
        values: list[tuple[str, str, Any]] = [
            (name, name, getattr(self, name))
            for name in ("batch_size", "latent", "points", "workers", "seed", "learning_rate")
        ]
        values += [("image_size", "image_side", side) for side in self.image_size]
        optional = [("epochs", "epochs"), ("budget_minutes", "budget_minutes")]
        optional += [(name, "steps") for name in ("steps", "eval_every", "checkpoint_every")]
        values += [(name, bounds, getattr(self, name)) for name, bounds in optional if getattr(self, name) is not None]
        for option, bounds, value in values:
            problem = range_problem(value, bounds)
            if problem is not None:
                raise OptionError(f"training option {option_flag(option)} {problem}; see docs/models.md for the ranges")

    def _check_combination(self) -> None:
        """The options that only make sense together: the residual decoder and truth supervision need the body."""
        if self.model == "residual" and self.target != "body":
            raise OptionError("--model residual needs --target body: it offsets the whole body's rest surface")
        if self.model == "residual" and self.prototype != "body":
            raise OptionError(
                f"--model residual folds the body's rest surface, not --prototype {self.prototype}: "
                "leave --prototype out (it is body) or give --prototype body"
            )
        if self.supervision == "truth" and self.target != "body":
            raise OptionError("--supervision truth needs --target body: the truth is the whole body's surface")

    def total_steps(self, steps_per_epoch: int) -> int:
        """Optimizer steps in all: ``steps``, else ``epochs`` whole epochs (``DEFAULT_EPOCHS`` without either)."""
        return self.steps if self.steps is not None else int(self.epochs or DEFAULT_EPOCHS) * steps_per_epoch

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "image_size": list(self.image_size)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        known = {key: value for key, value in data.items() if key in cls.__dataclass_fields__}
        if "image_size" in known:
            known["image_size"] = (int(known["image_size"][0]), int(known["image_size"][1]))
        return cls(**known)
