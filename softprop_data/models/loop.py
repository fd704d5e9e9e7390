"""The training loop by optimizer steps: evaluation, checkpoints, the time budget and SIGINT.

The step counter is global across epochs. Every ``eval_every`` steps (and at the last step) the
loop validates on the split's val part and appends a history row; ``best.pt`` keeps the lowest val
loss (without a val part, the mean training loss since the previous row). ``last.pt`` is written
at every evaluation, every ``checkpoint_every`` steps and on SIGINT, always at a step boundary and
atomically; it holds everything an exact resume needs (``LAST_FORMAT``): weights, optimiser
state, the step, the random states (``order.py``), the history, the best row and the training
loss gathered since the last row. ``run.json`` and the curves follow it. Validation restores
torch's random state after itself, so the evaluation cadence never changes the weights.
``evaluate_first`` (the residual decoder, which starts as the rest shape) also validates at step 0,
before any step: a row with no training loss (``train_loss`` null), so that best.pt can be the
untrained network.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any

import torch
import torch.utils.data

from softprop_data.models.checkpoint import (
    LAST_FORMAT,
    TRAINING_FRAMES_FILE,
    BestStep,
    EpochRecord,
    EvalRecord,
    RunDescription,
    save_checkpoint,
    write_run,
    write_training_frames,
)
from softprop_data.models.curves import write_curves
from softprop_data.models.data import FrameDataset, collate_frames, make_loader
from softprop_data.models.errors import CheckpointError, ModelError
from softprop_data.models.loss import batch_visible_chamfer, multiview_chamfer, truth_chamfer
from softprop_data.models.network import BODY_DECODER, ShapeNetwork
from softprop_data.models.order import EpochBatches, order_seed, random_states
from softprop_data.models.placement import Placer

__all__ = ["Pending", "Progress", "StepLoop", "TrainingInterrupted", "batch_loss"]


_ROW_KEYS = set(EvalRecord.__annotations__) | set(EpochRecord.__annotations__)


class TrainingInterrupted(ModelError):
    """SIGINT stopped training between two steps; ``last.pt`` holds the state ``--resume`` continues from."""


@dataclass
class Progress:
    """What a progress callback sees after every step (and after that step's checkpoint, if any)."""

    epoch: int  # the epoch the step lies in, from 1
    epochs: int  # epochs the run spans, the last one maybe partial
    step: int  # global optimizer steps done
    steps: int  # steps the run trains in all
    loss: float


@dataclass
class Pending:
    """The training loss gathered since the last history row (kept in last.pt, so resume continues it)."""

    loss_sum: float = 0.0
    steps: int = 0
    seconds: float = 0.0

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Pending:
        return cls(float(data["loss_sum"]), int(data["steps"]), float(data["seconds"]))


def batch_loss(
    network: ShapeNetwork,
    batch: dict[str, Any],
    prototype: torch.Tensor,
    device: torch.device,
    placer: Placer | None = None,
    supervision: str = "clouds",
) -> torch.Tensor:
    """The multi-view Chamfer loss of one batch; for a whole-body network the visibility-aware one
    (``loss.visible_chamfer``, ``placer`` given), or with ``supervision`` "truth" the Chamfer against
    the truth surface's samples (``loss.truth_chamfer``)."""
    codes = network.encoder(batch["images"].to(device))
    if network.config.target == "body" and supervision == "truth":
        return truth_chamfer(network.decoder(BODY_DECODER)(codes, prototype), batch["truth"].to(device))
    if network.config.target == "body":
        if placer is None:
            raise ModelError("a whole-body network's loss needs the views' placement; load the data with geometry")
        prediction = network.decoder(BODY_DECODER)(codes, prototype)
        present = batch["present"].numpy()
        seen = placer.visible(prediction.detach().cpu().numpy(), batch["view_body"].numpy(), batch["masks"], present)
        return batch_visible_chamfer(
            prediction,
            batch["clouds"].to(device),
            batch["lengths"].to(device),
            batch["present"].to(device),
            torch.from_numpy(seen).to(device),
        )
    return multiview_chamfer(
        codes,
        lambda view, subset: network.decoder(view)(subset, prototype),
        batch["clouds"].to(device),
        batch["lengths"].to(device),
        batch["present"].to(device),
        network.config.views,
    )


def _quiet_worker(worker_id: int) -> None:
    """A DataLoader worker ignores SIGINT: the main process finishes its step and saves."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class _Interrupts:
    """While active (in the main thread), the first SIGINT only raises a flag; a second one stops at once."""

    def __init__(self) -> None:
        self.raised = False
        self.installed = False
        self.previous: Any = None

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.raised:
            raise KeyboardInterrupt
        self.raised = True

    def __enter__(self) -> _Interrupts:
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, self._handle)
            self.installed = True
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        if self.installed:
            signal.signal(signal.SIGINT, self.previous if self.previous is not None else signal.SIG_DFL)


@dataclass
class StepLoop:
    network: ShapeNetwork
    optimizer: torch.optim.Optimizer
    prototype: torch.Tensor
    device: torch.device
    train_set: FrameDataset
    val_set: FrameDataset | None
    run: RunDescription
    run_dir: Path
    body: dict[str, Any]
    seed: int
    batch_size: int
    workers: int
    total: int  # steps in all
    eval_every: int
    checkpoint_every: int
    deadline: float | None = None
    progress: Callable[[Progress], None] | None = None
    placer: Placer | None = None  # a whole-body network's views
    supervision: str = "clouds"
    evaluate_first: bool = False  # validate at step 0 too (a fresh run only)
    step: int = 0
    history: list[EpochRecord] = field(default_factory=list)
    best: BestStep | None = None
    pending: Pending = field(default_factory=Pending)

    def __post_init__(self) -> None:
        self.batches = EpochBatches(len(self.train_set), self.batch_size, self.seed)
        self.steps_per_epoch = self.batches.steps_per_epoch
        self.generator = torch.Generator()  # seeds the workers; reseeded from (seed, epoch) each epoch
        if self.workers > 0:
            self.train_set.close()  # no open handle is forked into the workers
        self.loader = torch.utils.data.DataLoader(
            self.train_set,
            batch_sampler=self.batches,
            num_workers=self.workers,
            collate_fn=collate_frames,
            generator=self.generator,
            worker_init_fn=_quiet_worker if self.workers > 0 else None,
            persistent_workers=self.workers > 0,
            pin_memory=self.device.type == "cuda",
        )

    def run_steps(self) -> None:
        """Train from ``self.step`` to ``self.total`` (or the deadline); raise ``TrainingInterrupted`` on SIGINT."""
        self.clock = time.monotonic()
        with _Interrupts() as interrupts:
            if self.evaluate_first and self.step == 0 and not self.history:
                self._evaluate(1, False)
                self._save(1)
            while self.step < self.total:
                if self._epoch(interrupts):
                    return

    def _epoch(self, interrupts: _Interrupts) -> bool:
        """The rest of the epoch ``self.step`` lies in; True once training stops."""
        epoch, skip = self.step // self.steps_per_epoch + 1, self.step % self.steps_per_epoch
        self.train_set.set_epoch(epoch)
        self.batches.start(epoch, skip)
        self.generator.manual_seed(order_seed(self.seed, epoch))
        self.network.train()
        for batch in self.loader:
            value = self._train_step(batch)
            now = time.monotonic()
            self.step += 1
            self.pending.loss_sum, self.pending.steps = self.pending.loss_sum + value, self.pending.steps + 1
            self.pending.seconds, self.clock = self.pending.seconds + now - self.clock, now
            budget = self.deadline is not None and now > self.deadline
            last = self.step >= self.total or budget
            evaluate = last or self.step % self.eval_every == 0
            if evaluate:
                self._evaluate(epoch, budget)
            saved = evaluate or self.step % self.checkpoint_every == 0
            if saved:
                self._save(epoch)
            if self.progress is not None:
                self.progress(Progress(epoch, -(-self.total // self.steps_per_epoch), self.step, self.total, value))
            if (
                interrupts.raised and not last
            ):  # between two steps: the state saved is the one a straight run passes through
                if not saved:
                    self._save(epoch)
                raise TrainingInterrupted(
                    f"{self.run_dir}: interrupted at step {self.step} of {self.total}; last.pt holds it: "
                    "continue with --resume"
                )
            if last:
                return True
        return False

    def _train_step(self, batch: dict[str, Any]) -> float:
        loss = batch_loss(self.network, batch, self.prototype, self.device, self.placer, self.supervision)
        value = float(loss.detach())
        if not math.isfinite(value):
            raise ModelError(f"training diverged at step {self.step + 1} (loss {value}); lower the learning rate")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return value

    def _evaluate(self, epoch: int, budget: bool) -> None:
        """A history row for the steps since the last one; best.pt when it is the lowest so far."""
        train_loss = self.pending.loss_sum / self.pending.steps if self.pending.steps else None
        val_loss = self._validate(self.val_set) if self.val_set is not None else train_loss
        if val_loss is None:
            raise ModelError("a row with no step since the last one needs a val part to validate on")
        if not math.isfinite(val_loss):  # the training loss is checked at every step; a val loss only here
            raise ModelError(
                f"{self.run_dir}: training diverged by step {self.step} (val loss {val_loss}); lower the learning rate"
            )
        chamfer_mm = val_loss * self.train_set.scale if self.val_set is not None else None
        self.history.append(
            EvalRecord(
                step=self.step,
                epoch=epoch,
                train_loss=train_loss,
                steps=self.pending.steps,
                seconds=self.pending.seconds,
                stopped_by_budget=budget,
                val_loss=val_loss,
                val_chamfer_mm=chamfer_mm,
            )
        )
        self.pending = Pending()
        if self.best is None or val_loss < self.best["val_loss"]:
            self.best = BestStep(step=self.step, epoch=epoch, val_loss=val_loss, val_chamfer_mm=chamfer_mm)
            best = {"model": self.network.state_dict(), "step": self.step, "epoch": epoch, "body": self.body}
            save_checkpoint(self.run_dir / "best.pt", best)

    def _validate(self, data: FrameDataset) -> float:
        """The mean loss over the val part's batches; torch's random state is left as it was."""
        state = torch.get_rng_state()
        self.network.eval()
        total, batches = 0.0, 0
        with torch.no_grad():
            for batch in make_loader(data, batch_size=self.batch_size, workers=0):
                loss = batch_loss(self.network, batch, self.prototype, self.device, self.placer, self.supervision)
                total += float(loss)
                batches += 1
        self.network.train()
        torch.set_rng_state(state)
        return total / max(batches, 1)

    def _save(self, epoch: int) -> None:
        """last.pt, then run.json and the curves (the frames trained on first, on a run's first save)."""
        if not (self.run_dir / TRAINING_FRAMES_FILE).is_file():
            write_training_frames(self.run_dir, self.run["split_sha256"], "train", self.train_set.frame_uids)
        progress = {"history": self.history, "best": self.best, "pending": asdict(self.pending)}
        last = {
            "format": LAST_FORMAT,
            "model": self.network.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "step": self.step,
            "epoch": epoch,
            "random": random_states(),
            "progress": progress,
            "body": self.body,
        }
        save_checkpoint(self.run_dir / "last.pt", last)
        self.run["history"], self.run["best"], self.run["step"] = self.history, self.best, self.step
        write_run(self.run_dir, self.run)
        write_curves(self.run_dir, self.history, self.val_set is not None)

    def resume_from(self, state: dict[str, Any], path: Path) -> None:
        """Continue from a last.pt of ``LAST_FORMAT``: step, history, best row, pending loss (random states apart)."""
        try:
            progress, step = state["progress"], state["step"]
            history, best, pending = progress["history"], progress["best"], Pending.from_dict(progress["pending"])
            if not isinstance(step, int) or not 0 <= step <= 10**9 or not isinstance(history, list):
                raise TypeError("step or history")
            if not all(isinstance(row, dict) and row.keys() >= _ROW_KEYS for row in history):
                raise TypeError("a history row")
            if best is not None and not isinstance(best.get("val_loss"), float):
                raise TypeError("best")
        except (KeyError, TypeError, ValueError, AttributeError) as error:
            raise CheckpointError(
                f"{path}: its training progress is damaged ({error}); restore the run folder, or start a new run"
            ) from None
        self.step, self.history, self.best, self.pending = step, history, best, pending
